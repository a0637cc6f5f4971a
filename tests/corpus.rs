//! The corpus of malformed and impossible inputs, run through the `triboflow` binary as a user
//! would: the bad scenarios of tests/bad_scenarios (with `check` and `run`), the command lines of
//! tests/corpus/cases.txt (particle files, flags, run directories), forged and damaged
//! checkpoints made here from a real run, and runs that blow up. Every case must fail with its
//! expected message, exit code != 0, no panic, within a time limit, and leave no NaN or
//! infinity in any output file of an invocation that exited 0.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use triboflow::checkpoint::Checkpoint;

/// Longest time a case may take (they fail at validation, in milliseconds; the blow-ups take a
/// second or two).
const TIME_LIMIT: Duration = Duration::from_secs(30);

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

/// The outcome of one invocation.
struct Outcome {
    success: bool,
    stderr: String,
}

/// Runs `triboflow ARGS` in `cwd` under [`TIME_LIMIT`] (killed and failed beyond it).
fn triboflow(cwd: &Path, args: &[String]) -> Outcome {
    let mut child = Command::new(env!("CARGO_BIN_EXE_triboflow"))
        .args(args)
        .current_dir(cwd)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let started = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if started.elapsed() > TIME_LIMIT {
            child.kill().unwrap();
            child.wait().unwrap();
            panic!(
                "`triboflow {}` took more than {TIME_LIMIT:?}",
                args.join(" ")
            );
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut stderr).unwrap();
    assert!(
        !stderr.contains("panicked"),
        "`triboflow {}` panicked: {stderr}",
        args.join(" ")
    );
    Outcome {
        success: status.success(),
        stderr,
    }
}

/// Asserts that `triboflow ARGS` fails with `expected` in its error output.
fn fails_with(cwd: &Path, args: &[String], expected: &str) {
    let out = triboflow(cwd, args);
    assert!(
        !out.success,
        "`triboflow {}` succeeded; expected `{expected}`",
        args.join(" ")
    );
    assert!(
        out.stderr.contains(expected),
        "`triboflow {}`: expected `{expected}` in\n{}",
        args.join(" "),
        out.stderr
    );
}

/// Every text output file under `dir` (recursively).
fn files_under(dir: &Path) -> Vec<PathBuf> {
    let mut out = vec![];
    if let Ok(entries) = std::fs::read_dir(dir) {
        for e in entries {
            let p = e.unwrap().path();
            if p.is_dir() {
                out.extend(files_under(&p));
            } else if p
                .extension()
                .is_some_and(|x| x == "csv" || x == "vtk" || x == "txt")
            {
                out.push(p);
            }
        }
    }
    out
}

fn args(line: &str, tmp: &Path) -> Vec<String> {
    line.split_whitespace()
        .map(|a| a.replace("{tmp}", &tmp.display().to_string()))
        .collect()
}

#[test]
fn every_bad_scenario_fails_in_check_and_run() {
    let dir = root().join("tests/bad_scenarios");
    let mut cases = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let text = String::from_utf8_lossy(&std::fs::read(&path).unwrap()).into_owned();
        let expect = text
            .lines()
            .find_map(|l| l.trim_start_matches('\u{feff}').strip_prefix("// expect:"))
            .unwrap_or_else(|| panic!("{}: no `// expect:`", path.display()))
            .trim()
            .to_string();
        let tmp = common::temp_dir();
        let file = path.display().to_string();
        fails_with(&dir, &["check".into(), file.clone()], &expect);
        let out = tmp.path().join("out").display().to_string();
        fails_with(&dir, &["run".into(), file, "--out".into(), out], &expect);
        assert!(files_under(tmp.path()).is_empty(), "{}", path.display());
        cases += 1;
    }
    assert!(cases >= 80, "only {cases} bad scenarios");
}

