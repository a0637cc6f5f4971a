//! The uniform-field plug-in, a force system written over components in a crate of its own, run
//! from a scenario file: the analytic motion of a charge in a uniform field.

use std::path::Path;
use std::sync::Arc;
use triboflow::Simulation;
use triboflow::scenario::Scenario;

#[test]
fn uniform_field_plugin_accelerates_a_charge_as_q_e_over_m() {
    let registry = Arc::new(triboflow_example_plugins::registry());
    assert!(registry.describe().contains("uniform_electric_field"));
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/uniform_field.ron");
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
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/uniform_field.ron");
    let err = Scenario::load(&path, &registry).unwrap_err();
    assert!(
        err.to_string()
            .contains("unknown system `uniform_electric_field`"),
        "{err}"
    );
}
