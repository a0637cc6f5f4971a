//! `di_felice_drag`: gas-particle forces of model A (docs/physics.md section 5) and their momentum source.
//!
//! On each particle, with u the interstitial gas velocity and eps, rho_g interpolated to the
//! particle centre (cloud-in-cell, see `field`):
//!
//!   f_d = 0.5 C_d rho_g (pi d^2/4) eps^2 |u - v| (u - v) eps^(-chi) = beta_p (u - v),
//!   Re = rho_g d eps |u - v| / mu_g,  C_d = (0.63 + 4.8/sqrt(Re))^2,
//!   chi = 3.7 - 0.65 exp(-(1.5 - log10 Re)^2 / 2),
//!   beta_p = (pi/8) mu_g d eps^(1-chi) (0.63 sqrt(Re) + 4.8)^2   [kg/s]  (finite as Re -> 0),
//!
//! plus the pressure-gradient force f_p = -V_p grad p (grad p interpolated from the faces).
//!
//! Coupling, at every gas step (see `solver`): beta_p is evaluated with the slip of the old gas
//! velocity (Picard linearisation) and spread onto the velocity faces with the same weights w_pf
//! that interpolate u to the particle; the gas advances its sub-steps with the drag implicit
//! (particles frozen); then f_d = beta_p (u(x_p) - v_p) and f_p = -V_p grad p(x_p) are evaluated
//! with the sub-step averages of the face velocity and of the pressure gradient that acted on the
//! gas. The drag being linear in u, the sum of the particle drag equals minus the (averaged) sum
//! of the gas momentum sources to round-off; with the face porosity built from the same weights,
//! the pressure forces on gas and particles add up exactly to -grad p. The forces are held and
//! added to the particles on every DEM step until the next gas step.

use super::field::{ChunkDeposit, GasField, Nodes};
use crate::Params;
use crate::parallel::{CHUNK, thread_share};
use crate::renumber::{Permutation, Renumber};
use crate::state::{HeldForces, Particles};
use bevy_ecs::prelude::*;
use glam::DVec3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Parameters of the `di_felice_drag` system.
#[derive(Resource, Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Params)]
#[serde(default, deny_unknown_fields)]
pub struct DiFeliceParams {
    /// Apply the pressure-gradient force f_p = -V_p grad p (model A).
    #[param(unit = "-", default = true)]
    pub pressure_gradient_force: bool,
    /// Give the gas the equal and opposite drag (two-way coupling); false: one-way (the gas does
    /// not feel the particles' drag, only their volume).
    #[param(unit = "-", default = true)]
    pub two_way: bool,
}

/// The gas forces on every particle of the last gas step, applied on every DEM step.
#[derive(Resource, Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct GasParticleForces {
    /// Linearised drag coefficient beta_p [kg/s].
    pub beta: Vec<f64>,
    /// Drag f_d \[N\].
    pub drag: Vec<DVec3>,
    /// Pressure-gradient force f_p \[N\].
    pub pressure: Vec<DVec3>,
    /// f_d + f_p, what every DEM step adds \[N\].
    pub total: Vec<DVec3>,
}

impl GasParticleForces {
    fn resize(&mut self, n: usize) {
        self.beta.resize(n, 0.0);
        self.drag.resize(n, DVec3::ZERO);
        self.pressure.resize(n, DVec3::ZERO);
        self.total.resize(n, DVec3::ZERO);
    }

    /// Sum of the particle drag forces (in particle order) \[N\].
    pub fn total_drag(&self) -> DVec3 {
        self.drag.iter().copied().sum()
    }
}

/// Di Felice exponent chi(Re) [-] (3.7 in the Stokes limit).
#[inline(always)]
pub fn di_felice_chi(re: f64) -> f64 {
    if re > 1e-300 {
        let l = 1.5 - re.log10();
        3.7 - 0.65 * (-0.5 * l * l).exp()
    } else {
        3.7
    }
}

