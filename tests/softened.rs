//! Softened stiffness done right: with E scaled by f for the dynamics, the charging model keeps
//! the contact area the real modulus would give (Hertz impact: S_max scales as E*^(-2/5)), so one
//! wall impact transfers the same charge at both stiffnesses. A contact held under a steady load
//! is not an impact: its area scales as E*^(-2/3), and the second test measures what the
//! correction leaves there (f^(-4/15), 3.4x at f = 0.01; docs/REPRODUCTION.md).

mod common;
use common::*;
use triboflow::systems::state::Particles;

/// Builds `case` (its files in `dir`) with the Young's moduli of the dynamics x `stiffness_factor`.
fn build_softened(
    case: &Case,
    dir: &std::path::Path,
    stiffness_factor: f64,
) -> triboflow::Simulation {
    let text = case.text(dir).replace(
        "duration:",
        &format!("stiffness_factor: {stiffness_factor:e}, duration:"),
    );
    build(&text, dir.to_path_buf())
}

/// Charge after one impact of a 5.9 V particle on a grounded 3.5 V wall at 0.5 m/s.
fn charge_after_one_impact(stiffness_factor: f64) -> (f64, f64) {
    let dir = temp_dir();
    let rows = format!(
        "{HEADER}{}",
        row(1, [1e-3, 5e-5 + 1e-6, 0.0], [0.0, -0.5, 0.0])
    );
    let case = Case {
        rows: &rows,
        walls: r#"[(side: Bottom, material: "wall", conductive: true)]"#,
        systems: r#"[(name: "neighbour_grid"), (name: "hertz_mindlin"), (name: "condenser_charging"), (name: "integration")]"#,
        time_step: "RayleighFraction(0.01)",
        ..Default::default()
    };
    let mut sim = build_softened(&case, dir.path(), stiffness_factor);
    let mut touched = false;
    loop {
        sim.step();
        let p = sim.world.resource::<Particles>();
        let rising = p.velocity[0].y > 0.0;
        touched |= p.position[0].y < 5e-5;
        if touched && rising && p.position[0].y > 5e-5 + 1e-7 {
            break;
        }
    }
    let dt = sim.clock().dt;
    (sim.particles().charge[0], dt)
}

#[test]
fn one_wall_impact_transfers_the_same_charge_at_real_and_softened_stiffness() {
    let (q_real, dt_real) = charge_after_one_impact(1.0);
    let (q_soft, dt_soft) = charge_after_one_impact(1e-2);
    // The softened run really is softer (dt 10x larger) and the particle charged.
    assert!(
        (dt_soft / dt_real - 10.0).abs() < 1e-6,
        "dt {dt_soft:e} vs {dt_real:e}"
    );
    assert!(
        q_real < 0.0,
        "a 5.9 V particle on a 3.5 V wall charges negative, got {q_real:e}"
    );
    // Hertz scaling of the peak area is exact for an elastic impact; the 2 % of the issue covers
    // the time resolution of the peak (dt = t_c / 300 here).
    assert!(
        (q_soft / q_real - 1.0).abs() < 0.02,
        "softened {q_soft:e} C vs real {q_real:e} C"
    );
    // Without the correction the softened impact would move 0.01^(-2/5) = 6.3x more charge.
    assert!(q_soft / q_real < 1.5);
}

/// Charge moved into a grounded 3.5 V floor by a 5.9 V particle resting on it under gravity
/// (incremental timing: the charge follows the contact area as it is loaded), after 400 steps
/// of a particle placed at rest at the static Hertz overlap of its weight, so that the
/// contact area is the steady-load area from the first step: S = pi R delta_s with
/// delta_s = (3 m g / (4 E* sqrt(R)))^(2/3), E* of the softened moduli.
fn charge_of_a_resting_particle(stiffness_factor: f64) -> f64 {
    let (r, rho, e, nu, g) = (5e-5, 1500.0, 8.9e9, 0.3, 9.81);
    let mass = rho * 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
    // Particle and wall of the same material (common::MATERIALS), both softened by f.
    let e_star = stiffness_factor * e / (2.0 * (1.0 - nu * nu));
    let delta = (3.0 * mass * g / (4.0 * e_star * r.sqrt())).powf(2.0 / 3.0);
    let dir = temp_dir();
    let rows = format!("{HEADER}{}", row(1, [1e-3, r - delta, 0.0], [0.0; 3]));
    let case = Case {
        rows: &rows,
        walls: r#"[(side: Bottom, material: "wall", conductive: true)]"#,
        systems: r#"[(name: "neighbour_grid"), (name: "hertz_mindlin"),
            (name: "condenser_charging", params: (timing: Incremental)), (name: "gravity"),
            (name: "integration")]"#,
        time_step: "RayleighFraction(0.1)",
        ..Default::default()
    };
    let mut sim = build_softened(&case, dir.path(), stiffness_factor);
    for _ in 0..400 {
        sim.step();
    }
    let p = sim.particles();
    // Still resting: it moved by less than 1 % of the static overlap.
    assert!((p.position[0].y - (r - delta)).abs() < 0.01 * delta);
    p.charge[0]
}

#[test]
fn a_sustained_contact_under_steady_load_keeps_the_softened_excess_of_area() {
    // Under a steady load F the Hertz area is S = pi (3 F R / (4 E*))^(2/3), so E* x f makes it
    // f^(-2/3) larger; the f^(2/5) correction, exact for impacts, leaves f^(-2/3 + 2/5) =
    // f^(-4/15): at f = 0.01 a sustained contact moves 0.01^(-4/15) = 3.41x the real charge.
    let q_real = charge_of_a_resting_particle(1.0);
    let q_soft = charge_of_a_resting_particle(1e-2);
    assert!(
        q_real < 0.0,
        "a 5.9 V particle on a 3.5 V wall charges negative"
    );
    let expected = 1e-2f64.powf(-4.0 / 15.0);
    assert!(
        (q_soft / q_real / expected - 1.0).abs() < 0.01,
        "softened / real charge {} against f^(-4/15) = {expected}",
        q_soft / q_real
    );
    // The real charge is the condenser transfer over the static area, k_s S dV with k_s = 1e-4
    // C m^-2 V^-1, dV = 5.9 - 3.5 V (the induced potential of so small a charge is below 1e-3
    // of dV).
    let (r, mass) = (5e-5, 1500.0 * 4.0 / 3.0 * std::f64::consts::PI * 1.25e-13);
    let e_star = 8.9e9 / (2.0 * (1.0 - 0.09));
    let delta = (3.0 * mass * 9.81 / (4.0 * e_star * f64::sqrt(r))).powf(2.0 / 3.0);
    let q_static = -1e-4 * std::f64::consts::PI * r * delta * 2.4;
    assert!(
        (q_real / q_static - 1.0).abs() < 0.01,
        "real charge {q_real:e} C against k_s S dV = {q_static:e} C"
    );
}
