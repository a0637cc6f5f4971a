//! `gas`: isothermal compressible volume-averaged gas (docs/physics.md section 5, "model A") on a staggered
//! grid, explicit acoustic step with the drag implicit.
//!
//! Equations, with m = eps rho_g the gas mass per cell volume and u the interstitial velocity:
//!
//!   dm/dt + div(m u) = 0,
//!   m (du/dt + u . grad u) = -eps grad p + eps mu_g lap u + m g - F_pf / V,     p = (m/eps) R T / M,
//!
//! F_pf / V the drag of the particles in the control volume per volume (the viscous stress is
//! simplified to eps mu_g lap u: the grad-eps and bulk terms are dropped; they matter little next
//! to the drag in the bed and to the pressure term everywhere).
//!
//! Face values (face between cells L and R along axis a): porosity eps_f of the face control
//! volume (from the particles, see `field` and `porosity`), density rho_f = (rho_L + rho_R)/2,
//! gas mass m_f = eps_f rho_f V_f, interstitial velocity u_f. Solved faces: interior ones and the
//! outlet; prescribed: walls (u = 0) and the inlet (u = v_g/eps_f), whose pressure gradient follows
//! from the steady balance of their half cell (`update_pressure_gradient`). With eps_f built from
//! the same weights that give the particles grad p, the pressure forces on gas and particles,
//! sum_f eps_f V_f dp_f + sum_p V_p dp(x_p), add up exactly to sum_f V_f dp_f = -A dp over the
//! column: the bed weight and the pressure drop balance without a discretisation remainder.
//!
//! Stability: the acoustic operator has the coefficients eps_f/eps_c; its Gershgorin bound
//! relative to a uniform gas, `wave_factor`, is 1 in uniform regions and exceeds it where a face
//! control volume holds less solid than an adjacent cell (bed surfaces, clusters); each gas step
//! uses enough sub-steps that dt_sub (c sqrt(wave_factor) + max_gas_speed) sqrt(sum 1/h_a^2) <=
//! cfl, so the forward-backward step stays within its limit whatever the particles do.
//!
//! One gas step of length dt_f (forward-backward):
//!
//! 1. predictor on every free face: u* = u + dt_f (-(dp/dx_a)/rho_f + g_a + mu lap u / rho_f -
//!    u . grad u) with the pressure of the old step, first-order upwind convection (transverse
//!    velocity from the cell centres), tangential ghosts at the walls;
//! 2. implicit drag: m_f V_f u_new = m_f V_f u* - dt_f (B u_new - B_v) (V_f = V, V/2 on the outlet
//!    face), with B = sum_p w_pf beta_p and
//!    B_v = sum_p w_pf beta_p v_p (see `drag`): u_new = (m_f V_f u* + dt_f B_v)/(m_f V_f + dt_f B); the
//!    gas gets the momentum source S_f = -(B u_new - B_v), whose sum over the faces is exactly minus
//!    the sum of the particles' drag beta_p (u_new(x_p) - v_p);
//! 3. continuity with the new velocity, mass flux per area eps_f rho_up u_f (rho upwind) on every
//!    solved face, rho_g v_g (v_g the superficial inlet velocity, rho_g of the first cell) on the inlet;
//!    the mass that enters and leaves is booked, so inflow - outflow = change of mass to round-off;
//! 4. equation of state p = (m/eps) c^2, c^2 = R T/M, and the face pressure gradients.
//!
//! Boundaries: inlet at y = 0 (mass flux rho_g v_g, u_x = u_z = 0 there), outlet at y = h with a
//! ghost cell holding p = 2 p0 - p_top (p0 on the outlet plane) and zero-gradient velocity, side
//! walls u_n = 0 and no-slip (ghost -u) or free-slip (ghost u) for the tangential velocity.
//! The initial state (at the first gas step, from the porosity of that step) is the discrete
//! hydrostatic balance of every face with p0 on the outlet plane and u_y = v_g/eps_f. The
//! pressure on the inlet plane, p(row 0) - (h/2) dp/dy(inlet face), gives the pressure drop.
//!
//! When the porosity changes (particles move), the gas mass m of a cell is kept and its density
//! and pressure follow: the displaced gas is pushed out by the pressure it builds.

use super::field::GasField;
use crate::Params;
use bevy_ecs::prelude::*;
use glam::DVec3;
use serde::{Deserialize, Serialize};

/// Tangential gas velocity condition on the side walls.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum SideWalls {
    /// u_t = 0 on the wall (the default).
    #[default]
    NoSlip,
    /// Zero tangential stress.
    FreeSlip,
}