/// Drag coefficient C_d(Re) = (0.63 + 4.8/sqrt(Re))^2 [-].
pub fn di_felice_cd(re: f64) -> f64 {
    let s = 0.63 + 4.8 / re.sqrt();
    s * s
}

/// Linearised Di Felice coefficient beta_p [kg/s] with f_d = beta_p (u - v), for a sphere of
/// diameter `d` \[m\] at porosity `eps` with slip speed `slip` = |u - v| [m/s] in gas of density
/// `rho` [kg/m^3] and viscosity `mu` [Pa s].
#[inline(always)]
pub fn di_felice_coefficient(d: f64, eps: f64, slip: f64, rho: f64, mu: f64) -> f64 {
    let re = rho * d * eps * slip / mu;
    let chi = if re > 1e-300 {
        let l = 1.5 - re.ln() * std::f64::consts::LOG10_E;
        3.7 - 0.65 * (-0.5 * l * l).exp()
    } else {
        3.7
    };
    let s = 0.63 * re.sqrt() + 4.8;
    std::f64::consts::FRAC_PI_8 * mu * d * s * s * ((1.0 - chi) * eps.ln()).exp()
}

/// Di Felice drag f_d \[N\] on a sphere of diameter `d` with gas-minus-particle velocity `slip`.
pub fn di_felice_force(d: f64, eps: f64, slip: DVec3, rho: f64, mu: f64) -> DVec3 {
    di_felice_coefficient(d, eps, slip.length(), rho, mu) * slip
}

/// First half of the coupling at a gas step: beta_p of every particle from the current gas
/// state, spread onto the faces (`drag_coefficient`, `drag_particle_momentum`; zero unless
/// `two_way`). Parallel over the fixed particle chunks, each spreading into its own part of the
/// face arrays ([`ChunkDeposit`]), the parts then added in chunk order (deterministic on any
/// thread count).
pub fn drag_coefficients(
    field: &mut GasField,
    p: &Particles,
    forces: &mut GasParticleForces,
    two_way: bool,
) {
    forces.resize(p.len());
    if field.grid.n[2] == 1 {
        drag_coefficients_k::<4>(field, p, forces, two_way)
    } else {
        drag_coefficients_k::<8>(field, p, forces, two_way)
    }
}

fn drag_coefficients_k<const K: usize>(
    field: &mut GasField,
    p: &Particles,
    forces: &mut GasParticleForces,
    two_way: bool,
) {
    let f = &*field;
    let grid = f.grid;
    let mu = f.gas.viscosity;
    let active = [grid.active(0), grid.active(1), grid.active(2)];
    // Per chunk: beta of each particle and its face stencils; with `two_way`, per active axis
    // a the parts of sum w beta and sum w beta v_a over the faces the chunk reaches.
    let parts: Vec<[Option<(ChunkDeposit, ChunkDeposit)>; 3]> = forces
        .beta
        .par_chunks_mut(CHUNK)
        .enumerate()
        .with_min_len(thread_share(p.len().div_ceil(CHUNK)))
        .map(|(c, betas)| {
            let mut stencils: Vec<[Nodes<K>; 3]> = Vec::with_capacity(betas.len());
            for (k, beta) in betas.iter_mut().enumerate() {
                let i = c * CHUNK + k;
                let (x, v) = (p.position[i], p.velocity[i]);
                let w = grid.point_weights(x);
                let cells: Nodes<K> = grid.cell_nodes(&w);
                let eps = cells.interpolate(&f.porosity);
                let rho = cells.interpolate(&f.density);
                let mut faces = [cells; 3];
                let mut u = DVec3::ZERO;
                for a in 0..3 {
                    if active[a] {
                        faces[a] = grid.face_nodes(a, &w);
                        u[a] = faces[a].interpolate(&f.velocity[a]);
                    }
                }
                *beta = di_felice_coefficient(2.0 * p.radius[i], eps, (u - v).length(), rho, mu);
                stencils.push(faces);
            }
            [0, 1, 2].map(|a| {
                if !(two_way && active[a]) {
                    return None;
                }
                let span = || ChunkDeposit::spanning(stencils.iter().map(|s| &s[a]));
                let (mut sum_b, mut sum_bv) = (span(), span());
                for (k, s) in stencils.iter().enumerate() {
                    let (b, i) = (betas[k], c * CHUNK + k);
                    sum_b.deposit(&s[a], b);
                    sum_bv.deposit(&s[a], b * p.velocity[i][a]);
                }
                Some((sum_b, sum_bv))
            })
        })
        .collect();
    for a in 0..3 {
        field.drag_coefficient[a].fill(0.0);
        field.drag_particle_momentum[a].fill(0.0);
    }
    for part in &parts {
        for (a, axis) in part.iter().enumerate() {
            if let Some((sum_b, sum_bv)) = axis {
                sum_b.add_to(&mut field.drag_coefficient[a]);
                sum_bv.add_to(&mut field.drag_particle_momentum[a]);
            }
        }
    }
}

