//! The gas phase (docs/physics.md section 5): porosity, Di Felice drag with the pressure-gradient force
//! (model A) and the isothermal compressible volume-averaged gas, two-way coupled.
//!
//! - [`field`]: the staggered grid and the gas state as dense arrays in grid order
//!   ([`GasField`]), cloud-in-cell weights;
//! - [`porosity`]: eps per cell from the particles (`porosity` system);
//! - [`drag`]: Di Felice drag and f_p = -V_p grad p on the particles, the momentum source on the
//!   gas (`di_felice_drag` system);
//! - [`solver`]: the gas step (`gas` system).
//!
//! Multi-rate: the gas (coupling) step dt_f = m dt runs every m DEM steps (m = `GasField::every`,
//! chosen from the acoustic Courant condition or given) and advances the gas in `substeps`
//! acoustic sub-steps (more when the porosity field needs them, see `solver::wave_factor`). At
//! those steps, in step order: the porosity is recomputed (phase `DragCoupling`); the drag
//! coefficients are spread onto the faces, the gas takes its sub-steps with the drag implicit and
//! the particles frozen, and the particle forces are evaluated with the sub-step-averaged gas state
//! (phase `GasUpdate`); on the next DEM step `di_felice_drag` holds them (phase `DragCoupling`,
//! [`HeldForces`](crate::state::HeldForces)), and the integration pass adds them on every DEM
//! step. Particles move by < 1e-5 of a cell during a gas step of the reference case.
//!
//! Gas cells are also entities ([`GasCell`] with [`Porosity`], [`GasVelocity`], [`Pressure`],
//! [`GasDensity`], [`MomentumSource`]): a mirror of the field written by
//! [`sync_gas_components`] at the diagnostics rate.

pub mod drag;
pub mod field;
pub mod porosity;
pub mod solver;

pub use drag::{
    DiFeliceParams, GasParticleForces, di_felice_coefficient, di_felice_force, hold_gas_forces,
};
pub use field::{GasField, GasGrid, GasProperties};
pub use porosity::{PorosityMapping, PorosityParams, update_porosity};
pub use solver::{GasParams, SideWalls, advance, initialize};

use crate::state::{Clock, Gravity, Particles};
use bevy_ecs::prelude::*;
use glam::DVec3;
use serde::{Deserialize, Serialize};

/// A gas-cell entity: its index in grid order and its (i, j, k).
#[derive(Component, Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct GasCell {
    pub index: u32,
    pub ijk: [u32; 3],
}

/// Porosity eps of the cell (as seen by the gas) [-].
#[derive(Component, Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Porosity(pub f64);

/// Interstitial gas velocity at the cell centre [m/s].
#[derive(Component, Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct GasVelocity(pub DVec3);

/// Gas pressure \[Pa\].
#[derive(Component, Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Pressure(pub f64);

/// Gas density rho_g [kg/m^3].
#[derive(Component, Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct GasDensity(pub f64);

/// Drag momentum source on the gas of the cell, -sum of the particle drag attributed to it \[N\].
#[derive(Component, Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MomentumSource(pub DVec3);

/// Spawns one entity per gas cell (once; needs the [`GasField`]) and fills its components.
pub fn spawn_gas_cells(world: &mut World) {
    let Some(field) = world.get_resource::<GasField>() else {
        return;
    };
    let grid = field.grid;
    let existing = world.query::<&GasCell>().iter(world).count();
    if existing == 0 {
        world.spawn_batch((0..grid.cells()).map(|c| {
            let ijk = grid.coords(c).map(|v| v as u32);
            (
                GasCell {
                    index: c as u32,
                    ijk,
                },
                Porosity::default(),
                GasVelocity::default(),
                Pressure::default(),
                GasDensity::default(),
                MomentumSource::default(),
            )
        }));
    }
    sync_gas_components(world);
}

type GasCellComponents<'a> = (
    &'a GasCell,
    &'a mut Porosity,
    &'a mut GasVelocity,
    &'a mut Pressure,
    &'a mut GasDensity,
    &'a mut MomentumSource,
);

/// Writes the gas field into the gas-cell components (call at the diagnostics rate).
pub fn sync_gas_components(world: &mut World) {
    world.resource_scope(|world, field: Mut<GasField>| {
        let mut query = world.query::<GasCellComponents>();
        for (cell, mut eps, mut u, mut p, mut rho, mut s) in query.iter_mut(world) {
            let c = cell.index as usize;
            eps.0 = field.porosity[c];
            u.0 = field.cell_velocity(c);
            p.0 = field.pressure[c];
            rho.0 = field.density[c];
            s.0 = field.cell_momentum_source(c);
        }
    });
}