/// Parameters of the `gas` system.
#[derive(Resource, Clone, Debug, PartialEq, Serialize, Deserialize, Params)]
#[serde(default, deny_unknown_fields)]
pub struct GasParams {
    /// Gas cells (nx, ny, nz), at least (1, 2, 1); nz is ignored (1) in quasi-2D.
    #[param(unit = "-", default = (10, 80, 1))]
    pub cells: (usize, usize, usize),
    /// Superficial inlet velocity v_g (when `schedule` is empty).
    #[param(unit = "m/s", default = 0.0, finite)]
    pub inlet_velocity: f64,
    /// Piecewise-linear inlet schedule [(t, v_g), ...], times ascending; constant before the
    /// first and after the last point. Empty: the constant `inlet_velocity`.
    #[param(unit = "(s, m/s)")]
    pub schedule: Vec<(f64, f64)>,
    /// `NoSlip` or `FreeSlip` for the tangential gas velocity on the side walls.
    #[param(unit = "-", default = SideWalls::NoSlip)]
    pub side_walls: SideWalls,
    /// Acoustic Courant number that sets the gas period when `every` is 1 (explicit acoustic
    /// step: at most 1).
    #[param(unit = "-", default = 0.8, above = 0.0, max = 1.0)]
    pub cfl: f64,
    /// Acoustic sub-steps per gas (coupling) step: the particles' drag, porosity and forces are
    /// updated once per gas step, the gas advances `substeps` times with them (frozen particle
    /// velocities) and the particles get the drag of the sub-step-averaged gas velocity.
    #[param(unit = "-", default = 1, min = 1)]
    pub substeps: u64,
    /// Gas speed bound added to the sound speed c when choosing the period.
    #[param(unit = "m/s", default = 5.0, min = 0.0)]
    pub max_gas_speed: f64,
    /// Molar mass M of the ideal gas.
    #[param(unit = "kg/mol", default = 0.0288, above = 0.0)]
    pub molar_mass: f64,
    /// Temperature T (isothermal).
    #[param(unit = "K", default = 293.0, above = 0.0)]
    pub temperature: f64,
    /// Dynamic viscosity mu_g.
    #[param(unit = "Pa s", default = 1.8e-5, above = 0.0)]
    pub viscosity: f64,
    /// Outlet pressure p0.
    #[param(unit = "Pa", default = 101_325.0, above = 0.0)]
    pub outlet_pressure: f64,
}

impl GasParams {
    pub fn properties(&self) -> super::field::GasProperties {
        super::field::GasProperties {
            molar_mass: self.molar_mass,
            temperature: self.temperature,
            viscosity: self.viscosity,
            outlet_pressure: self.outlet_pressure,
        }
    }

    /// The checks the ranges of [`Params`] cannot state: the cell counts and the schedule's
    /// order (the message names the parameter).
    pub fn validate(&self) -> Result<(), String> {
        let (nx, ny, nz) = self.cells;
        if nx < 1 || ny < 2 || nz < 1 {
            return Err(format!(
                "cells must be at least (1, 2, 1), got {:?}",
                self.cells
            ));
        }
        for w in self.schedule.windows(2) {
            if w[1].0.is_nan() || w[1].0 < w[0].0 {
                return Err(format!(
                    "schedule times must ascend, got {} after {}",
                    w[1].0, w[0].0
                ));
            }
        }
        Ok(())
    }

    /// Superficial inlet velocity v_g(t) [m/s].
    pub fn inlet_velocity_at(&self, t: f64) -> f64 {
        let s = &self.schedule;
        match s.len() {
            0 => self.inlet_velocity,
            _ if t <= s[0].0 => s[0].1,
            _ if t >= s[s.len() - 1].0 => s[s.len() - 1].1,
            _ => {
                let k = s.partition_point(|&(ti, _)| ti <= t);
                let ((t0, v0), (t1, v1)) = (s[k - 1], s[k]);
                if t1 > t0 {
                    v0 + (v1 - v0) * (t - t0) / (t1 - t0)
                } else {
                    v1
                }
            }
        }
    }

    /// Largest |v_g| of the run [m/s].
    pub fn max_inlet_velocity(&self) -> f64 {
        self.schedule
            .iter()
            .map(|&(_, v)| v.abs())
            .fold(self.inlet_velocity.abs(), f64::max)
    }
}

