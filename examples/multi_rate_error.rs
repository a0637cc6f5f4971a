//! Multi-rate electrostatics: the error of updating Coulomb and image forces every k steps
//! (k = 10, 30, 100) against every step, and its effect on observables, printed as the table of
//! docs/charging.md (the study is [`triboflow::plugins::charging::multi_rate_study`]).
//!
//! State: a fluidized, charged bed, i.e. the final state of the quick-start
//! (`triboflow run scenarios/quickstart.ron`, or the file named by `MULTI_RATE_STATE`), run at
//! the reference study's real stiffness and time step (dt = 3.4e-8 s) with the charges scaled to
//! a mean |q| of `MULTI_RATE_QMEAN` (default 5e-13 C, the order of the wall equilibrium charges
//! of docs/physics.md section 3). `MULTI_RATE_WARMUP` (default 5000) steps, then `MULTI_RATE_STEPS`
//! (default 20000) steps per run.
//!
//! `cargo run --release --example multi_rate_error`

use std::path::Path;
use triboflow::systems::state::Particles;

fn main() {
    let env = |name: &str, default: f64| {
        std::env::var(name)
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(default)
    };
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let state = std::env::var("MULTI_RATE_STATE")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|_| root.join("runs/quickstart/final_state.csv"));
    if !state.exists() {
        eprintln!(
            "{} is missing: run `triboflow run scenarios/quickstart.ron` first",
            state.display()
        );
        std::process::exit(2);
    }
    let registry = triboflow::Registry::builtin();
    let mut loaded =
        triboflow::Scenario::load(&root.join("scenarios/quickstart.ron"), &registry).unwrap();
    let particles = format!(
        r#"particles={{"Csv":{{"path":"{}","species":null}}}}"#,
        state.display()
    );
    for set in [
        "stiffness_factor=1",
        r#"time_step={"Fixed":3.4e-8}"#,
        &particles,
        "systems.coulomb_cutoff.every=1",
        "systems.image_force.every=1",
        "systems.condenser_charging.params.area_scale=1",
    ] {
        loaded.scenario.set(set, &registry).unwrap();
    }
    let q_mean = env("MULTI_RATE_QMEAN", 5e-13);
    let rows = triboflow::plugins::charging::multi_rate_study(
        &loaded,
        |sim| {
            let mut p = sim.world.resource_mut::<Particles>();
            let mean = p.charge.iter().map(|q| q.abs()).sum::<f64>() / p.len() as f64;
            assert!(mean > 0.0, "the state carries no charge");
            p.charge.iter_mut().for_each(|q| *q *= q_mean / mean);
        },
        env("MULTI_RATE_WARMUP", 5000.0) as u64,
        env("MULTI_RATE_STEPS", 20000.0) as u64,
        &[10, 30, 100],
    )
    .unwrap();
    println!("{}", triboflow::plugins::charging::multi_rate_table(&rows));
}
