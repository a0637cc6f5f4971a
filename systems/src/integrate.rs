//! `integration`: the leapfrog (kick-drift) form of velocity Verlet, second order in time:
//!
//!   v(t + dt/2) = v(t - dt/2) + dt (F(t)/m + g),   x(t + dt) = x(t) + dt v(t + dt/2),
//!   omega(t + dt/2) = omega(t - dt/2) + dt T(t)/I,  I = (2/5) m R^2,
//!
//! with the quasi-2D constraint (v_z = 0, only omega_z) and the force/torque reset for the next
//! step. Gravity is the body acceleration g of the `gravity` system (no per-step pass of its own).
//!
//! The pass gets the step's complete forces through the force contract ([`StepForces`]: contact
//! pass 2 and the held multi-rate forces, added chunk by chunk inside its parallel loop), and
//! while advancing a chunk it finds the largest displacement since the last neighbour-list build
//! on the new positions, which the next step's `neighbour_grid` uses for its rebuild check
//! ([`NeighbourList::moved`]) instead of a pass of its own (on 2 threads a parallel loop costs
//! about 2.5 us, as much as its work).

use crate::forces::StepForces;
use crate::neighbour::{NeighbourList, further};
use crate::parallel::{CHUNK, thread_share};
use crate::state::{Clock, Column, Gravity, HeldForces, Particles};
use bevy_ecs::prelude::*;
use bevy_ecs::system::SystemChangeTick;
use glam::DVec3;
use rayon::prelude::*;

/// System: adds the pending forces of the step ([`StepForces`]), advances velocities and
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
    let forces = StepForces::take(list.as_deref_mut(), held.as_deref_mut(), &p.radius, planar);
    let built = forces
        .neighbour_list()
        .filter(|l| l.reference_position.len() == n);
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
            forces.apply(start, f, t);
            let chunk = Chunk {
                x,
                v,
                w,
                f,
                t,
                inv_m,
                inv_i,
            };
            // Without a built list the displacement is measured from the origin and not used.
            match built {
                Some(l) => kick.advance(chunk, l.reference_position[start..].iter().copied()),
                None => kick.advance(chunk, std::iter::repeat(DVec3::ZERO)),
            }
        })
        .reduce(|| 0.0, f64::max);
    let measured = built.is_some();
    if measured && let Some(l) = list.as_deref_mut() {
        // The tick this run leaves on the particles (it changed them above).
        l.moved = Some((largest, ticks.this_run()));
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
    /// Advances the particles of `c` (see the module docs) under their complete forces, and
    /// resets their forces and torques. Returns the
    /// largest |x_new - x_ref|^2 \[m^2\] over the chunk, x_ref from `reference` (one per particle:
    /// the positions of the last list build; the caller passes the origin when there is no list
    /// and drops the value), taken here on the new position while it is in a register rather
    /// than in a second loop over the chunk (docs/PERFORMANCE.md gives the measured saving).
    #[inline(always)]
    fn advance(&self, c: Chunk, reference: impl Iterator<Item = DVec3>) -> f64 {
        let Kick { dt, g, planar } = *self;
        let masses = c.inv_m.iter().zip(c.inv_i);
        let state = c.x.iter_mut().zip(c.v).zip(c.w);
        let mut largest: f64 = 0.0;
        for ((((x, v), w), ((f, t), (inv_m, inv_i))), x_ref) in state
            .zip(c.f.iter_mut().zip(c.t).zip(masses))
            .zip(reference)
        {
            let mut vk = *v + dt * (*f * *inv_m + g);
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
