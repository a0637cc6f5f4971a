//! Checkpoint and resume: a stopped or killed run, resumed, gives files bit-identical to an
//! uninterrupted run (small coupled chargeable case: contacts, charging, Coulomb, image, gas);
//! a corrupted or incompatible checkpoint is refused with a clear error.

mod common;
use std::path::Path;
use std::process::Command;
use triboflow::checkpoint::Checkpoint;
use triboflow::run::{RunDir, RunOptions, run};

const SCENARIO: &str = r#"Scenario(
    version: 1, name: "resume", seed: 3, dimension: Quasi2d,
    column: (width: 1.2e-3, height: 6e-3, depth: 1e-4),
    {species}
    walls: [(side: Left, material: "steel", conductive: true), (side: Right, material: "steel", conductive: true), (side: Bottom, material: "steel", conductive: true)],
    particles: Insert(count: 120, region: (min: (0, 0, 0), max: (1.2e-3, 3e-3, 0))),
    stiffness_factor: 0.01,
    time_step: RayleighFraction(0.3),
    duration: 0.01,
    systems: [
        {systems}
        (name: "diagnostics", every: 250),
    ],
    output: (snapshot_interval: Some(0.0025), checkpoint_steps: Some(3000)),
)"#;

/// The small coupled chargeable case of every test here.
fn scenario() -> String {
    SCENARIO
        .replace("{species}", common::CHARGEABLE_SPECIES)
        .replace(
            "{systems}",
            &common::coupled_chargeable_systems("(sort_every: Some(1000))", 0.1),
        )
}

const FILES: [&str; 2] = ["timeseries.csv", "final_state.csv"];

fn read_all(dir: &Path) -> Vec<String> {
    FILES
        .iter()
        .map(|f| std::fs::read_to_string(dir.join(f)).unwrap())
        .collect()
}

fn uninterrupted(base: &Path, scenario: &str) -> Vec<String> {
    let mut sim = common::build(scenario, base.to_path_buf());
    let out = RunDir::create(&base.join("full")).unwrap();
    run(
        &mut sim,
        &out,
        &RunOptions {
            threads: 2,
            ..Default::default()
        },
    )
    .unwrap();
    read_all(&out.0)
}

