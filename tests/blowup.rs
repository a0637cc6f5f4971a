//! Blow-up detection (src/health.rs): a state that turns non-finite or overlaps beyond the limit
//! stops the run with an error naming step, time, particle, quantity and value; the last good
//! checkpoint is kept and no final state is written; a NaN bed is never taken as settled.
//!
//! The blow-ups are made by a test system, `poison`, that writes a bad value into the state at
//! one step, so that the step and the value of each report are known exactly.

mod common;

use bevy_ecs::prelude::{Res, ResMut};
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use triboflow::checkpoint::Checkpoint;
use triboflow::run::{RunDir, RunOptions, run};
use triboflow::systems::StepSet;
use triboflow::systems::state::{Clock, Particles};
use triboflow::{Install, Params, Registry, SystemPlugin};

/// At step `at`, `what` = "velocity": particle `id` gets v = (NaN, 0, 0); "all": every particle
/// gets v = (NaN, NaN, NaN); "overlap": particle `id` is moved to 0.8 x (R_1 + R_id) from
/// particle 1 along x (a 20 % overlap for equal radii); "charge": q = +inf for `id`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Params)]
#[serde(default, deny_unknown_fields)]
struct Poison {
    /// The step that writes the bad value.
    #[param(unit = "steps")]
    at: u64,
    /// The particle's id.
    #[param(unit = "-")]
    id: u64,
    /// What goes bad: velocity, all, overlap or charge.
    #[param(unit = "-")]
    what: String,
}

impl SystemPlugin for Poison {
    const NAME: &'static str = "poison";
    const STEP: StepSet = StepSet::BodyForces;
    const DOC: &'static str = "test system: writes a bad value into the state at one step";
    fn install(&self, ctx: &mut Install) -> anyhow::Result<()> {
        let Poison { at, id, what } = self.clone();
        ctx.add_system(move |clock: Res<Clock>, mut p: ResMut<Particles>| {
            if clock.step != at {
                return;
            }
            let i = p.id.iter().position(|&x| x == id).unwrap();
            match what.as_str() {
                "velocity" => p.velocity[i].x = f64::NAN,
                "all" => p.velocity.iter_mut().for_each(|v| *v = glam::DVec3::NAN),
                "overlap" => {
                    let x = p.position[0] + glam::DVec3::X * 0.8 * (p.radius[0] + p.radius[i]);
                    p.position[i] = x;
                }
                "charge" => p.charge[i] = f64::INFINITY,
                other => panic!("unknown poison {other}"),
            }
        });
        Ok(())
    }
}

fn registry() -> Arc<Registry> {
    let mut r = Registry::with_builtin();
    r.register::<Poison>();
    Arc::new(r)
}

/// Four particles at rest, 1 and 2 just touching (centres 2 R apart: a listed pair without a
/// force), no gravity; `poison` as given; checkpoints every 300 steps; a stop condition on the
/// speed from t = 4e-6 s (step 119) on; `extra` adds to the systems.
fn scenario(dir: &std::path::Path, poison: &str, extra: &str) -> String {
    let rows = [
        common::row(1, [1e-3, 1e-3, 0.0], [0.0; 3]),
        common::row(2, [1e-3 + 1e-4, 1e-3, 0.0], [0.0; 3]),
        common::row(3, [2e-3, 2e-3, 0.0], [0.0; 3]),
        common::row(4, [3e-3, 3e-3, 0.0], [0.0; 3]),
    ]
    .concat();
    let case = common::Case {
        rows: &format!("{}{rows}", common::HEADER),
        duration: 1.0,
        systems: &format!(
            r#"[(name: "neighbour_grid"), (name: "hertz_mindlin"), (name: "integration"), (name: "poison", params: {poison}){extra}]"#
        ),
        ..Default::default()
    };
    case.text(dir).replace(
        "\n)",
        "\n    output: (checkpoint_steps: Some(300)),\n    stop_when: [MaxSpeedBelow(speed: 1e-6, after: 4e-6)],\n)",
    )
}

/// Runs the scenario into `dir/run`; returns the error text, the time step and the run directory.
fn blow_up(poison: &str, extra: &str) -> (String, f64, tempfile::TempDir) {
    let dir = common::temp_dir();
    let text = scenario(dir.path(), poison, extra);
    let mut sim = common::build_with(&text, dir.path().to_path_buf(), &registry());
    let dt = sim.clock().dt;
    let out = RunDir::create(&dir.path().join("run")).unwrap();
    let err = run(&mut sim, &out, &RunOptions::default()).unwrap_err();
    (format!("{err:#}"), dt, dir)
}

