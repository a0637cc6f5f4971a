//! Unit tests of the gas numerics (the physical checks of docs/physics.md section 8 are in tests/gas.rs).

use super::drag::*;
use super::field::*;
use super::porosity::*;
use super::solver::*;
use crate::state::{Material, Particles, Species};
use glam::DVec3;

fn species(radius: f64) -> Species {
    Species {
        name: "p".into(),
        material: Material {
            name: "m".into(),
            youngs_modulus: 8.9e9,
            poisson_ratio: 0.3,
            density: 1500.0,
            friction: 0.3,
            work_function: 0.0,
        },
        radius,
    }
}

/// A small deterministic pseudo-random sequence in [0, 1).
fn lcg(state: &mut u64) -> f64 {
    *state = state
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (*state >> 11) as f64 / (1u64 << 53) as f64
}

fn reference_grid() -> GasGrid {
    GasGrid::new([10, 80, 1], 4e-3, 32e-3, 1e-4, true)
}

#[test]
fn stencil_weights_sum_to_one_everywhere_including_walls() {
    let g = reference_grid();
    let mut s = 7;
    for _ in 0..2000 {
        let x = DVec3::new(lcg(&mut s) * 4e-3, lcg(&mut s) * 32e-3, 0.0);
        let c = g.cell_stencil(x).entries();
        assert!((c.iter().map(|e| e.1).sum::<f64>() - 1.0).abs() < 1e-14);
        for a in [0, 1] {
            let f = g.face_stencil(a, x).entries();
            assert!((f.iter().map(|e| e.1).sum::<f64>() - 1.0).abs() < 1e-14);
            for &(index, _) in &f {
                let along = if a == 0 { index % 11 } else { index / 10 };
                assert!(along <= g.n[a], "weight outside the faces");
            }
        }
    }
}

#[test]
fn porosity_deposit_is_conservative() {
    let g = reference_grid();
    let field = GasField::new(g, GasProperties::default(), 1e-6, 1, 1);
    let sp = species(5e-5);
    let mut p = Particles::default();
    let mut s = 11;
    for i in 0..500 {
        // Include centres within a radius of every wall.
        let x = DVec3::new(
            5e-5 + lcg(&mut s) * 3.9e-3,
            5e-5 + lcg(&mut s) * 31.9e-3,
            0.0,
        );
        p.push(i, 0, &sp, 5e-5, x);
    }
    let solid = deposit_solid(&field, &p, PorosityMapping::Volume);
    let expected = 500.0 * 4.0 / 3.0 * std::f64::consts::PI * 5e-5f64.powi(3);
    // Sums of 500 products of weights summing to 1: a few ulps per particle.
    for (name, v) in [
        ("cells", &solid.cells),
        ("x faces", &solid.faces[0]),
        ("y faces", &solid.faces[1]),
    ] {
        let total: f64 = v.iter().sum();
        assert!(
            (total - expected).abs() < 1e-12 * expected,
            "{name}: {total} vs {expected}"
        );
    }
}

#[test]
fn hoomans_mapping_limits() {
    assert_eq!(hoomans(1.0), 1.0);
    // Hexagonal disc packing (eps_2D = 1 - pi/(2 sqrt 3)) maps to 1 - 2/sqrt(pi sqrt3) (pi/(2 sqrt3))^1.5.
    let e2 = 1.0 - std::f64::consts::PI / (2.0 * 3f64.sqrt());
    let expected = 1.0 - 2.0 / (std::f64::consts::PI * 3f64.sqrt()).sqrt() * (1.0 - e2).powf(1.5);
    assert!((hoomans(e2) - expected).abs() < 1e-15);
    assert!((hoomans(e2) - 0.2595).abs() < 1e-3);
}

