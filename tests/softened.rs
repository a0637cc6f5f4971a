//! Softened stiffness done right: with E scaled by f for the dynamics, the charging model keeps
//! the contact area the real modulus would give (Hertz impact: S_max scales as E*^(-2/5)), so one
//! wall impact transfers the same charge at both stiffnesses.

mod common;
use common::*;
use triboflow::systems::state::Particles;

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
    let text = case.text(dir.path()).replace(
        "duration:",
        &format!("stiffness_factor: {stiffness_factor:e}, duration:"),
    );
    let mut sim = build(&text, dir.path().to_path_buf());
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
