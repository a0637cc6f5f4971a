//! Long-run soak: a small chargeable fluidized bed (contacts, charging, Coulomb and image forces,
//! gas) is killed with SIGKILL at 20 random moments and continued each time (`resume` from its
//! checkpoint, or `run` again when it was killed before its first); the result must be
//! byte-identical to the uninterrupted run.

mod common;

use rand::{Rng, SeedableRng};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const SCENARIO: &str = r#"Scenario(
    version: 1, name: "soak", seed: 5, dimension: Quasi2d,
    column: (width: 1.2e-3, height: 6e-3, depth: 1e-4),
    {species}
    walls: [(side: Left, material: "steel", conductive: true), (side: Right, material: "steel", conductive: true), (side: Bottom, material: "steel", conductive: true)],
    particles: Insert(count: 60, region: (min: (0, 0, 0), max: (1.2e-3, 3e-3, 0))),
    stiffness_factor: 0.01,
    time_step: RayleighFraction(0.3),
    duration: 0.04,
    systems: [
        {systems}
        (name: "diagnostics", every: 500),
    ],
    output: (snapshot_interval: Some(0.01), checkpoint_steps: Some(1500)),
)"#;

fn spawn(cwd: &Path, args: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_triboflow"))
        .args(args)
        .arg("--quiet")
        .current_dir(cwd)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

fn outputs(dir: &Path) -> [Vec<u8>; 2] {
    ["timeseries.csv", "final_state.csv"].map(|f| std::fs::read(dir.join(f)).unwrap())
}

#[test]
fn twenty_kills_and_resumes_give_the_uninterrupted_result() {
    let base = common::temp_dir();
    let text = SCENARIO
        .replace("{species}", common::CHARGEABLE_SPECIES)
        .replace(
            "{systems}",
            &common::coupled_chargeable_systems("(sort_every: Some(1000))", 0.1),
        );
    std::fs::write(base.path().join("soak.ron"), text).unwrap();
    let full = spawn(base.path(), &["run", "soak.ron", "--out", "full"])
        .wait()
        .unwrap();
    assert!(full.success());
    let reference = outputs(&base.path().join("full"));

    let dir = base.path().join("killed");
    let ckpt = dir.join("checkpoint.bin");
    let modified = || std::fs::metadata(&ckpt).and_then(|m| m.modified()).ok();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(24);
    let started = Instant::now();
    let mut child = spawn(base.path(), &["run", "soak.ron", "--out", "killed"]);
    let mut kills = 0;
    while kills < 20 {
        // A random moment: a quarter of the kills land 0-40 ms after the start (while the
        // process builds or restores its state), the others 0-20 ms after the next checkpoint
        // appeared (anywhere in the step loop, also inside a checkpoint write). Tied to the
        // checkpoints, not to the wall clock, so that the 20 kills fit into the run on a fast
        // or a loaded machine alike.
        if rng.random_range(0..4) == 0 {
            std::thread::sleep(Duration::from_millis(rng.random_range(0..40)));
        } else {
            let before = modified();
            while modified() == before && child.try_wait().unwrap().is_none() {
                std::thread::sleep(Duration::from_millis(1));
            }
            std::thread::sleep(Duration::from_millis(rng.random_range(0..20)));
        }
        assert!(
            child.try_wait().unwrap().is_none(),
            "the run ended after {kills} kills"
        );
        child.kill().unwrap(); // SIGKILL
        child.wait().unwrap();
        kills += 1;
        child = if ckpt.exists() {
            spawn(base.path(), &["resume", "killed"])
        } else {
            spawn(base.path(), &["run", "soak.ron", "--out", "killed"])
        };
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "soak too slow"
        );
    }
    assert!(child.wait().unwrap().success());
    assert_eq!(kills, 20);
    let [ts, state] = outputs(&dir);
    assert!(
        ts == reference[0],
        "timeseries.csv differs after {kills} kills"
    );
    assert!(
        state == reference[1],
        "final_state.csv differs after {kills} kills"
    );
    let log = std::fs::read_to_string(dir.join("run_log.csv")).unwrap();
    let last = log.lines().last().unwrap();
    assert!(last.ends_with(",\"reached the end time\""), "{log}");
    assert!(log.lines().count() >= 3, "{log}");
}