/// Acoustic limit factor sqrt(sum over active axes of 1/h_a^2) [1/m].
pub fn inverse_length(grid: &super::field::GasGrid) -> f64 {
    (0..3)
        .filter(|&a| grid.active(a))
        .map(|a| grid.h[a].powi(-2))
        .sum::<f64>()
        .sqrt()
}

/// Gas period in DEM steps from the acoustic condition on the sub-step,
/// (dt_f / substeps) (c + max_gas_speed) sqrt(sum 1/h^2) <= cfl.
pub fn period_from_cfl(grid: &super::field::GasGrid, params: &GasParams, dt_dem: f64) -> u64 {
    let c = params.properties().sound_speed_squared().sqrt();
    let dt_max = params.cfl / ((c + params.max_gas_speed) * inverse_length(grid));
    ((params.substeps as f64 * dt_max / dt_dem).floor() as u64).max(1)
}

/// Sets the initial gas state from the current porosity: discrete hydrostatic balance of every
/// y-face (p0 on the outlet plane), u_y = v_in/eps_f on the y-faces, u_x = u_z = 0.
pub fn initialize(f: &mut GasField, g: DVec3, v_in: f64) {
    let grid = f.grid;
    let c2 = f.gas.sound_speed_squared();
    let p0 = f.gas.outlet_pressure;
    let (h, gy, ny) = (grid.h[1], g.y, grid.n[1]);
    // Face balance -eps_f (p_R - p_L)/h + eps_f (rho_L + rho_R)/2 g_y = 0 (eps_f drops out);
    // outlet face -eps_f 2 (p0 - p_L)/h + eps_f rho_L g_y = 0.
    let ratio = (1.0 / h - 0.5 * gy / c2) / (1.0 / h + 0.5 * gy / c2);
    for k in 0..grid.n[2] {
        for i in 0..grid.n[0] {
            f.pressure[grid.cell(i, ny - 1, k)] = p0 / (1.0 + gy * h / (2.0 * c2));
            for j in (0..ny - 1).rev() {
                f.pressure[grid.cell(i, j, k)] = f.pressure[grid.cell(i, j + 1, k)] * ratio;
            }
        }
    }
    for c in 0..grid.cells() {
        f.density[c] = f.pressure[c] / c2;
        f.mass[c] = f.porosity[c] * f.density[c];
    }
    for a in 0..3 {
        f.velocity[a].fill(0.0);
        f.momentum_source[a].fill(0.0);
    }
    for (u, eps) in f.velocity[1].iter_mut().zip(&f.face_porosity[1]) {
        *u = v_in / eps;
    }
    f.inlet_velocity = v_in;
    update_pressure_gradient(f, g);
    for a in 0..3 {
        f.mean_velocity[a].clone_from(&f.velocity[a]);
        f.mean_pressure_gradient[a].clone_from(&f.pressure_gradient[a]);
    }
    f.initialized = true;
}

/// Calls `$axis_fn::<A>(args)` for every active axis A in order: the face loops are generic over
/// their axis, so that the index arithmetic along it (`c[A]`, the neighbours at +-1 along A) is
/// fixed at compile time instead of computed on arrays indexed at run time (the serial gas loops
/// run on every face of every acoustic sub-step).
macro_rules! for_each_active_axis {
    ($grid:expr, $axis_fn:ident($($arg:expr),*)) => {
        let grid: super::field::GasGrid = $grid;
        for a in (0..3).filter(|&a| grid.active(a)) {
            match a {
                0 => $axis_fn::<0>($($arg),*),
                1 => $axis_fn::<1>($($arg),*),
                _ => $axis_fn::<2>($($arg),*),
            }
        }
    };
}

/// Whether face index `i` along axis a has a prescribed velocity (walls, inlet) rather than a
/// solved one (interior faces, the outlet).
#[inline(always)]
fn prescribed(grid: &super::field::GasGrid, a: usize, i: usize) -> bool {
    i == 0 || (i == grid.n[a] && a != 1)
}

/// Pressure gradient on every face of the active axes [Pa/m]: `solved_pressure_gradient` on the
/// solved faces, `prescribed_pressure_gradient` on the walls and the inlet.
pub fn update_pressure_gradient(f: &mut GasField, g: DVec3) {
    solved_pressure_gradient(f);
    prescribed_pressure_gradient(f, g);
}

/// Pressure gradient on the solved faces from the cell pressures (the outlet against p0 half a
/// cell away) [Pa/m].
pub fn solved_pressure_gradient(f: &mut GasField) {
    for_each_active_axis!(f.grid, solved_pressure_gradient_along(f));
}

