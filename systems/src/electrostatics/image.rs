//! [`ImageState`]: the image force of each particle in the grounded conducting walls.

use crate::parallel::thread_share;
use crate::renumber::{Permutation, Renumber};
use crate::state::{Particles, Walls};
use bevy_ecs::prelude::*;
use glam::DVec3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::{CHUNK, image_pair_force};

/// State of the `image_force` system: the force of the last update. Persisted in checkpoints.
#[derive(Resource, Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ImageState {
    /// Cut-off on the centre-to-wall distance \[m\].
    pub cutoff: f64,
    /// Update period k [DEM steps].
    pub every: u64,
    /// Image force of the last update, by particle index \[N\].
    pub force: Vec<DVec3>,
}

impl ImageState {
    pub fn new(cutoff: f64, every: u64) -> Self {
        ImageState {
            cutoff,
            every: every.max(1),
            force: Vec::new(),
        }
    }

    /// Recomputes the image forces of the conducting walls at the current positions and charges.
    pub fn update(&mut self, p: &Particles, walls: &Walls) {
        let n = p.len();
        self.force.resize(n, DVec3::ZERO);
        let cutoff = self.cutoff;
        let conducting: Vec<_> = walls.walls.iter().filter(|w| w.conductive).collect();
        self.force
            .par_chunks_mut(CHUNK)
            .enumerate()
            .with_min_len(thread_share(n.div_ceil(CHUNK)))
            .for_each(|(c, out)| {
                for (k, f) in out.iter_mut().enumerate() {
                    let i = c * CHUNK + k;
                    let (x, q) = (p.position[i], p.charge[i]);
                    let mut sum = DVec3::ZERO;
                    for w in &conducting {
                        let s = w.distance(x);
                        if s > 0.0 && s < cutoff {
                            sum += image_pair_force(q, s, w.normal);
                        }
                    }
                    *f = sum;
                }
            });
    }
}

impl Renumber for ImageState {
    fn renumber(&mut self, perm: &Permutation) {
        perm.gather(&mut self.force);
    }
}
