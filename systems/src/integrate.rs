//! `integration`: the leapfrog (kick-drift) form of velocity Verlet, second order in time:
//!
//!   v(t + dt/2) = v(t - dt/2) + dt (F(t)/m + g),   x(t + dt) = x(t) + dt v(t + dt/2),
//!   omega(t + dt/2) = omega(t - dt/2) + dt T(t)/I,  I = (2/5) m R^2,
//!
//! with the quasi-2D constraint (v_z = 0, only omega_z) and the force/torque reset for the next
//! step. Gravity is the body acceleration g of the `gravity` system (no per-step pass of its own).
//!
//! The pass also does, chunk by chunk, the per-particle work of three other steps, so that a
//! step needs no loop of its own for them (on 2 threads each parallel loop cost about 2.5 us, as
//! much as its work, and each serial one left a thread idle): before advancing a chunk it adds
//! the contact forces still pending for its particles (pass 2 of `hertz_mindlin`,
//! [`add_cross_chunk_forces`]) and the held multi-rate forces ([`HeldForces`]: Coulomb, image,
//! gas), and while advancing it, it finds their largest displacement since the last
//! neighbour-list build on the new positions, which the next step's `neighbour_grid` uses for its
//! rebuild check ([`NeighbourList::moved`]).

use crate::contact::add_cross_chunk_forces;
use crate::neighbour::{NeighbourList, further};
use crate::parallel::{CHUNK, thread_share};
use crate::state::{Clock, Column, Gravity, HeldForces, Particles};
use bevy_ecs::prelude::*;
use bevy_ecs::system::SystemChangeTick;
use glam::DVec3;
use rayon::prelude::*;
use std::iter::repeat;

/// System: completes the contact forces, adds the held forces, advances velocities and
/// positions by one step, resets forces and torques, and records the largest displacement since
/// the last list build.
pub fn leapfrog(
    clock: Res<Clock>,
    column: Res<Column>,
    gravity: Option<Res<Gravity>>,
    mut particles: ResMut<Particles>,
    mut list: Option<ResMut<NeighbourList>>,
    mut held: Option<ResMut<HeldForces>>,
    ticks: SystemChangeTick,
) {
    let dt = clock.dt;
    let g = gravity.map_or(DVec3::ZERO, |g| g.0);
    let planar = column.dimension.is_quasi2d();
    let p = &mut *particles;
    let n = p.len();
    let list_ref = list.as_deref();
    let built = list_ref.filter(|l| l.reference_position.len() == n);
    let radius = &p.radius;
    let held = held.as_deref_mut().and_then(|h| h.total(n));
    let kick = Kick { dt, g, planar };
    let largest = p
        .position
        .par_chunks_mut(CHUNK)
        .zip(p.velocity.par_chunks_mut(CHUNK))
        .zip(p.angular_velocity.par_chunks_mut(CHUNK))
        .zip(p.force.par_chunks_mut(CHUNK))
        .zip(p.torque.par_chunks_mut(CHUNK))
        .zip(p.inv_mass.par_chunks(CHUNK))
        .zip(p.inv_inertia.par_chunks(CHUNK))
        .enumerate()
        .with_min_len(thread_share(n.div_ceil(CHUNK)))
        .map(|(c, ((((((x, v), w), f), t), inv_m), inv_i))| {
            let start = c * CHUNK;
            if let Some(l) = list_ref {
                add_cross_chunk_forces(l, radius, planar, start, f, t);
            }
            let chunk = Chunk {
                x,
                v,
                w,
                f,
                t,
                inv_m,
                inv_i,
            };
            // Adding -0 leaves every force bit as it is (x + -0 = x, also for x = -0); without a
            // built list the displacement is measured from the origin and not used.
            let (none_held, origin) = (repeat(DVec3::splat(-0.0)), repeat(DVec3::ZERO));
            let reference = built.map(|l| l.reference_position[start..].iter().copied());
            match (held.map(|h| h[start..].iter().copied()), reference) {
                (Some(h), Some(r)) => kick.advance(chunk, h, r),
                (Some(h), None) => kick.advance(chunk, h, origin),
                (None, Some(r)) => kick.advance(chunk, none_held, r),
                (None, None) => kick.advance(chunk, none_held, origin),
            }
        })
        .reduce(|| 0.0, f64::max);
    let measured = built.is_some();
    if let Some(l) = list.as_deref_mut() {
        l.cross_chunk_pending = false;
        if measured {
            // The tick this run leaves on the particles (it changed them above).
            l.moved = Some((largest, ticks.this_run()));
        }
    }
}

/// The particle arrays of one chunk.
struct Chunk<'a> {
    x: &'a mut [DVec3],
    v: &'a mut [DVec3],
    w: &'a mut [DVec3],
    f: &'a mut [DVec3],
    t: &'a mut [DVec3],
    inv_m: &'a [f64],
    inv_i: &'a [f64],
}

/// One leapfrog step: time step dt \[s\], body acceleration g [m/s^2], quasi-2D constraint.
#[derive(Clone, Copy)]
struct Kick {
    dt: f64,
    g: DVec3,
    planar: bool,
}

impl Kick {
    /// Advances the particles of `c` (see the module docs) under their forces plus `held` (one
    /// held force per particle, in order), and resets their forces and torques. Returns the
    /// largest |x_new - x_ref|^2 \[m^2\] over the chunk, x_ref from `reference` (one per particle:
    /// the positions of the last list build; the caller passes the origin when there is no list
    /// and drops the value), taken here on the new position while it is in a register rather
    /// than in a second loop over the chunk (docs/PERFORMANCE.md gives the measured saving).
    #[inline(always)]
    fn advance(
        &self,
        c: Chunk,
        held: impl Iterator<Item = DVec3>,
        reference: impl Iterator<Item = DVec3>,
    ) -> f64 {
        let Kick { dt, g, planar } = *self;
        let masses = c.inv_m.iter().zip(c.inv_i);
        let state = c.x.iter_mut().zip(c.v).zip(c.w);
        let mut largest: f64 = 0.0;
        for ((((x, v), w), ((f, t), ((inv_m, inv_i), held))), x_ref) in state
            .zip(c.f.iter_mut().zip(c.t).zip(masses.zip(held)))
            .zip(reference)
        {
            let mut vk = *v + dt * ((*f + held) * *inv_m + g);
            let mut wk = *w + (dt * inv_i) * *t;
            if planar {
                vk.z = 0.0;
                wk.x = 0.0;
                wk.y = 0.0;
            }
            *v = vk;
            *w = wk;
            *x += dt * vk;
            largest = further(largest, *x, x_ref);
            *f = DVec3::ZERO;
            *t = DVec3::ZERO;
        }
        largest
    }
}