#[test]
fn every_command_line_case_fails_with_its_message() {
    let dir = root().join("tests/corpus");
    let text = std::fs::read_to_string(dir.join("cases.txt")).unwrap();
    let mut cases = 0;
    for line in text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
    {
        let (command, expected) = line
            .split_once(" :: ")
            .unwrap_or_else(|| panic!("cases.txt: no ` :: ` in `{line}`"));
        let tmp = common::temp_dir();
        let a = args(command, tmp.path());
        fails_with(&dir, &a, expected);
        if a[0] == "check" {
            let mut run = a.clone();
            run[0] = "run".into();
            run.extend(["--out".into(), tmp.path().join("out").display().to_string()]);
            fails_with(&dir, &run, expected);
        }
        assert!(files_under(tmp.path()).is_empty(), "{line}: wrote outputs");
        cases += 1;
    }
    assert!(cases >= 55, "only {cases} command-line cases");
}

/// A scenario of the corpus bed with its own name, run from `dir`.
fn write_scenario(dir: &Path, name: &str, extra_systems: &str, duration: &str) -> PathBuf {
    let corpus = root().join("tests/corpus");
    let text = std::fs::read_to_string(corpus.join("bed.ron"))
        .unwrap()
        .replace("corpus_bed", name)
        .replace(
            "particles/good.csv",
            &corpus.join("particles/good.csv").display().to_string(),
        )
        .replace("duration: 1e-4", &format!("duration: {duration}"))
        .replace(
            "(name: \"integration\")",
            &format!("(name: \"integration\"){extra_systems}"),
        );
    let path = dir.join(format!("{name}.ron"));
    std::fs::write(&path, text).unwrap();
    path
}

/// Rewrites the checkpoint of `run` with `change` applied to its particles (a valid checksum).
fn forge(run: &Path, change: impl FnOnce(&mut triboflow::systems::state::Particles)) {
    let path = run.join("checkpoint.bin");
    let ckpt = Checkpoint::read(&path).unwrap();
    let mut state = ckpt.state.clone();
    let mut p: triboflow::systems::state::Particles = state.decode("particles").unwrap();
    change(&mut p);
    state.resources.insert(
        "particles".into(),
        triboflow::checkpoint::Encoding::encode(&p).unwrap(),
    );
    Checkpoint::new(ckpt.scenario.clone(), ckpt.step, state)
        .write(&path)
        .unwrap();
}

#[test]
fn damaged_forged_and_foreign_checkpoints_are_refused() {
    let tmp = common::temp_dir();
    let scenario = write_scenario(tmp.path(), "ckpt", "", "2e-5");
    let run = tmp.path().join("run");
    let s = |x: &str| x.to_string();
    let run_args = [
        s("run"),
        scenario.display().to_string(),
        s("--out"),
        run.display().to_string(),
        s("--quiet"),
    ];
    assert!(triboflow(tmp.path(), &run_args).success);
    let good = std::fs::read(run.join("checkpoint.bin")).unwrap();
    let resume = [s("resume"), run.display().to_string(), s("--quiet")];
    let restore = || std::fs::write(run.join("checkpoint.bin"), &good).unwrap();
    let mut cases = 0;
    let mut case = |expected: &str, args: &[String]| {
        fails_with(tmp.path(), args, expected);
        restore();
        cases += 1;
    };
    let mut flipped = good.clone();
    flipped[good.len() / 2] ^= 1;
    std::fs::write(run.join("checkpoint.bin"), &flipped).unwrap();
    case("checkpoint is corrupted (checksum mismatch)", &resume);
    std::fs::write(run.join("checkpoint.bin"), &good[..good.len() / 2]).unwrap();
    case("checkpoint is corrupted", &resume);
    std::fs::write(run.join("checkpoint.bin"), b"").unwrap();
    case("not a triboflow checkpoint (too short)", &resume);
    forge(&run, |p| {
        p.charge.pop();
    });
    case("the checkpoint's particle arrays differ in length", &resume);
    forge(&run, |p| p.species[1] = 9);
    case(
        "particle 2 of the checkpoint is of species 9, but its scenario has 2 species",
        &resume,
    );
    forge(&run, |p| p.radius[0] = -1.0);
    case("particle 1 of the checkpoint has radius -1e0 m", &resume);
    forge(&run, |p| p.velocity[2].y = f64::NAN);
    case("velocity of particle 3 is (0e0, NaN, 0e0)", &resume);
    forge(&run, |p| p.position[0] = p.position[1]);
    case(
        "the checkpoint: particles 1 and 2 overlap by 200.000 %",
        &resume,
    );
    let mut until = resume.to_vec();
    until.extend([s("--until"), s("inf")]);
    case(
        "--until inf: expected a finite simulated end time > 0 [s]",
        &until,
    );
    // A checkpoint of another scenario in this run directory.
    let other = write_scenario(tmp.path(), "other", "", "2e-5");
    let other_run = tmp.path().join("other_run");
    let other_args = [
        s("run"),
        other.display().to_string(),
        s("--out"),
        other_run.display().to_string(),
        s("--quiet"),
    ];
    assert!(triboflow(tmp.path(), &other_args).success);
    std::fs::copy(other_run.join("checkpoint.bin"), run.join("checkpoint.bin")).unwrap();
    case("is a checkpoint of scenario `other`, but", &resume);
    // A new run into the directory of a finished run, and into another scenario's run.
    case("already holds a run (checkpoint.bin)", &run_args);
    std::fs::remove_file(other_run.join("checkpoint.bin")).unwrap();
    let mut into_other = run_args.to_vec();
    into_other[3] = other_run.display().to_string();
    case("holds a run of scenario `other`, not `ckpt`", &into_other);
    assert_eq!(cases, 12);
    assert!(good.len() > 100);
}

