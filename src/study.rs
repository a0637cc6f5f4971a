//! `triboflow study DIR`: every scenario of a folder as one job. Cases whose particle file is a
//! run's `final_state.csv` that does not exist yet get that run first (the deposition, from the
//! folder or its parent), once; then the cases run `jobs` at a time, each resumed from its
//! checkpoint if it was interrupted and skipped if it already finished; then the report.

use crate::registry::Registry;
use crate::run::{RunDir, RunOptions, run_in_pool, thread_pool};
use crate::scenario::{LoadedScenario, ParticleSource, Scenario};
use crate::simulation::Simulation;
use anyhow::{Context, Result, bail};
use indicatif::MultiProgress;
use std::collections::VecDeque;
use std::path::{Component, Path, PathBuf};
use std::sync::{Arc, Mutex};

/// How to run a study.
#[derive(Clone, Debug)]
pub struct StudyOptions {
    /// Cases run at the same time.
    pub jobs: usize,
    /// Threads in all (each case gets threads / jobs).
    pub threads: usize,
    /// Where run directories go (`<runs>/<scenario name>`).
    pub runs: PathBuf,
    /// Simulated end time of every case, overriding the scenarios.
    pub until: Option<f64>,
    /// Where the report goes.
    pub report: PathBuf,
    pub progress: bool,
}

/// `a/b/../c` -> `a/c` without touching the file system.
fn normalize(path: &Path) -> PathBuf {
    let absolute = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    let mut out = PathBuf::new();
    for c in absolute.components() {
        match c {
            Component::ParentDir => {
                out.pop();
            }
            Component::CurDir => {}
            other => out.push(other),
        }
    }
    out
}

fn scenarios_in(dir: &Path, registry: &Arc<Registry>) -> Result<Vec<LoadedScenario>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(|e| Some(e.ok()?.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "ron") && !crate::scenario::is_base(p))
        .collect();
    files.sort();
    files
        .iter()
        .map(|f| Scenario::load(f, registry).map_err(anyhow::Error::from))
        .collect()
}

/// The run directory of a scenario with run directories under `runs`.
fn run_dir(runs: &Path, s: &LoadedScenario) -> PathBuf {
    runs.join(&s.scenario.name)
}

/// The scenarios of the parent of `dir` (where, besides `dir` itself, a missing particle file's
/// maker is looked for); none if it has none or they do not load.
fn scenarios_above(dir: &Path, registry: &Arc<Registry>) -> Vec<LoadedScenario> {
    dir.parent()
        .filter(|p| !p.as_os_str().is_empty())
        .and_then(|p| scenarios_in(p, registry).ok())
        .unwrap_or_default()
}

/// A scenario's particle file when it is missing: `Some(path)` for a `Csv` source whose file
/// does not exist.
fn missing_particle_file(case: &LoadedScenario) -> Option<PathBuf> {
    match &case.scenario.particles {
        ParticleSource::Csv { path, .. } => Some(case.resolve(path)).filter(|f| !f.exists()),
        ParticleSource::Insert { .. } => None,
    }
}

/// The scenario among `candidates` whose run directory under `runs` holds `file` (a run's
/// `final_state.csv`).
fn maker_of<'a>(
    file: &Path,
    candidates: &'a [LoadedScenario],
    runs: &Path,
) -> Option<&'a LoadedScenario> {
    let needed = normalize(file.parent().unwrap_or(Path::new(".")));
    candidates
        .iter()
        .find(|c| normalize(&run_dir(runs, c)) == needed)
}

/// For `run` and `check`: an error when the scenario's particle file does not exist, naming the
/// scenario that writes it when one is found as `study` finds it (next to the scenario or one
/// folder up, run directories under `runs`).
pub fn require_particle_file(
    case: &LoadedScenario,
    registry: &Arc<Registry>,
    runs: &Path,
) -> Result<()> {
    let Some(file) = missing_particle_file(case) else {
        return Ok(());
    };
    let mut candidates = scenarios_in(&case.base_dir, registry).unwrap_or_default();
    candidates.extend(scenarios_above(&case.base_dir, registry));
    match maker_of(&file, &candidates, runs) {
        Some(maker) => bail!(
            "{}: its particle file {} does not exist yet; it is the final state of scenario `{}`: run `triboflow run {}` first (`triboflow study` runs it first by itself)",
            case.file,
            file.display(),
            maker.scenario.name,
            maker.file
        ),
        None => bail!(
            "{}: its particle file {} does not exist",
            case.file,
            file.display()
        ),
    }
}

