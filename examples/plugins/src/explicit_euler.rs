//! `explicit_euler`: the forward (explicit) Euler integrator, first order in time,
//!
//!   x(t + dt) = x(t) + dt v(t),   v(t + dt) = v(t) + dt (F(t)/m + g),
//!   omega(t + dt) = omega(t) + dt T(t)/I,
//!
//! with the quasi-2D constraint (v_z = 0, only omega_z) and the force/torque reset for the next
//! step. F and T are the step's complete force and torque: what the systems added to the
//! particle arrays, plus what the force contract still holds (contact pass 2, the held
//! multi-rate forces: `triboflow::systems::forces`). It exists to show that contract: an
//! integrator written outside the triboflow crates keeps every force. For production runs the
//! built-in `integration` (leapfrog, second order, at the same cost) is the better choice.

use bevy_ecs::prelude::*;
use glam::DVec3;
use serde::{Deserialize, Serialize};
use triboflow::systems::StepSet;
use triboflow::systems::forces::StepForces;
use triboflow::systems::neighbour::NeighbourList;
use triboflow::systems::state::{Clock, Column, Gravity, HeldForces, Particles};
use triboflow::{Install, Params, SystemPlugin};

/// `explicit_euler` parameters (none).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Params)]
#[serde(default, deny_unknown_fields)]
pub struct ExplicitEuler {}

impl SystemPlugin for ExplicitEuler {
    const NAME: &'static str = "explicit_euler";
    const STEP: StepSet = StepSet::Integration;
    const DOC: &'static str = "Forward Euler (first order): x += dt v, then v += dt (F/m + g), omega += dt T/I; quasi-2D constraint; resets forces.";
    const PROVIDES: &'static [&'static str] = &["integration"];
    fn install(&self, ctx: &mut Install) -> anyhow::Result<()> {
        if ctx.every() != 1 {
            anyhow::bail!("explicit_euler must run on every step (every: 1)");
        }
        ctx.add_system(explicit_euler);
        Ok(())
    }
}

/// System: adds the pending forces of the step ([`StepForces`]), advances positions with the
/// old velocities and then the velocities, and resets forces and torques.
pub fn explicit_euler(
    clock: Res<Clock>,
    column: Res<Column>,
    gravity: Option<Res<Gravity>>,
    mut particles: ResMut<Particles>,
    mut list: Option<ResMut<NeighbourList>>,
    mut held: Option<ResMut<HeldForces>>,
) {
    let dt = clock.dt;
    let g = gravity.map_or(DVec3::ZERO, |g| g.0);
    let planar = column.dimension.is_quasi2d();
    let p = &mut *particles;
    let forces = StepForces::take(list.as_deref_mut(), held.as_deref_mut(), &p.radius, planar);
    forces.apply_all(&mut p.force, &mut p.torque);
    for i in 0..p.position.len() {
        p.position[i] += dt * p.velocity[i];
        let mut v = p.velocity[i] + dt * (p.force[i] * p.inv_mass[i] + g);
        let mut w = p.angular_velocity[i] + (dt * p.inv_inertia[i]) * p.torque[i];
        if planar {
            v.z = 0.0;
            w.x = 0.0;
            w.y = 0.0;
        }
        p.velocity[i] = v;
        p.angular_velocity[i] = w;
        p.force[i] = DVec3::ZERO;
        p.torque[i] = DVec3::ZERO;
    }
}