#[test]
fn di_felice_coefficient_matches_the_force_law() {
    let (d, mu) = (1e-4, 1.8e-5);
    for &(eps, slip, rho) in &[(0.4, 0.01, 1.2), (0.9, 0.3, 1.2), (1.0, 2.0, 1.1)] {
        let re: f64 = rho * d * eps * slip / mu;
        let cd = (0.63 + 4.8 / re.sqrt()).powi(2);
        let chi = 3.7 - 0.65 * (-(1.5 - re.log10()).powi(2) / 2.0).exp();
        let f = 0.5 * cd * rho * std::f64::consts::PI * d * d / 4.0
            * eps
            * eps
            * slip
            * slip
            * eps.powf(-chi);
        let beta = di_felice_coefficient(d, eps, slip, rho, mu);
        assert!(
            (beta * slip - f).abs() < 1e-12 * f,
            "eps {eps}: {} vs {f}",
            beta * slip
        );
    }
    // Stokes limit: beta -> (pi/8) 4.8^2 mu d eps^-2.7 (vs 3 pi mu d for Stokes at eps = 1, 4 % off).
    let b0 = di_felice_coefficient(d, 0.5, 0.0, 1.2, mu);
    assert!(
        (b0 - std::f64::consts::FRAC_PI_8 * 23.04 * mu * d * 0.5f64.powf(-2.7)).abs() < 1e-12 * b0
    );
}

#[test]
fn schedule_is_piecewise_linear() {
    let p = GasParams {
        schedule: vec![(0.0, 0.0), (1.0, 0.02), (2.0, 0.0)],
        ..Default::default()
    };
    assert_eq!(p.inlet_velocity_at(-1.0), 0.0);
    assert!((p.inlet_velocity_at(0.5) - 0.01).abs() < 1e-15);
    assert!((p.inlet_velocity_at(1.5) - 0.01).abs() < 1e-15);
    assert_eq!(p.inlet_velocity_at(3.0), 0.0);
    assert_eq!(p.max_inlet_velocity(), 0.02);
}

#[test]
fn hydrostatic_initial_state_is_discretely_steady() {
    let g = reference_grid();
    let params = GasParams::default();
    let dt = 0.4 / ((params.properties().sound_speed_squared().sqrt()) * inverse_length(&g));
    let mut f = GasField::new(g, params.properties(), dt, 1, 1);
    // A porosity step in the middle of the column: the balance must hold across it too.
    for c in 0..g.cells() {
        if g.coords(c)[1] < 30 {
            f.porosity[c] = 0.45;
        }
    }
    let grav = DVec3::new(0.0, -9.81, 0.0);
    initialize(&mut f, grav, 0.0);
    for _ in 0..200 {
        advance(&mut f, SideWalls::NoSlip, grav, 0.0, dt);
    }
    let umax = f
        .velocity
        .iter()
        .flatten()
        .fold(0.0f64, |m, u| m.max(u.abs()));
    // Round-off of p ~ 1e5 Pa (1e-11 Pa) drives at most ~1e-11 m/s per step.
    assert!(umax < 1e-8, "spurious velocity {umax}");
    let head = f.pressure_drop();
    let rho = f.gas.density(f.gas.outlet_pressure);
    assert!(
        (head - rho * 9.81 * 32e-3).abs() < 1e-3 * rho * 9.81 * 32e-3,
        "head {head}"
    );
}

#[test]
fn face_solid_and_pressure_force_are_consistent() {
    // sum_f (1 - eps_f) V_f dp_f = sum_p V_p dp(x_p): the pressure forces on gas and particles
    // add up to the column's -sum_f V_f dp_f.
    let g = GasGrid::new([5, 25, 1], 2e-3, 10e-3, 1e-4, true);
    let mut field = GasField::new(g, GasProperties::default(), 1e-6, 1, 1);
    let sp = species(5e-5);
    let mut p = Particles::default();
    let mut s = 5;
    for i in 0..300 {
        let x = DVec3::new(5e-5 + lcg(&mut s) * 1.9e-3, 5e-5 + lcg(&mut s) * 3e-3, 0.0);
        p.push(i, 0, &sp, 5e-5, x);
    }
    update_porosity(
        &mut field,
        &p,
        &PorosityParams {
            min_porosity: 0.01,
            ..Default::default()
        },
    );
    for a in 0..2 {
        for v in field.mean_pressure_gradient[a].iter_mut() {
            *v = 1e3 * (lcg(&mut s) - 0.3);
        }
    }
    let mut forces = GasParticleForces::default();
    particle_forces(&field, &p, &mut forces, &DiFeliceParams::default());
    for a in 0..2 {
        let d = g.face_dims(a);
        let mut gas_side = 0.0;
        for k in 0..g.faces(a) {
            let along = [k % d[0], (k / d[0]) % d[1]][a];
            gas_side += (1.0 - field.face_porosity[a][k])
                * g.face_volume(a, along)
                * field.mean_pressure_gradient[a][k];
        }
        let particle_side: f64 = -forces.pressure.iter().map(|f| f[a]).sum::<f64>();
        assert!(
            (gas_side - particle_side).abs() < 1e-12 * particle_side.abs(),
            "axis {a}: {gas_side} vs {particle_side}"
        );
    }
}

