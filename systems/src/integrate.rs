//! `integration`: the leapfrog (kick-drift) form of velocity Verlet, second order in time:
//!
//!   v(t + dt/2) = v(t - dt/2) + dt (F(t)/m + g),   x(t + dt) = x(t) + dt v(t + dt/2),
//!   omega(t + dt/2) = omega(t - dt/2) + dt T(t)/I,  I = (2/5) m R^2,
//!
//! with the quasi-2D constraint (v_z = 0, only omega_z) and the force/torque reset for the next
//! step. Gravity is the body acceleration g of the `gravity` system (no per-step pass of its own).

use crate::parallel::CHUNK;
use crate::state::{Clock, Column, Dimension, Gravity, Particles};
use bevy_ecs::prelude::*;
use glam::DVec3;
use rayon::prelude::*;

/// System: advances velocities and positions by one step and resets forces and torques.
pub fn leapfrog(
    clock: Res<Clock>,
    column: Res<Column>,
    gravity: Option<Res<Gravity>>,
    mut particles: ResMut<Particles>,
) {
    let dt = clock.dt;
    let g = gravity.map_or(DVec3::ZERO, |g| g.0);
    let planar = matches!(column.dimension, Dimension::Quasi2d { .. });
    let p = &mut *particles;
    p.position
        .par_chunks_mut(CHUNK)
        .zip(p.velocity.par_chunks_mut(CHUNK))
        .zip(p.angular_velocity.par_chunks_mut(CHUNK))
        .zip(p.force.par_chunks_mut(CHUNK))
        .zip(p.torque.par_chunks_mut(CHUNK))
        .zip(p.inv_mass.par_chunks(CHUNK))
        .zip(p.inv_inertia.par_chunks(CHUNK))
        .for_each(|((((((x, v), w), f), t), inv_m), inv_i)| {
            let masses = inv_m.iter().zip(inv_i);
            for ((((x, v), w), (f, t)), (inv_m, inv_i)) in x
                .iter_mut()
                .zip(v)
                .zip(w)
                .zip(f.iter_mut().zip(t))
                .zip(masses)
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
                *f = DVec3::ZERO;
                *t = DVec3::ZERO;
            }
        });
}
