//! The plug-in API and the step schedule: a force system from outside the crates
//! (examples/uniform_field.rs), run from a scenario file, gives the analytic motion; the step
//! profile times every scenario entry in step order.

mod common;

#[path = "../examples/uniform_field.rs"]
mod uniform_field;

use std::path::Path;
use std::sync::Arc;
use triboflow::Simulation;
use triboflow::scenario::Scenario;

#[test]
fn uniform_field_plugin_accelerates_a_charge_as_q_e_over_m() {
    let registry = Arc::new(uniform_field::registry());
    assert!(registry.describe().contains("uniform_electric_field"));
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/uniform_field.ron");
    let loaded = Scenario::load(&path, &registry).unwrap_or_else(|e| panic!("{e}"));
    let mut sim = Simulation::new(&loaded).unwrap();
    let (x0, q, e) = (1e-3, 1e-12, 1e5);
    let m = 1500.0 * 4.0 / 3.0 * std::f64::consts::PI * 5e-5f64.powi(3);
    while sim.clock().time() < loaded.scenario.duration {
        sim.step();
    }
    let (t, dt) = (sim.clock().time(), sim.clock().dt);
    let a = q * e / m;
    // Leapfrog with constant force: x = x0 + a t (t + dt) / 2 exactly (to round-off).
    let expected = x0 + 0.5 * a * t * (t + dt);
    let x = sim.particles().position[0].x;
    assert!(
        ((x - x0) / (expected - x0) - 1.0).abs() < 1e-9,
        "x = {x}, expected {expected}"
    );
    // No other force acted: y unchanged.
    assert_eq!(sim.particles().position[0].y, 2e-3);
}

#[test]
fn unregistered_plugin_name_is_an_error() {
    let registry = triboflow::Registry::builtin();
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/uniform_field.ron");
    let err = Scenario::load(&path, &registry).unwrap_err();
    assert!(
        err.to_string()
            .contains("unknown system `uniform_electric_field`"),
        "{err}"
    );
}

#[test]
fn step_profile_times_every_entry_in_step_order() {
    // Entries listed out of step order: the schedule (and the profile) runs them by phase.
    let dir = common::temp_dir();
    let text = common::Case {
        rows: "",
        systems: r#"[
            (name: "integration"),
            (name: "hertz_mindlin"),
            (name: "gravity"),
            (name: "neighbour_grid"),
        ]"#,
        ..Default::default()
    }
    .text(dir.path())
    .replace(
        "particles: Csv(path: \"particles.csv\")",
        "particles: Insert(count: 400, region: (min: (0, 0, 0), max: (4e-3, 4e-3, 0)))",
    );
    let mut sim = common::build(&text, dir.path().to_path_buf());
    sim.profile_steps();
    for _ in 0..200 {
        sim.step();
    }
    let p = sim.world.resource::<triboflow::simulation::StepProfile>();
    let order = ["neighbour_grid", "hertz_mindlin", "gravity", "integration"];
    assert_eq!(p.names, order);
    assert_eq!(p.seconds.len(), order.len() + 1);
    // The contact pass over 400 particles takes far longer than setting the gravity resource
    // (which has no per-particle loop): a profile that mixed up slots would not show it.
    assert!(p.seconds[1] > p.seconds[2], "{}", p.summary());
    for name in order {
        assert!(p.summary().contains(name), "{}", p.summary());
    }
}
