//! Renumbering the particles: the dense arrays are indexed 0..n, and that order decides how
//! close in memory a particle's contact partners are. In the input order (random insertion, a
//! CSV file) they are scattered over all of memory; in cell order they sit within a few rows of
//! cells. The neighbour system renumbers in cell order at list builds when asked
//! (`neighbour_grid` parameter `sort_every`, as LAMMPS's `atom_modify sort`).
//!
//! A renumbering moves every piece of per-particle state of the run to the new index, in one
//! place ([`renumber_world`]): the particle arrays, the contact histories (particle-particle and
//! particle-wall), the stored multi-rate forces (Coulomb, image, column electrostatics, gas;
//! their held copies in `HeldForces` are cleared, and each source holds its force again) and the
//! entity mirror (`ParticleIndex`). A plug-in that keeps its own per-particle arrays registers a
//! hook in [`RenumberHooks`]. Particle ids (`Particles::id`) never change.

use crate::components::ParticleIndex;
use crate::contact::WallContactHistory;
use crate::coulomb_column::ColumnState;
use crate::electrostatics::{CoulombState, ImageState};
use crate::gas::drag::GasParticleForces;
use crate::neighbour::NeighbourList;
use crate::state::{HeldForces, Particles};
use bevy_ecs::component::Mutable;
use bevy_ecs::prelude::*;

/// A new numbering of the particles: new index k holds the particle that had index
/// `new_to_old[k]`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Permutation {
    pub new_to_old: Vec<u32>,
    /// The inverse: `old_to_new[new_to_old[k]] = k`.
    pub old_to_new: Vec<u32>,
}

impl Permutation {
    /// The numbering `new_to_old` (a permutation of 0..n).
    pub fn new(new_to_old: Vec<u32>) -> Self {
        let mut old_to_new = vec![0u32; new_to_old.len()];
        for (k, &old) in new_to_old.iter().enumerate() {
            old_to_new[old as usize] = k as u32;
        }
        Permutation {
            new_to_old,
            old_to_new,
        }
    }

    pub fn len(&self) -> usize {
        self.new_to_old.len()
    }

    pub fn is_empty(&self) -> bool {
        self.new_to_old.is_empty()
    }

    /// Reorders per-particle values: `v[k]` becomes the old `v[new_to_old[k]]`. A vector of
    /// another length (state not sized yet, e.g. a force store before its first update) is left
    /// alone.
    pub fn gather<T: Clone>(&self, v: &mut Vec<T>) {
        self.gather_blocks(v, 1);
    }

    /// The same for `block` consecutive values per particle (e.g. one per wall).
    pub fn gather_blocks<T: Clone>(&self, v: &mut Vec<T>, block: usize) {
        if v.len() != self.len() * block || block == 0 {
            return;
        }
        *v = self
            .new_to_old
            .iter()
            .flat_map(|&old| {
                v[old as usize * block..(old as usize + 1) * block]
                    .iter()
                    .cloned()
            })
            .collect();
    }
}

/// Per-particle state that follows a renumbering.
pub trait Renumber {
    fn renumber(&mut self, perm: &Permutation);
}

impl Renumber for Particles {
    fn renumber(&mut self, perm: &Permutation) {
        perm.gather(&mut self.id);
        perm.gather(&mut self.species);
        perm.gather(&mut self.radius);
        perm.gather(&mut self.mass);
        perm.gather(&mut self.inv_mass);
        perm.gather(&mut self.inv_inertia);
        perm.gather(&mut self.position);
        perm.gather(&mut self.velocity);
        perm.gather(&mut self.angular_velocity);
        perm.gather(&mut self.force);
        perm.gather(&mut self.torque);
        perm.gather(&mut self.charge);
        perm.gather(&mut self.work_function);
    }
}

impl Renumber for CoulombState {
    /// The stored force moves; the list is rebuilt on the next update.
    fn renumber(&mut self, perm: &Permutation) {
        perm.gather(&mut self.force);
        self.list.reference_position.clear();
    }
}

impl Renumber for ColumnState {
    /// The stored force moves; the short-range list is rebuilt on the next update.
    fn renumber(&mut self, perm: &Permutation) {
        perm.gather(&mut self.force);
        self.list.reference_position.clear();
    }
}

impl Renumber for ImageState {
    fn renumber(&mut self, perm: &Permutation) {
        perm.gather(&mut self.force);
    }
}

impl Renumber for HeldForces {
    /// Cleared: each source holds its own (renumbered) force again on its next step.
    fn renumber(&mut self, _perm: &Permutation) {
        self.clear();
    }
}

impl Renumber for GasParticleForces {
    fn renumber(&mut self, perm: &Permutation) {
        perm.gather(&mut self.beta);
        perm.gather(&mut self.drag);
        perm.gather(&mut self.pressure);
        perm.gather(&mut self.total);
    }
}

/// Hooks of plug-ins that keep per-particle arrays of their own, run by [`renumber_world`].
#[derive(Resource, Default)]
pub struct RenumberHooks(pub Vec<fn(&mut World, &Permutation)>);

fn renumber_resource<R: Resource + Component<Mutability = Mutable> + Renumber>(
    world: &mut World,
    perm: &Permutation,
) {
    if let Some(mut r) = world.get_resource_mut::<R>() {
        r.renumber(perm);
    }
}

/// Applies `perm` to every piece of per-particle state of the world (see the module docs).
pub fn renumber_world(world: &mut World, perm: &Permutation) {
    renumber_resource::<Particles>(world, perm);
    world.resource_scope(|world, mut list: Mut<NeighbourList>| {
        list.renumber(perm, world.resource::<Particles>())
    });
    renumber_resource::<WallContactHistory>(world, perm);
    renumber_resource::<CoulombState>(world, perm);
    renumber_resource::<ImageState>(world, perm);
    renumber_resource::<ColumnState>(world, perm);
    renumber_resource::<GasParticleForces>(world, perm);
    renumber_resource::<HeldForces>(world, perm);
    for mut index in world.query::<&mut ParticleIndex>().iter_mut(world) {
        index.0 = perm.old_to_new[index.0 as usize];
    }
    let hooks = world.get_resource::<RenumberHooks>().map(|h| h.0.clone());
    for hook in hooks.into_iter().flatten() {
        hook(world, perm);
    }
}