/// One gas step at DEM time `t` without the ECS: inlet velocity from the schedule, first-step
/// initialisation, drag coefficients, `substeps` acoustic sub-steps, sub-step averages, particle
/// forces (`drag` given: coupled).
pub fn coupled_gas_step(
    field: &mut GasField,
    params: &GasParams,
    g: DVec3,
    t: f64,
    p: &Particles,
    drag: Option<(&DiFeliceParams, &mut GasParticleForces)>,
) {
    let v_in = params.inlet_velocity_at(t);
    if !field.initialized {
        initialize(field, g, v_in);
    }
    let mut drag = drag;
    if let Some((d, forces)) = drag.as_mut() {
        drag::drag_coefficients(field, p, forces, d.two_way);
    }
    // Sub-steps: at least the configured ones, more where the porosity field raises the acoustic
    // bound above that of a uniform gas (deterministic: a function of the state).
    let r = solver::wave_factor(field).max(1.0);
    let c = field.gas.sound_speed_squared().sqrt();
    let needed =
        field.dt * (c * r.sqrt() + params.max_gas_speed) * solver::inverse_length(&field.grid)
            / params.cfl;
    let n = field.substeps.max(needed.ceil() as u64).max(1);
    field.wave_factor = r;
    field.substeps_used = n;
    let dt = field.dt / n as f64;
    if n == 1 {
        advance(field, params.side_walls, g, v_in, dt);
        for a in 0..3 {
            field.mean_velocity[a].clone_from(&field.velocity[a]);
            field.mean_pressure_gradient[a].clone_from(&field.pressure_gradient[a]);
        }
    } else {
        let zero = |f: &GasField| [0, 1, 2].map(|a| vec![0.0; f.grid.faces(a)]);
        let (mut su, mut sg, mut ss) = (zero(field), zero(field), zero(field));
        for _ in 0..n {
            advance(field, params.side_walls, g, v_in, dt);
            for a in 0..3 {
                for (acc, x) in su[a].iter_mut().zip(&field.velocity[a]) {
                    *acc += x;
                }
                for (acc, x) in sg[a].iter_mut().zip(&field.pressure_gradient[a]) {
                    *acc += x;
                }
                for (acc, x) in ss[a].iter_mut().zip(&field.momentum_source[a]) {
                    *acc += x;
                }
            }
        }
        let inv = 1.0 / n as f64;
        for a in 0..3 {
            for v in su[a]
                .iter_mut()
                .chain(sg[a].iter_mut())
                .chain(ss[a].iter_mut())
            {
                *v *= inv;
            }
        }
        field.mean_velocity = su;
        field.mean_pressure_gradient = sg;
        field.momentum_source = ss;
    }
    if let Some((d, forces)) = drag {
        drag::particle_forces(field, p, forces, d);
    }
}

/// System (`porosity`, phase DragCoupling): recomputes the porosity at the gas steps.
pub fn porosity_system(
    clock: Res<Clock>,
    params: Res<PorosityParams>,
    p: Res<Particles>,
    mut field: ResMut<GasField>,
) {
    if !clock.step.is_multiple_of(field.every) {
        return;
    }
    update_porosity(&mut field, &p, &params);
}

/// System (`gas`, phase GasUpdate): one gas step every `GasField::every` DEM steps, coupled to
/// the particles when the drag is installed.
pub fn gas_system(
    clock: Res<Clock>,
    gravity: Option<Res<Gravity>>,
    params: Res<GasParams>,
    drag: Option<Res<DiFeliceParams>>,
    forces: Option<ResMut<GasParticleForces>>,
    p: Res<Particles>,
    mut field: ResMut<GasField>,
) {
    if !clock.step.is_multiple_of(field.every) {
        return;
    }
    let g = gravity.map_or(DVec3::ZERO, |g| g.0);
    let mut forces = forces;
    let coupling = match (drag.as_deref(), forces.as_deref_mut()) {
        (Some(d), Some(f)) => Some((d, f)),
        _ => None,
    };
    coupled_gas_step(&mut field, &params, g, clock.time(), &p, coupling);
}

#[cfg(test)]
mod tests;