/// The path of the first field in which two scenarios differ, their durations aside (a study's
/// `--until` sets those), or `None` when they are the same.
fn first_difference(run: &Scenario, case: &Scenario) -> Option<String> {
    fn walk(a: &serde_json::Value, b: &serde_json::Value, path: String) -> Option<String> {
        use serde_json::Value::{Array, Object};
        match (a, b) {
            (Object(x), Object(y)) => {
                let keys = x.keys().chain(y.keys().filter(|k| !x.contains_key(*k)));
                keys.into_iter().find_map(|k| match (x.get(k), y.get(k)) {
                    (Some(u), Some(v)) => walk(u, v, join(&path, k)),
                    _ => Some(join(&path, k)),
                })
            }
            (Array(x), Array(y)) if x.len() == y.len() => x
                .iter()
                .zip(y)
                .enumerate()
                .find_map(|(k, (u, v))| walk(u, v, join(&path, &k.to_string()))),
            _ => (a != b).then_some(path),
        }
    }
    fn join(path: &str, key: &str) -> String {
        if path.is_empty() {
            key.to_string()
        } else {
            format!("{path}.{key}")
        }
    }
    let mut case = case.clone();
    case.duration = run.duration;
    // The same particle file under another path (the study moved, or was unpacked elsewhere).
    if let (ParticleSource::Csv { path: a, .. }, ParticleSource::Csv { path: b, .. }) =
        (&run.particles, &mut case.particles)
        && a != b
        && std::fs::read(a)
            .ok()
            .is_some_and(|x| std::fs::read(&*b).ok() == Some(x))
    {
        *b = a.clone();
    }
    let (a, b) = (
        serde_json::to_value(run).ok()?,
        serde_json::to_value(&case).ok()?,
    );
    walk(&a, &b, String::new())
}

/// Runs one case to its end: new, resumed, or skipped when already finished. A case whose file
/// was edited since its run began is refused (the run would go on with the old scenario).
fn run_case(
    loaded: &LoadedScenario,
    opts: &StudyOptions,
    threads: usize,
    registry: &Arc<Registry>,
    multi: &MultiProgress,
) -> Result<String> {
    let dir = run_dir(&opts.runs, loaded);
    let mut loaded = loaded.clone();
    if let Some(t) = opts.until {
        loaded.scenario.duration = t;
    }
    // The case is built on its run's worker thread, where it then runs (one malloc arena; see
    // `run::thread_pool`).
    thread_pool(threads)?
        .install(|| build_and_run_case(&dir, loaded, opts, threads, registry, multi))
}