/// [`solved_pressure_gradient`] on the faces of axis A.
fn solved_pressure_gradient_along<const A: usize>(f: &mut GasField) {
    let grid = f.grid;
    let p0 = f.gas.outlet_pressure;
    let d = grid.face_dims(A);
    let inv_h = grid.inv_h[A];
    for k in 0..d[2] {
        for j in 0..d[1] {
            for i in 0..d[0] {
                let c = [i, j, k];
                if prescribed(&grid, A, c[A]) {
                    continue;
                }
                let mut cl = c;
                cl[A] -= 1;
                let l = grid.cell(cl[0], cl[1], cl[2]);
                let dp = if c[A] == grid.n[A] {
                    2.0 * (p0 - f.pressure[l])
                } else {
                    f.pressure[grid.cell(i, j, k)] - f.pressure[l]
                };
                f.pressure_gradient[A][grid.face(A, c)] = dp * inv_h;
            }
        }
    }
}

/// Pressure gradient on the prescribed faces (walls, inlet) from the steady momentum balance of
/// their half-cell control volume, eps_f dp/dx_a V_f = S_f + m_f g_a V_f, i.e.
/// dp/dx_a = S_f/(eps_f V_f) + rho g_a (the gas there carries the drag of its particles) [Pa/m].
pub fn prescribed_pressure_gradient(f: &mut GasField, g: DVec3) {
    for_each_active_axis!(f.grid, prescribed_pressure_gradient_along(f, g));
}

/// [`prescribed_pressure_gradient`] on the faces of axis A.
fn prescribed_pressure_gradient_along<const A: usize>(f: &mut GasField, g: DVec3) {
    let grid = f.grid;
    let half_volume = 0.5 * grid.volume();
    let d = grid.face_dims(A);
    for k in 0..d[2] {
        for j in 0..d[1] {
            for i in 0..d[0] {
                let c = [i, j, k];
                if !prescribed(&grid, A, c[A]) {
                    continue;
                }
                let face = grid.face(A, c);
                let mut cc = c;
                if c[A] == grid.n[A] {
                    cc[A] -= 1;
                }
                let rho = f.density[grid.cell(cc[0], cc[1], cc[2])];
                f.pressure_gradient[A][face] = f.momentum_source[A][face]
                    / (f.face_porosity[A][face] * half_volume)
                    + rho * g[A];
            }
        }
    }
}

/// Gershgorin bound of the discrete acoustic operator relative to that of a uniform gas,
/// max over cells of sum_faces 2 eps_f/(h_a^2 d_f) / (eps_c 4 sum_a 1/h_a^2) (d_f = 1 inside,
/// 1/2 for the outlet): the acoustic Courant limit shrinks by its square root where it exceeds 1
/// (a dense cell whose face control volumes hold less solid than itself).
pub fn wave_factor(f: &GasField) -> f64 {
    let grid = f.grid;
    let norm: f64 = 4.0
        * (0..3)
            .filter(|&a| grid.active(a))
            .map(|a| grid.inv_h[a] * grid.inv_h[a])
            .sum::<f64>();
    // Per axis, the term of each free face, 2 w eps_f / h_a^2 (w = 2 on the outlet), added to
    // the cell's sum in the order lower face, upper face, axis by axis.
    let mut sum = vec![0.0; grid.cells()];
    for a in (0..3).filter(|&a| grid.active(a)) {
        let h2 = grid.inv_h[a] * grid.inv_h[a];
        let eps = &f.face_porosity[a];
        let stride = grid.face_stride(a);
        for (c, ijk) in grid.cells_ijk() {
            let lo = grid.face(a, ijk);
            for (face, along) in [(lo, ijk[a]), (lo + stride, ijk[a] + 1)] {
                if prescribed(&grid, a, along) {
                    continue;
                }
                let weight = if along == grid.n[a] { 2.0 } else { 1.0 };
                sum[c] += 2.0 * weight * eps[face] * h2;
            }
        }
    }
    sum.iter()
        .zip(&f.porosity)
        .fold(0.0, |worst: f64, (s, eps)| worst.max(s / (eps * norm)))
}

