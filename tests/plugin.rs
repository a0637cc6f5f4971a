//! The step schedule: the step profile times every scenario entry in step order (the plug-ins of
//! examples/plugins are tested in that crate).

mod common;

use std::path::Path;
use std::sync::Arc;
use triboflow::Simulation;
use triboflow::scenario::Scenario;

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