/// `--overwrite` removes the earlier run's files: no snapshot of the longer first run stays in
/// the indexes of the second.
#[test]
fn overwrite_removes_the_earlier_runs_files() {
    let tmp = common::temp_dir();
    let scenario = write_scenario(tmp.path(), "over", "", "4e-5");
    let text = std::fs::read_to_string(&scenario)
        .unwrap()
        .replace("\n)", "\n    output: (snapshot_interval: Some(1e-5)),\n)");
    std::fs::write(&scenario, text).unwrap();
    let run = tmp.path().join("run");
    let s = |x: &str| x.to_string();
    let mut a = vec![
        s("run"),
        scenario.display().to_string(),
        s("--out"),
        run.display().to_string(),
        s("--quiet"),
    ];
    assert!(triboflow(tmp.path(), &a).success);
    let snapshots = || std::fs::read_dir(run.join("snapshots")).unwrap().count();
    let first = snapshots();
    a.extend([s("--overwrite"), s("--until"), s("1e-5")]);
    assert!(triboflow(tmp.path(), &a).success);
    let index = std::fs::read_to_string(run.join("snapshots/index.csv")).unwrap();
    assert_eq!(index.lines().count(), 3, "{index}");
    assert!(snapshots() < first, "{} of {first}", snapshots());
}

/// Runs that go wrong at run time stop with a blow-up report, and no output holds a NaN.
#[test]
fn runs_that_blow_up_fail_and_write_no_non_finite_value() {
    let tmp = common::temp_dir();
    // A 300 m/s inlet on a 0.4 mm grid: the gas's acoustic sub-step goes unstable.
    let gas = r#", (name: "gas", params: (cells: (5, 10, 1), inlet_velocity: 300))"#;
    let scenario = write_scenario(tmp.path(), "inlet", gas, "2e-3");
    let run = tmp.path().join("run");
    let a: Vec<String> = [
        "run",
        &scenario.display().to_string(),
        "--out",
        &run.display().to_string(),
        "--quiet",
    ]
    .iter()
    .map(|x| x.to_string())
    .collect();
    let out = triboflow(tmp.path(), &a);
    assert!(!out.success, "the run did not blow up");
    assert!(out.stderr.contains("blow-up at step"), "{}", out.stderr);
    assert!(
        out.stderr.contains("likely cause: the gas step"),
        "{}",
        out.stderr
    );
    assert!(!run.join("final_state.csv").exists());
    for f in files_under(&run) {
        let name = f.file_name().unwrap().to_string_lossy().to_string();
        // The report of the blow-up names the NaN; the time series shows it in its last row.
        if !["timeseries.csv", "summary.txt", "run_log.csv"].contains(&name.as_str()) {
            let text = std::fs::read_to_string(&f).unwrap();
            assert!(
                !text.contains("NaN") && !text.contains("inf"),
                "{}",
                f.display()
            );
        }
    }
}