/// One acoustic step of length `dt` with superficial inlet velocity `v_in` and gravity `g` (see
/// the module docs). The drag arrays `drag_coefficient` and `drag_particle_momentum` must hold
/// the particle contributions (zero for a gas without particles).
pub fn advance(f: &mut GasField, walls: SideWalls, g: DVec3, v_in: f64, dt: f64) {
    let grid = f.grid;
    let n = grid.n;
    let nc = grid.cells();
    let c2 = f.gas.sound_speed_squared();
    let p0 = f.gas.outlet_pressure;
    let rho0 = p0 / c2;
    let wall_ghost = match walls {
        SideWalls::NoSlip => -1.0,
        SideWalls::FreeSlip => 1.0,
    };

    // The porosity may have changed since the last step: the gas mass is kept (conservation), so
    // density and pressure follow.
    for c in 0..nc {
        f.density[c] = f.mass[c] / f.porosity[c];
        f.pressure[c] = f.density[c] * c2;
    }

    // The pressure gradient that acts in this step (forward-backward: the old pressure).
    solved_pressure_gradient(f);

    // Inlet faces carry the interstitial inlet velocity v_g / eps_f.
    for k in 0..n[2] {
        for i in 0..n[0] {
            let face = grid.face(1, [i, 0, k]);
            f.velocity[1][face] = v_in / f.face_porosity[1][face];
        }
    }

    // Cell-centred velocity per axis (the transverse velocity of the convection term).
    let mut centre = [vec![0.0; nc], vec![0.0; nc], vec![0.0; nc]];
    for (b, centre_b) in centre.iter_mut().enumerate() {
        if !grid.active(b) {
            continue;
        }
        let stride = grid.face_stride(b);
        for ((_, ijk), uc) in grid.cells_ijk().zip(centre_b.iter_mut()) {
            let fc = grid.face(b, ijk);
            *uc = 0.5 * (f.velocity[b][fc] + f.velocity[b][fc + stride]);
        }
    }

    // 1 + 2: momentum predictor with the old pressure, then the implicit drag, on the solved faces;
    // the drag source of the prescribed faces.
    let sub_step = SubStep { dt, g, wall_ghost };
    let mut umax: f64 = 0.0;
    for_each_active_axis!(grid, momentum_along(f, &centre, &sub_step, &mut umax));

    // 3: continuity with the new velocity, mass flux per unit area G = eps_f rho_up u.
    let mut dm = vec![0.0; nc];
    let mut flow = BoundaryFlow {
        v_in,
        rho0,
        inflow: 0.0,
        outflow: 0.0,
    };
    for_each_active_axis!(grid, continuity_along(f, &mut dm, &mut flow));
    let area_y = grid.area(1);
    f.mass_in += dt * area_y * flow.inflow;
    f.mass_out += dt * area_y * flow.outflow;

    // 4: equation of state. `pressure_gradient` keeps the gradient that acted in this step (the
    // particles get the same one: see `drag`).
    prescribed_pressure_gradient(f, g);
    for (c, dmc) in dm.iter().enumerate() {
        f.mass[c] += dt * dmc;
        f.density[c] = f.mass[c] / f.porosity[c];
        f.pressure[c] = f.density[c] * c2;
    }
    f.inlet_velocity = v_in;
    f.courant = dt * (c2.sqrt() + umax) * inverse_length(&grid);
    f.steps += 1;
    f.time += dt;
}

/// Time step, gravity and tangential wall ghost factor of one acoustic sub-step.
struct SubStep {
    dt: f64,
    g: DVec3,
    wall_ghost: f64,
}