/// The body of [`run_case`] on the case's thread pool: the case resumed from its checkpoint (or
/// reported finished) or built afresh, then run.
fn build_and_run_case(
    dir: &Path,
    mut loaded: LoadedScenario,
    opts: &StudyOptions,
    threads: usize,
    registry: &Arc<Registry>,
    multi: &MultiProgress,
) -> Result<String> {
    let checkpoint = dir.join("checkpoint.bin");
    let mut sim = if checkpoint.exists() {
        let mut sim = crate::run::resume_simulation(dir, opts.until, registry)?;
        let mut case = loaded.clone();
        crate::run::absolutize_paths(&mut case);
        if let Some(field) = first_difference(&sim.scenario, &case.scenario) {
            bail!(
                "{}: the case file differs from the scenario its run {} began with (first at `{field}`); \
                 the run would go on with the old one. Delete {} to start the case again from the \
                 edited file, or give the case another name",
                case.file,
                dir.display(),
                dir.display()
            );
        }
        sim.scenario.duration = loaded.scenario.duration;
        let c = sim.clock();
        if c.step as f64 * c.dt >= loaded.scenario.duration * (1.0 - 1e-9) {
            return Ok(format!(
                "{}: already finished at t = {:.4} s",
                loaded.scenario.name,
                c.time()
            ));
        }
        sim
    } else {
        crate::run::absolutize_paths(&mut loaded);
        Simulation::new(&loaded).with_context(|| format!("case {}", loaded.scenario.name))?
    };
    let opts_run = RunOptions {
        threads,
        progress: opts.progress,
        max_steps: None,
        multi: Some(multi.clone()),
        label: loaded.scenario.name.clone(),
    };
    let s = run_in_pool(&mut sim, &RunDir::create(dir)?, &opts_run)?;
    Ok(format!(
        "{}: {} at t = {:.4} s, {:.0} s wall, {:.3e} particle-steps/s",
        loaded.scenario.name,
        s.reason,
        s.simulated_time,
        s.wall_seconds,
        s.particle_steps_per_second
    ))
}

/// Runs the study of folder `dir` and writes its report; returns one line per case.
pub fn study(dir: &Path, registry: &Arc<Registry>, opts: &StudyOptions) -> Result<Vec<String>> {
    let cases = scenarios_in(dir, registry)?;
    if cases.is_empty() {
        bail!("{}: no scenarios (*.ron)", dir.display());
    }
    let mut candidates = cases.clone();
    candidates.extend(scenarios_above(dir, registry));
    // Prerequisites: the scenarios whose run directory holds a case's missing particle file.
    let mut prerequisites: Vec<LoadedScenario> = Vec::new();
    for case in &cases {
        if let Some(file) = missing_particle_file(case) {
            let maker = maker_of(&file, &candidates, &opts.runs).with_context(|| {
                format!(
                    "{}: its particle file {} does not exist and no scenario of the study makes it",
                    case.file,
                    file.display()
                )
            })?;
            if !prerequisites
                .iter()
                .any(|p| p.scenario.name == maker.scenario.name)
            {
                prerequisites.push(maker.clone());
            }
        }
    }
    let multi = if opts.progress {
        MultiProgress::new()
    } else {
        MultiProgress::with_draw_target(indicatif::ProgressDrawTarget::hidden())
    };
    let mut lines = Vec::new();
    for p in &prerequisites {
        let mut p = p.clone();
        p.scenario.duration = p.scenario.duration.max(0.0);
        let no_until = StudyOptions {
            until: None,
            ..opts.clone()
        };
        lines.push(run_case(&p, &no_until, opts.threads, registry, &multi)?);
    }
    let studied: Vec<LoadedScenario> = cases
        .into_iter()
        .filter(|c| {
            !prerequisites
                .iter()
                .any(|p| p.scenario.name == c.scenario.name)
        })
        .collect();
    let queue = Mutex::new(studied.iter().collect::<VecDeque<_>>());
    let results = Mutex::new(Vec::new());
    let jobs = opts.jobs.clamp(1, studied.len().max(1));
    let threads = (opts.threads / jobs).max(1);
    std::thread::scope(|scope| {
        for _ in 0..jobs {
            scope.spawn(|| {
                loop {
                    // Take the next case and release the lock before running it.
                    let Some(case) = queue.lock().unwrap().pop_front() else {
                        break;
                    };
                    let r = run_case(case, opts, threads, registry, &multi);
                    results
                        .lock()
                        .unwrap()
                        .push(r.map_err(|e| format!("{}: {e:#}", case.scenario.name)));
                }
            });
        }
    });
    for r in results.into_inner().unwrap() {
        lines.push(r.map_err(anyhow::Error::msg)?);
    }
    let dirs: Vec<PathBuf> = studied.iter().map(|c| run_dir(&opts.runs, c)).collect();
    crate::report::write_report(
        &dirs,
        &opts.report,
        &crate::report::ReportOptions::default(),
    )?;
    lines.push(format!(
        "report: {}",
        opts.report.join("summary.md").display()
    ));
    Ok(lines)
}