#[test]
fn stopped_and_resumed_run_equals_uninterrupted_run() {
    let base = common::temp_dir();
    let reference = uninterrupted(base.path(), &scenario());
    assert!(
        reference[0].contains("positive_charge") && reference[0].contains("pressure_drop"),
        "the case must be coupled and chargeable"
    );
    let mut sim = common::build(&scenario(), base.path().to_path_buf());
    let out = RunDir::create(&base.path().join("split")).unwrap();
    let s = run(
        &mut sim,
        &out,
        &RunOptions {
            threads: 1,
            max_steps: Some(11_111),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(s.steps, 11_111);
    drop(sim);
    // A crash during the next checkpoint write leaves a partial temporary file beside the last
    // complete checkpoint; resuming must ignore it.
    std::fs::write(out.file("checkpoint.bin.tmp"), b"partial write").unwrap();
    let mut resumed =
        triboflow::cli::resume_simulation(&out.0, None, &triboflow::Registry::builtin()).unwrap();
    run(
        &mut resumed,
        &out,
        &RunOptions {
            threads: 2,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(
        read_all(&out.0),
        reference,
        "resumed run differs from the uninterrupted one"
    );
    // Both invocations are logged, the second starting where the first stopped.
    let log = std::fs::read_to_string(out.file("run_log.csv")).unwrap();
    let rows: Vec<Vec<&str>> = log
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(log.lines().next(), Some(triboflow::run::RUN_LOG_HEADER));
    assert_eq!(rows.len(), 2, "{log}");
    assert_eq!(rows[0][2], "11111", "{log}");
    assert_eq!(rows[0][1], rows[1][0], "{log}");
    assert_eq!((rows[0][5], rows[1][5]), ("1", "2"), "{log}");
    let summary = std::fs::read_to_string(out.file("summary.txt")).unwrap();
    assert!(summary.contains("wall time"), "{summary}");
}

#[test]
fn killed_process_resumes_to_the_same_result() {
    let base = common::temp_dir();
    // ~150k steps with a checkpoint every 20k: several checkpoints to kill after.
    let scenario = scenario().replace("duration: 0.01", "duration: 0.05");
    let reference = uninterrupted(base.path(), &scenario);
    std::fs::write(base.path().join("resume.ron"), &scenario).unwrap();
    let exe = env!("CARGO_BIN_EXE_triboflow");
    let dir = base.path().join("killed");
    // Kill the run right after each new checkpoint appears (and once at a random moment between),
    // resuming each time; polling instead of fixed sleeps keeps every kill inside a live process
    // on a fast or a loaded machine alike.
    let ckpt = dir.join("checkpoint.bin");
    let modified = || std::fs::metadata(&ckpt).and_then(|m| m.modified()).ok();
    let mut child = Command::new(exe)
        .args(["run", "resume.ron", "--quiet", "--out"])
        .arg(&dir)
        .current_dir(base.path())
        .spawn()
        .unwrap();
    let mut kills = 0;
    for _ in 0..3 {
        let before = modified();
        while modified() == before && child.try_wait().unwrap().is_none() {
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        if child.try_wait().unwrap().is_some() {
            break;
        }
        child.kill().unwrap();
        child.wait().unwrap();
        kills += 1;
        child = Command::new(exe)
            .args(["resume", "--quiet"])
            .arg(&dir)
            .spawn()
            .unwrap();
    }
    assert!(kills >= 1, "no kill landed in a running process");
    assert!(child.wait().unwrap().success());
    assert_eq!(
        read_all(&dir),
        reference,
        "killed and resumed run differs from the uninterrupted one"
    );
}

#[test]
fn corrupted_or_incompatible_checkpoints_are_refused() {
    let base = common::temp_dir();
    let mut sim = common::build(&scenario(), base.path().to_path_buf());
    let out = RunDir::create(&base.path().join("run")).unwrap();
    run(
        &mut sim,
        &out,
        &RunOptions {
            max_steps: Some(500),
            ..Default::default()
        },
    )
    .unwrap();
    let path = out.file("checkpoint.bin");
    let good = std::fs::read(&path).unwrap();
    Checkpoint::read(&path).unwrap();
    let mut flipped = good.clone();
    flipped[good.len() / 2] ^= 0x40;
    std::fs::write(&path, &flipped).unwrap();
    let e = Checkpoint::read(&path).err().unwrap().to_string();
    assert!(e.contains("corrupted"), "{e}");
    std::fs::write(&path, &good[..good.len() / 3]).unwrap();
    assert!(Checkpoint::read(&path).is_err());
    // A different format version (byte 28: after the 8-byte length and 20-byte magic string).
    let mut other = good[..good.len() - 8].to_vec();
    other[28] = 99;
    let sum = other.iter().fold(0xcbf29ce484222325u64, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x100000001b3)
    });
    other.extend_from_slice(&sum.to_le_bytes());
    std::fs::write(&path, &other).unwrap();
    let e = Checkpoint::read(&path).err().unwrap().to_string();
    assert!(e.contains("format 99 is not one this build reads"), "{e}");
    let e = triboflow::cli::resume_simulation(&out.0, None, &triboflow::Registry::builtin())
        .err()
        .unwrap();
    assert!(format!("{e:#}").contains("format 99"));
}

/// A checkpoint of format 4 (bincode 1.3's encoding), written by the build of commit 37762b8
/// (`triboflow run scenarios/quickstart.ron --set particles.Insert.count=100 --set name=format4
/// --until 0.001`), resumes to the bits that build gives when it resumes it (its
/// `triboflow resume DIR --until 0.002` wrote `expected/`), and the checkpoint written then is
/// of this build's format.
#[test]
fn format_4_checkpoint_resumes_to_the_bits_of_the_build_that_wrote_it() {
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/format4");
    let tmp = common::temp_dir();
    let dir = tmp.path().join("format4");
    std::fs::create_dir_all(&dir).unwrap();
    for f in [
        "checkpoint.bin",
        "scenario.ron",
        "timeseries.csv",
        "run_log.csv",
    ] {
        std::fs::copy(data.join(f), dir.join(f)).unwrap();
    }
    let before = Checkpoint::read(&dir.join("checkpoint.bin")).unwrap();
    assert_eq!(
        before.state.encoding,
        triboflow::checkpoint::Encoding::Bincode1
    );
    let mut sim =
        triboflow::cli::resume_simulation(&dir, Some(0.002), &triboflow::Registry::builtin())
            .unwrap();
    run(&mut sim, &RunDir(dir.clone()), &RunOptions::default()).unwrap();
    for f in FILES {
        assert!(
            std::fs::read(dir.join(f)).unwrap()
                == std::fs::read(data.join("expected").join(f)).unwrap(),
            "{f} differs from the one of the build that wrote the checkpoint"
        );
    }
    let after = Checkpoint::read(&dir.join("checkpoint.bin")).unwrap();
    assert_eq!(
        after.state.encoding,
        triboflow::checkpoint::Encoding::Postcard
    );
    assert!(after.step > before.step);
}

/// Figures of docs/PERFORMANCE.md ("Checkpoint format"): the size of a run directory's
/// checkpoint and of the same state in this build's format, and the best of 5 times of reading
/// each and of writing the new one. `TRIBOFLOW_CHECKPOINT_DIR=DIR cargo test --release --test
/// checkpoint -- --ignored --nocapture checkpoint_figures` (DIR: a copy of a run directory).
#[test]
#[ignore = "a measurement: needs TRIBOFLOW_CHECKPOINT_DIR"]
fn checkpoint_figures() {
    let dir = std::path::PathBuf::from(std::env::var("TRIBOFLOW_CHECKPOINT_DIR").unwrap());
    let best = |f: &mut dyn FnMut()| {
        (0..5)
            .map(|_| {
                let t = std::time::Instant::now();
                f();
                t.elapsed().as_secs_f64()
            })
            .fold(f64::INFINITY, f64::min)
    };
    let old = dir.join("checkpoint.bin");
    let read_old = best(&mut || drop(Checkpoint::read(&old).unwrap()));
    let ckpt = Checkpoint::read(&old).unwrap();
    let sim =
        triboflow::cli::resume_simulation(&dir, None, &triboflow::Registry::builtin()).unwrap();
    let new = dir.join("checkpoint_new.bin");
    let write_new = best(&mut || {
        Checkpoint::new(
            sim.scenario.to_ron(),
            sim.clock().step,
            sim.save_state().unwrap(),
        )
        .write(&new)
        .unwrap()
    });
    let read_new = best(&mut || drop(Checkpoint::read(&new).unwrap()));
    let size = |p: &Path| std::fs::metadata(p).unwrap().len();
    println!(
        "{} particles, step {}: {:?} {} bytes, read {:.1} ms; format 5 {} bytes, write {:.1} ms, read {:.1} ms",
        sim.particles().len(),
        ckpt.step,
        ckpt.state.encoding,
        size(&old),
        read_old * 1e3,
        size(&new),
        write_new * 1e3,
        read_new * 1e3
    );
}
