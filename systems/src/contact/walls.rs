//! Contact history of the particle-wall contacts: one [`PairHistory`] per particle and wall,
//! persisted and renumbered with the particles.

use crate::neighbour::{NeighbourList, PairHistory};
use crate::state::*;
use bevy_ecs::prelude::*;
use serde::{Deserialize, Serialize};

use super::law::{ContactConstants, ContactModel};

/// History of the particle-wall contacts, indexed `i * wall_count + wall`, with the
/// particle-wall pairs that can touch before the next neighbour-list build.
#[derive(Resource, Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WallContactHistory {
    pub history: Vec<PairHistory>,
    /// The pairs (i, wall), ascending, with a wall distance below R_i + skin/2 at the last list
    /// build, or touching then: no particle moves more than skin/2 between builds, so no other
    /// pair can touch. Each with its force-law constants (R* = R_i, m* = m_i). Derived state,
    /// not persisted: rebuilt on the first step after a restart.
    #[serde(skip)]
    pub(super) near: Vec<(u32, u16, ContactConstants)>,
    /// The list build `near` belongs to (`NeighbourList::builds`; 0: none yet).
    #[serde(skip)]
    pub(super) near_build: u64,
}

impl WallContactHistory {
    /// No contacts, for `len` = particles x walls.
    pub fn new(len: usize) -> Self {
        WallContactHistory {
            history: vec![PairHistory::default(); len],
            ..Default::default()
        }
    }

    /// The (particle, wall) pairs touching, of the walls chosen by `which`, ascending.
    pub fn touching<'a>(
        &'a self,
        walls: &'a [Wall],
        which: impl Fn(&Wall) -> bool + 'a,
    ) -> impl Iterator<Item = (usize, usize)> + 'a {
        let nw = walls.len().max(1);
        self.history
            .iter()
            .enumerate()
            .filter(move |(k, h)| h.max_area > 0.0 && which(&walls[k % nw]))
            .map(move |(k, _)| (k / nw, k % nw))
    }

    /// Lists the pairs that can touch before the next list build (see `near`).
    pub(super) fn update_near(
        &mut self,
        model: &ContactModel,
        list: &NeighbourList,
        p: &Particles,
        walls: &[Wall],
    ) {
        let nw = walls.len();
        self.near.clear();
        for (i, x) in list.reference_position.iter().enumerate() {
            for (w, wall) in walls.iter().enumerate() {
                let touching = self.history[i * nw + w].max_area > 0.0;
                if touching || wall.distance(*x) < p.radius[i] + 0.5 * list.skin {
                    let c = &model.wall[p.species[i] as usize * nw + w];
                    let k = ContactConstants::new(c, p.radius[i], p.mass[i]);
                    self.near.push((i as u32, w as u16, k));
                }
            }
        }
        self.near_build = list.builds;
    }
}

impl crate::renumber::Renumber for WallContactHistory {
    /// The histories move with their particles; the candidate pairs are listed anew.
    fn renumber(&mut self, perm: &crate::renumber::Permutation) {
        let walls = self.history.len() / perm.len().max(1);
        perm.gather_blocks(&mut self.history, walls);
        self.near.clear();
        self.near_build = 0;
    }
}
