//! Same scenario and seed: bit-identical timeseries.csv and final state on 1 and on 2 threads.

mod common;
use triboflow::run::{RunDir, RunOptions, run};

const SCENARIO: &str = r#"Scenario(
    version: 1, name: "determinism", seed: 7, dimension: Quasi2d,
    column: (width: 2e-3, height: 6e-3, depth: 1e-4),
    materials: [(name: "p", youngs_modulus: 8.9e9, poisson_ratio: 0.3, density: 1500, friction: 0.3)],
    species: [(name: "a", material: "p", radius: 5e-5, share: 0.5), (name: "b", material: "p", radius: 4e-5, share: 0.5)],
    walls: [(side: Left, material: "p"), (side: Right, material: "p"), (side: Bottom, material: "p")],
    particles: Insert(count: 300, region: (min: (0, 0, 0), max: (2e-3, 4e-3, 0))),
    time_step: RayleighFraction(0.3),
    stiffness_factor: 1e-3,
    duration: 0.02,
    systems: [
        (name: "neighbour_grid", params: (sort_every: Some(1000))),
        (name: "hertz_mindlin", params: (restitution: Some(0.6))),
        (name: "gravity"),
        (name: "integration"),
        (name: "diagnostics", every: 500),
    ],
)"#;

fn run_with(threads: usize) -> (String, String, u64) {
    let dir = common::temp_dir();
    let mut sim = common::build(SCENARIO, dir.path().to_path_buf());
    let out = RunDir::create(&dir.path().join("run")).unwrap();
    run(
        &mut sim,
        &out,
        &RunOptions {
            threads,
            ..Default::default()
        },
    )
    .unwrap();
    let read = |f: &str| std::fs::read_to_string(out.file(f)).unwrap();
    let collisions = sim
        .world
        .resource::<triboflow::systems::state::ContactStats>()
        .particle_collisions;
    (read("timeseries.csv"), read("final_state.csv"), collisions)
}

#[test]
fn one_and_two_threads_give_identical_files() {
    let (ts1, fs1, c1) = run_with(1);
    let (ts2, fs2, c2) = run_with(2);
    // The run must actually exercise contacts, or the comparison proves little.
    assert!(c1 > 100, "only {c1} collisions");
    assert_eq!(c1, c2);
    assert!(ts1.lines().count() > 10);
    assert!(ts1 == ts2, "timeseries.csv differs between 1 and 2 threads");
    assert!(
        fs1 == fs2,
        "final_state.csv differs between 1 and 2 threads"
    );
}
