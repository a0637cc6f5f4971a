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
            for k in 0..x.len() {
                let mut vk = v[k] + dt * (f[k] * inv_m[k] + g);
                let mut wk = w[k] + (dt * inv_i[k]) * t[k];
                if planar {
                    vk.z = 0.0;
                    wk.x = 0.0;
                    wk.y = 0.0;
                }
                v[k] = vk;
                w[k] = wk;
                x[k] += dt * vk;
                f[k] = DVec3::ZERO;
                t[k] = DVec3::ZERO;
            }
        });
}