/// Steps 1 + 2 of [`advance`] on the faces of axis A (`centre`: the cell-centred velocity per
/// axis): the new face velocity, the momentum source of every face, the largest |u| into `umax`.
fn momentum_along<const A: usize>(
    f: &mut GasField,
    centre: &[Vec<f64>; 3],
    step: &SubStep,
    umax: &mut f64,
) {
    let SubStep { dt, g, wall_ghost } = *step;
    let grid = f.grid;
    let n = grid.n;
    let vol = grid.volume();
    let mu = f.gas.viscosity;
    let d = grid.face_dims(A);
    let stride = [1, d[0], d[0] * d[1]];
    let mut new_u = f.velocity[A].clone();
    let (ua, beta, bv, eps) = (
        &f.velocity[A],
        &f.drag_coefficient[A],
        &f.drag_particle_momentum[A],
        &f.face_porosity[A],
    );
    let source = &mut f.momentum_source[A];
    for k in 0..d[2] {
        for j in 0..d[1] {
            for i in 0..d[0] {
                let c = [i, j, k];
                let face = grid.face(A, c);
                if prescribed(&grid, A, c[A]) {
                    source[face] = -(beta[face] * ua[face] - bv[face]);
                    continue;
                }
                let mut cl = c;
                cl[A] -= 1;
                let l = grid.cell(cl[0], cl[1], cl[2]);
                let top = c[A] == n[A];
                let r = if top { l } else { grid.cell(i, j, k) };
                let rho_f = if top {
                    f.density[l]
                } else {
                    0.5 * (f.density[l] + f.density[r])
                };
                let dp_dx = f.pressure_gradient[A][face];
                let u = ua[face];
                let u_lo = ua[face - stride[A]];
                let u_hi = if top { u } else { ua[face + stride[A]] };
                let inv_h = grid.inv_h[A];
                let mut lap = (u_hi - 2.0 * u + u_lo) * inv_h * inv_h;
                let mut conv = u * if u > 0.0 { u - u_lo } else { u_hi - u } * inv_h;
                for b in 0..3 {
                    if b == A || !grid.active(b) {
                        continue;
                    }
                    let (ghost_lo, ghost_hi) = if b == 1 {
                        (-u, u)
                    } else {
                        (wall_ghost * u, wall_ghost * u)
                    };
                    let u_m = if c[b] > 0 {
                        ua[face - stride[b]]
                    } else {
                        ghost_lo
                    };
                    let u_p = if c[b] + 1 < n[b] {
                        ua[face + stride[b]]
                    } else {
                        ghost_hi
                    };
                    let inv_hb = grid.inv_h[b];
                    lap += (u_p - 2.0 * u + u_m) * inv_hb * inv_hb;
                    let ub = 0.5 * (centre[b][l] + centre[b][r]);
                    conv += ub * if ub > 0.0 { u - u_m } else { u_p - u } * inv_hb;
                }
                // eps cancels in -eps grad p / (eps rho) and eps mu lap u / (eps rho).
                let accel = -dp_dx / rho_f + g[A] + mu * lap / rho_f - conv;
                let u_star = u + dt * accel;
                // Gas mass of the face control volume (the outlet's is the upper half cell).
                let inertia = eps[face] * rho_f * if top { 0.5 * vol } else { vol };
                let u_new = (inertia * u_star + dt * bv[face]) / (inertia + dt * beta[face]);
                source[face] = -(beta[face] * u_new - bv[face]);
                new_u[face] = u_new;
                *umax = umax.max(u_new.abs());
            }
        }
    }
    f.velocity[A] = new_u;
}

/// Inlet velocity and outlet ghost density of a sub-step, and the mass fluxes per area through
/// the inlet and the outlet summed over their faces [kg/(m^2 s)].
struct BoundaryFlow {
    v_in: f64,
    rho0: f64,
    inflow: f64,
    outflow: f64,
}

/// Step 3 of [`advance`] on the faces of axis A: the mass flux through each face into `dm` (per
/// cell volume and time), the inlet and outlet fluxes into `flow`.
fn continuity_along<const A: usize>(f: &GasField, dm: &mut [f64], flow: &mut BoundaryFlow) {
    let grid = f.grid;
    let n = grid.n;
    let d = grid.face_dims(A);
    let inv_h = grid.inv_h[A];
    let (v_in, rho0) = (flow.v_in, flow.rho0);
    // Walls (x, z ends) carry no flux: only the interior faces and the y ends.
    let range = |b: usize| {
        if b == A {
            if A == 1 { 0..n[A] + 1 } else { 1..n[A] }
        } else {
            0..d[b]
        }
    };
    for k in range(2) {
        for j in range(1) {
            for i in range(0) {
                let c = [i, j, k];
                let face = grid.face(A, c);
                let u = f.velocity[A][face];
                let eps = f.face_porosity[A][face];
                if c[A] == 0 {
                    let r = grid.cell(i, j, k);
                    let g_in = f.density[r] * v_in;
                    flow.inflow += g_in;
                    dm[r] += g_in * inv_h;
                    continue;
                }
                let mut cl = c;
                cl[A] -= 1;
                let l = grid.cell(cl[0], cl[1], cl[2]);
                if c[A] == n[A] {
                    let rho_up = if u >= 0.0 { f.density[l] } else { rho0 };
                    let g_out = eps * rho_up * u;
                    flow.outflow += g_out;
                    dm[l] -= g_out * inv_h;
                    continue;
                }
                let r = grid.cell(i, j, k);
                let rho_up = if u >= 0.0 { f.density[l] } else { f.density[r] };
                let flux = eps * rho_up * u * inv_h;
                dm[l] -= flux;
                dm[r] += flux;
            }
        }
    }
}