#[test]
fn a_3d_gas_and_its_mirror_image_in_x_and_z_stay_mirrored() {
    // The faces of every axis are solved by one piece of code generic over the axis: a 3D flow
    // whose porosity varies along x and the same flow with x and z swapped (square cross-section,
    // cubic cells, the same wall condition on x and z) must stay each other's mirror image. They
    // agree to round-off, not bit for bit: the transverse terms of a y face are added in the
    // other order. An index error along z (or x) breaks the symmetry at O(1).
    let g = GasGrid::new([4, 12, 4], 4e-3, 12e-3, 4e-3, false);
    let params = GasParams::default();
    let c = params.properties().sound_speed_squared().sqrt();
    let dt = 0.4 / (c * inverse_length(&g));
    let grav = DVec3::new(0.0, -9.81, 0.0);
    let v_in = 0.05;
    // Porosity 0.5-0.9 as a function of the coordinate across (x, or z when swapped) and y.
    let eps = |across: f64, y: f64| 0.5 + 0.4 * (across / 4e-3) * (1.0 - y / 12e-3);
    let run = |swap: bool| {
        let mut f = GasField::new(g, params.properties(), dt, 1, 1);
        let at = |x: [f64; 3]| eps(if swap { x[2] } else { x[0] }, x[1]);
        for (cell, ijk) in g.cells_ijk() {
            f.porosity[cell] = at(ijk.map(|i| i as f64 + 0.5).map(|s| s * 1e-3));
        }
        for a in 0..3 {
            for (face, ijk) in g.faces_ijk(a) {
                let mut s = ijk.map(|i| i as f64 + 0.5);
                s[a] -= 0.5;
                f.face_porosity[a][face] = at(s.map(|s| s * 1e-3));
            }
        }
        initialize(&mut f, grav, v_in);
        for _ in 0..100 {
            advance(&mut f, SideWalls::NoSlip, grav, v_in, dt);
        }
        f
    };
    let (plain, swapped) = (run(false), run(true));
    let mirror = |[i, j, k]: [usize; 3]| [k, j, i];
    for (cell, ijk) in g.cells_ijk() {
        let [i, j, k] = mirror(ijk);
        let (p, q) = (plain.pressure[cell], swapped.pressure[g.cell(i, j, k)]);
        assert!(
            (p - q).abs() <= 1e-12 * p,
            "pressure at {ijk:?}: {p} vs {q}"
        );
    }
    let largest = |u: &[f64]| u.iter().fold(0.0f64, |m, u| m.max(u.abs()));
    // The flow crosses the column (it turns towards the more porous side), so the x and z
    // velocities are not trivially zero.
    let across = largest(&plain.velocity[0]);
    assert!(across > 1e-4, "no transverse flow: {across}");
    let scale = largest(&plain.velocity[1]);
    for (a, b) in [(0, 2), (1, 1), (2, 0)] {
        for (face, ijk) in g.faces_ijk(a) {
            let (u, w) = (
                plain.velocity[a][face],
                swapped.velocity[b][g.face(b, mirror(ijk))],
            );
            assert!(
                (u - w).abs() <= 1e-9 * scale,
                "axis {a} face {ijk:?}: {u} vs {w}"
            );
        }
    }
}