#[test]
fn a_nan_velocity_stops_the_run_at_the_next_check_and_keeps_the_last_good_checkpoint() {
    let (msg, dt, dir) = blow_up(r#"(at: 700, id: 3, what: "velocity")"#, "");
    // Checked at the checkpoint due at step 900; the NaN velocity has moved the particle.
    let expected = format!(
        "blow-up at step 900 (t = {:.6e} s; the last check, at step 600, passed): position of particle 3 is (NaN, 2e-3, 0e0); likely cause: ",
        900.0 * dt
    );
    assert!(msg.starts_with(&expected), "{msg}\nexpected: {expected}");
    let run = dir.path().join("run");
    let kept = format!(
        "{} keeps the last good checkpoint (step 600, t = {:.6e} s)",
        run.join("checkpoint.bin").display(),
        600.0 * dt
    );
    assert!(msg.ends_with(&kept), "{msg}");
    assert_eq!(
        Checkpoint::read(&run.join("checkpoint.bin")).unwrap().step,
        600
    );
    assert!(!run.join("final_state.csv").exists());
    let log = std::fs::read_to_string(run.join("run_log.csv")).unwrap();
    assert_eq!(log.lines().count(), 2, "{log}");
    assert!(log.contains("\"blow-up at step 900"), "{log}");
}

#[test]
fn an_infinite_charge_is_found() {
    let (msg, dt, _dir) = blow_up(r#"(at: 10, id: 4, what: "charge")"#, "");
    let expected = format!(
        "blow-up at step 300 (t = {:.6e} s; the last check, at step 0, passed): charge of particle 4 is inf C; likely cause: ",
        300.0 * dt
    );
    assert!(msg.starts_with(&expected), "{msg}");
}

#[test]
fn an_overlap_beyond_the_limit_is_a_blow_up() {
    // Moved in at step 1023 (the positions of step 1024 are checked): 20 % of the radius.
    let (msg, dt, _dir) = blow_up(r#"(at: 1023, id: 2, what: "overlap")"#, "");
    let expected = format!(
        "blow-up at step 1024 (t = {:.6e} s; the last check, at step 900, passed): overlap of particles 1 and 2 is 40.000 % of the smaller radius (limit checks.max_overlap = 5 %)",
        1024.0 * dt
    );
    assert!(msg.starts_with(&expected), "{msg}");
}

/// Before the check, the speed maximum skipped NaN and a NaN bed stopped as "max speed
/// 0.000e0 m/s < 1e-6 m/s" with success. The samples are of the states of steps 50, 100, 150,
/// ...; the stop condition is first asked at step 150, whose state the poison of the step after
/// step 100 has made NaN.
#[test]
fn a_nan_bed_is_not_taken_as_settled() {
    let (msg, dt, _dir) = blow_up(
        r#"(at: 100, id: 1, what: "all")"#,
        r#", (name: "diagnostics", every: 50)"#,
    );
    let expected = format!(
        "blow-up at step 150 (t = {:.6e} s; the last check, at step 100, passed): position of particle 1 is (NaN, NaN, 0e0); likely cause: ",
        150.0 * dt
    );
    assert!(msg.starts_with(&expected), "{msg}");
}

#[test]
fn the_cause_compares_the_time_step_with_the_hertz_contact_time() {
    let species = triboflow::scenario::dynamics_species(
        &triboflow::Scenario::parse(
            &scenario(common::temp_dir().path(), "()", ""),
            "t.ron",
            ".".into(),
            &registry(),
        )
        .unwrap()
        .scenario,
    );
    let m = species.species[0].material.clone();
    let mass = 1500.0 * 4.0 / 3.0 * std::f64::consts::PI * 5e-5f64.powi(3);
    let e_star = m.youngs_modulus / (2.0 * (1.0 - 0.09));
    // t_c = 2.868 (m*^2 / (R* E*^2 v))^(1/5): m* = m/2, R* = R/2 for two equal spheres.
    let (t, what) =
        triboflow::health::shortest_contact_time(&species, std::slice::from_ref(&m), 2.0).unwrap();
    assert_eq!(what, "a-a");
    let expected = 2.868 * ((mass / 2.0).powi(2) / (2.5e-5 * e_star * e_star * 2.0)).powf(0.2);
    assert!((t / expected - 1.0).abs() < 1e-12, "{t} vs {expected}");
    // A wall 100 x stiffer: m* = m, R* = R, 1/E* = (1 - nu^2) (1/E + 1/(100 E)).
    let steel = triboflow::systems::state::Material {
        name: "steel".into(),
        youngs_modulus: 100.0 * m.youngs_modulus,
        ..m.clone()
    };
    let (t, what) = triboflow::health::shortest_contact_time(&species, &[steel], 2.0).unwrap();
    assert_eq!(what, "a-wall (steel)");
    let e_wall = m.youngs_modulus / (0.91 * 1.01);
    let expected = 2.868 * (mass.powi(2) / (5e-5 * e_wall * e_wall * 2.0)).powf(0.2);
    assert!((t / expected - 1.0).abs() < 1e-12, "{t} vs {expected}");
}
