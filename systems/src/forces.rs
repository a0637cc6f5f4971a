//! The force contract: how every force and torque of a step reaches the integrator.
//!
//! The systems that run before the integration phase contribute to the force F_i \[N\] and the
//! torque T_i \[N m\] of particle i in one of three ways:
//!
//! 1. **added to [`Particles::force`](crate::state::Particles::force) / [`Particles::torque`](crate::state::Particles::torque)** directly: contact pass 1, body
//!    force systems, systems written over components (their `Force`, `Torque` copied back);
//! 2. **contact pass 2, pending**: the reactions -F and R_j n x F of the pairs whose first
//!    particle lies in an earlier chunk of the contact pass, kept in the neighbour list
//!    (`NeighbourList::pair_force`, flagged by `cross_chunk_pending`) so that they are added in
//!    the integrator's own parallel loop rather than in a loop of their own;
//! 3. **held**: the forces of multi-rate systems (Coulomb, image, column electrostatics, gas
//!    drag: [`HeldForces`]), recomputed every k steps and acting on every step.
//!
//! An integrator gets the complete force of the step only through [`StepForces`]: it takes them
//! once per step ([`StepForces::take`]), adds them to each range of particles before advancing it
//! ([`StepForces::apply`]: any partition of 0..n, each particle in exactly one range, ranges in
//! any order and on any thread), and then sets force and torque to zero for the next step. After
//! `apply`, F_i = (direct + pass 2) + held, added in that order on any partition, so the result
//! bits do not depend on the integrator's chunking or thread count. Code that reads the forces
//! before the integration phase (the component mirror) completes the contact forces with
//! [`StepForces::take_contacts`]; the held forces then still reach the integrator.

use crate::contact::add_pending_reactions;
use crate::neighbour::NeighbourList;
use crate::parallel::{CHUNK, thread_share};
use crate::state::HeldForces;
use glam::DVec3;
use rayon::prelude::*;

/// The forces of one step not yet in [`Particles::force`](crate::state::Particles::force) / [`Particles::torque`](crate::state::Particles::torque) (see the
/// module docs): contact pass 2 and the held forces.
#[derive(Clone, Copy)]
pub struct StepForces<'a> {
    /// The neighbour list, if there is one (its reference positions serve the integrator's
    /// displacement bookkeeping).
    list: Option<&'a NeighbourList>,
    /// Does `list` hold contact reactions of this step still to add?
    contacts_pending: bool,
    /// Particle radii \[m\] (the moment arm of the reactions).
    radius: &'a [f64],
    /// Quasi-2D: the reactions touch only x, y and the z torque.
    planar: bool,
    /// The sum of the held forces by particle index \[N\].
    held: Option<&'a [DVec3]>,
}

impl<'a> StepForces<'a> {
    /// Takes the pending forces of the step: the contact reactions of `list` (marked as taken,
    /// so that a second take in the same step adds them no more) and the sum of the `held`
    /// forces, for the particles of radii `radius`.
    pub fn take(
        list: Option<&'a mut NeighbourList>,
        held: Option<&'a mut HeldForces>,
        radius: &'a [f64],
        planar: bool,
    ) -> Self {
        let mut forces = Self::take_contacts(list, radius, planar);
        forces.held = held.and_then(|h| h.total(radius.len()));
        forces
    }

    /// Takes the pending contact reactions only (the held forces stay held for the integrator).
    pub fn take_contacts(
        list: Option<&'a mut NeighbourList>,
        radius: &'a [f64],
        planar: bool,
    ) -> Self {
        let (list, contacts_pending) = match list {
            Some(l) => {
                let pending = std::mem::replace(&mut l.cross_chunk_pending, false);
                (Some(&*l), pending)
            }
            None => (None, false),
        };
        StepForces {
            list,
            contacts_pending,
            radius,
            planar,
            held: None,
        }
    }

    /// Adds the pending forces of the particles `start..start + force.len()` to `force` \[N\]
    /// and `torque` \[N m\] (slices of that range): the contact reactions, then the held forces.
    #[inline]
    pub fn apply(&self, start: usize, force: &mut [DVec3], torque: &mut [DVec3]) {
        if let Some(list) = self.list.filter(|_| self.contacts_pending) {
            add_pending_reactions(list, self.radius, self.planar, start, force, torque);
        }
        if let Some(held) = self.held {
            for (f, h) in force.iter_mut().zip(&held[start..]) {
                *f += *h;
            }
        }
    }

    /// [`StepForces::apply`] on every particle at once (`force`, `torque`: the whole arrays of
    /// [`Particles`](crate::state::Particles)), in parallel chunks.
    pub fn apply_all(&self, force: &mut [DVec3], torque: &mut [DVec3]) {
        let share = thread_share(force.len().div_ceil(CHUNK));
        force
            .par_chunks_mut(CHUNK)
            .zip(torque.par_chunks_mut(CHUNK))
            .enumerate()
            .with_min_len(share)
            .for_each(|(c, (force, torque))| self.apply(c * CHUNK, force, torque));
    }

    /// The neighbour list the forces were taken from, for the integrator's bookkeeping of the
    /// displacements since its last build.
    pub fn neighbour_list(&self) -> Option<&'a NeighbourList> {
        self.list
    }
}