/// Second half at a gas step, after the gas update: f_d = beta_p (u_new(x_p) - v_p) and
/// f_p = -V_p grad p(x_p) for every particle, u_new and grad p the averages over the acoustic
/// sub-steps (`mean_velocity`, `mean_pressure_gradient`): the drag is linear in u_new, so its sum
/// is still minus the (averaged) gas momentum source to round-off.
pub fn particle_forces(
    field: &GasField,
    p: &Particles,
    forces: &mut GasParticleForces,
    params: &DiFeliceParams,
) {
    forces.resize(p.len());
    if field.grid.n[2] == 1 {
        particle_forces_k::<4>(field, p, forces, params)
    } else {
        particle_forces_k::<8>(field, p, forces, params)
    }
}

fn particle_forces_k<const K: usize>(
    f: &GasField,
    p: &Particles,
    forces: &mut GasParticleForces,
    params: &DiFeliceParams,
) {
    let grid = f.grid;
    let with_pressure = params.pressure_gradient_force;
    let active = [grid.active(0), grid.active(1), grid.active(2)];
    let GasParticleForces {
        beta,
        drag,
        pressure,
        total,
    } = forces;
    drag.par_chunks_mut(CHUNK)
        .zip(pressure.par_chunks_mut(CHUNK))
        .zip(total.par_chunks_mut(CHUNK))
        .enumerate()
        .with_min_len(thread_share(p.len().div_ceil(CHUNK)))
        .for_each(|(c, ((fd, fp), ft))| {
            for k in 0..fd.len() {
                let i = c * CHUNK + k;
                let x = p.position[i];
                let w = grid.point_weights(x);
                let mut u = DVec3::ZERO;
                let mut grad = DVec3::ZERO;
                for a in 0..3 {
                    if active[a] {
                        let s: Nodes<K> = grid.face_nodes(a, &w);
                        u[a] = s.interpolate(&f.mean_velocity[a]);
                        grad[a] = s.interpolate(&f.mean_pressure_gradient[a]);
                    }
                }
                fd[k] = beta[i] * (u - p.velocity[i]);
                fp[k] = if with_pressure {
                    let r = p.radius[i];
                    -(4.0 / 3.0 * std::f64::consts::PI * r * r * r) * grad
                } else {
                    DVec3::ZERO
                };
                ft[k] = fd[k] + fp[k];
            }
        });
}

/// System (`di_felice_drag`, every DEM step): holds the gas forces f_d + f_p of the last gas
/// step ([`HeldForces`]: the integration pass adds them on every step), again whenever a gas
/// step changed them.
pub fn hold_gas_forces(
    forces: Res<GasParticleForces>,
    particles: Res<Particles>,
    mut held: ResMut<HeldForces>,
) {
    if forces.total.len() == particles.len() {
        held.refresh("di_felice_drag", forces.is_changed(), &forces.total);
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
