//! The run loop: steps a simulation to its end or stop condition, inside one rayon pool, and
//! writes the run directory (see [`crate::output`]) with progress on the terminal.

use crate::checkpoint::Checkpoint;
use crate::output::{particles_csv, particles_vtk, timeseries_csv, write_atomic};
use crate::scenario::StopCondition;
use crate::simulation::Simulation;
use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use triboflow_systems::state::{Particles, SpeciesTable};

/// How to run.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// Worker threads (results do not depend on it).
    pub threads: usize,
    /// Show a progress bar (when stderr is a terminal) or periodic progress lines.
    pub progress: bool,
    /// Stop after this many steps of this invocation (used by tests that interrupt a run).
    pub max_steps: Option<u64>,
    /// Show the progress bar in this group (studies: one bar per case).
    pub multi: Option<indicatif::MultiProgress>,
    /// Name shown on the progress bar.
    pub label: String,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
            progress: false,
            max_steps: None,
            multi: None,
            label: String::new(),
        }
    }
}

/// What a finished (or stopped) run did.
#[derive(Clone, Debug)]
pub struct RunSummary {
    pub dir: PathBuf,
    pub steps: u64,
    pub simulated_time: f64,
    pub wall_seconds: f64,
    pub particle_steps_per_second: f64,
    /// Why the run ended.
    pub reason: String,
}

/// Files of the run directory.
pub struct RunDir(pub PathBuf);

impl RunDir {
    pub fn create(path: &Path) -> Result<Self> {
        std::fs::create_dir_all(path.join("snapshots"))
            .with_context(|| format!("creating {}", path.display()))?;
        Ok(RunDir(path.to_path_buf()))
    }
    pub fn file(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
    fn write_timeseries(&self, sim: &Simulation) -> Result<()> {
        write_atomic(
            &self.file("timeseries.csv"),
            timeseries_csv(sim.timeseries()).as_bytes(),
        )
    }
    fn write_checkpoint(&self, sim: &Simulation) -> Result<()> {
        Checkpoint::new(sim.scenario.to_ron(), sim.clock().step, sim.save_state()?)
            .write(&self.file("checkpoint.bin"))
    }
    /// Particle snapshot (VTK + CSV), the snapshot index and file series, then the plug-ins'
    /// snapshot writers (gas field, charge maps).
    fn write_snapshot(&self, sim: &Simulation) -> Result<()> {
        let clock = sim.clock();
        let name = format!("particles_{:010}", clock.step);
        let dir = self.0.join("snapshots");
        let p = sim.world.resource::<Particles>();
        write_atomic(
            &dir.join(format!("{name}.vtk")),
            particles_vtk(p, clock.time()).as_bytes(),
        )?;
        write_atomic(
            &dir.join(format!("{name}.csv")),
            particles_csv(p, sim.world.resource::<SpeciesTable>()).as_bytes(),
        )?;
        crate::output::write_step_index(&dir, "particles_", clock.dt)?;
        crate::output::write_vtk_series(&dir, "particles", clock.dt)?;
        for writer in &sim.world.resource::<crate::simulation::SnapshotWriters>().0 {
            writer(&sim.world, &self.0, clock.step)?;
        }
        Ok(())
    }
}

/// Steps `sim` until its duration or a stop condition, writing into `dir`. A run resumed from a
/// checkpoint continues where it stopped and gives the same files as an uninterrupted run.
pub fn run(sim: &mut Simulation, dir: &RunDir, opts: &RunOptions) -> Result<RunSummary> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(opts.threads)
        .build()?;
    pool.install(|| run_in_pool(sim, dir, opts))
}

fn run_in_pool(sim: &mut Simulation, dir: &RunDir, opts: &RunOptions) -> Result<RunSummary> {
    write_atomic(&dir.file("scenario.ron"), sim.scenario.to_ron().as_bytes())?;
    let clock = sim.clock();
    let dt = clock.dt;
    let end_step = (sim.scenario.duration / dt - 1e-6).ceil().max(0.0) as u64;
    let start_step = clock.step;
    let out = sim.scenario.output.clone();
    let snapshot_every = out
        .snapshot_interval
        .map(|s| ((s / dt).round() as u64).max(1));
    let snapshot_steps: Vec<u64> = out
        .snapshot_times
        .iter()
        .map(|t| (t / dt).round() as u64)
        .collect();
    let snapshot_due = |step: u64| {
        snapshot_every.is_some_and(|k| step.is_multiple_of(k)) || snapshot_steps.contains(&step)
    };
    let n = sim.particles().len() as f64;
    let bar = progress_bar(opts, end_step, start_step);
    let started = Instant::now();
    let (mut last_checkpoint, mut last_flush, mut last_report) =
        (Instant::now(), Instant::now(), Instant::now());
    let mut rows = sim.timeseries().rows.len();
    let mut reason = "reached the end time".to_string();
    if start_step == 0 && (snapshot_every.is_some() || snapshot_due(0)) {
        dir.write_snapshot(sim)?;
    }
    while sim.clock().step < end_step {
        if opts
            .max_steps
            .is_some_and(|m| sim.clock().step - start_step >= m)
        {
            reason = "step limit of this invocation".into();
            break;
        }
        sim.step();
        let step = sim.clock().step;
        if snapshot_due(step) {
            dir.write_snapshot(sim)?;
        }
        if out.checkpoint_steps.is_some_and(|k| step.is_multiple_of(k)) {
            dir.write_checkpoint(sim)?;
            dir.write_timeseries(sim)?;
        }
        let new_rows = sim.timeseries().rows.len();
        if new_rows != rows {
            rows = new_rows;
            if let Some(why) = stop_reason(sim) {
                reason = why;
                break;
            }
        }
        if step.is_multiple_of(1024) {
            let now = Instant::now();
            if now - last_report > Duration::from_millis(250) {
                last_report = now;
                let rate = (step - start_step) as f64 * n / (now - started).as_secs_f64();
                bar.set_position(step);
                bar.set_message(format!(
                    "t = {:.4e} s | {:.3e} particle-steps/s",
                    step as f64 * dt,
                    rate
                ));
            }
            if now - last_checkpoint > Duration::from_secs_f64(out.checkpoint_minutes * 60.0) {
                last_checkpoint = now;
                dir.write_checkpoint(sim)?;
                dir.write_timeseries(sim)?;
            }
            if now - last_flush > Duration::from_secs(30) {
                last_flush = now;
                dir.write_timeseries(sim)?;
            }
        }
    }
    bar.finish_and_clear();
    let wall = started.elapsed().as_secs_f64();
    dir.write_timeseries(sim)?;
    write_atomic(
        &dir.file("final_state.csv"),
        particles_csv(sim.particles(), sim.world.resource::<SpeciesTable>()).as_bytes(),
    )?;
    dir.write_checkpoint(sim)?;
    let steps = sim.clock().step - start_step;
    let summary = RunSummary {
        dir: dir.0.clone(),
        steps,
        simulated_time: sim.clock().time(),
        wall_seconds: wall,
        particle_steps_per_second: steps as f64 * n / wall.max(1e-9),
        reason,
    };
    write_atomic(
        &dir.file("summary.txt"),
        summary_text(sim, &summary).as_bytes(),
    )?;
    dir.log_invocation(start_step as f64 * dt, &summary, opts.threads)?;
    Ok(summary)
}

/// Header of `run_log.csv`: one row per invocation (run, then each resume) of a run directory.
pub const RUN_LOG_HEADER: &str =
    "from_time,to_time,steps,wall_seconds,particle_steps_per_s,threads,reason";

impl RunDir {
    /// Appends this invocation to `run_log.csv` (rewritten atomically), so that the wall time of
    /// a run that was stopped and resumed is the sum of its rows.
    fn log_invocation(&self, from_time: f64, s: &RunSummary, threads: usize) -> Result<()> {
        let path = self.file("run_log.csv");
        let mut log = match std::fs::read_to_string(&path) {
            Ok(text) if text.starts_with(RUN_LOG_HEADER) => text,
            _ => format!("{RUN_LOG_HEADER}\n"),
        };
        log += &format!(
            "{from_time:.9e},{:.9e},{},{:.3},{:.4e},{threads},\"{}\"\n",
            s.simulated_time,
            s.steps,
            s.wall_seconds,
            s.particle_steps_per_second,
            s.reason.replace('"', "'"),
        );
        write_atomic(&path, log.as_bytes())
    }
}

fn stop_reason(sim: &Simulation) -> Option<String> {
    let t = sim.clock().time();
    sim.scenario.stop_when.iter().find_map(|c| match *c {
        StopCondition::MaxSpeedBelow { speed, after } => {
            let v = triboflow_systems::diagnostics::max_speed(sim.particles());
            (t >= after && v < speed).then(|| format!("max speed {v:.3e} m/s < {speed:e} m/s"))
        }
    })
}

fn progress_bar(opts: &RunOptions, end: u64, start: u64) -> ProgressBar {
    if !opts.progress {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::with_draw_target(Some(end), ProgressDrawTarget::stderr_with_hz(4));
    let bar = match &opts.multi {
        Some(m) => m.add(bar),
        None => bar,
    };
    bar.set_prefix(opts.label.clone());
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix:24} {bar:30} {percent:>3}% | {msg} | elapsed {elapsed} | ETA {eta}",
        )
        .expect("template"),
    );
    bar.set_position(start);
    bar
}

/// A one-screen summary of a finished run: what ran and the last sampled values.
pub fn summary_text(sim: &Simulation, s: &RunSummary) -> String {
    let mut out = format!(
        "run `{}` finished: {}\n  steps {} (dt = {:.3e} s), simulated time {:.6} s\n  wall time {:.1} s, {:.3e} particle-steps/s, {} particles\n",
        sim.scenario.name,
        s.reason,
        s.steps,
        sim.clock().dt,
        s.simulated_time,
        s.wall_seconds,
        s.particle_steps_per_second,
        sim.particles().len()
    );
    let ts = sim.timeseries();
    if let Some(row) = ts.rows.last() {
        out += "  last sample:\n";
        for (name, v) in ts.header.iter().zip(row) {
            out += &format!("    {name:<26} {v:.6e}\n");
        }
    }
    out += &format!("  outputs in {}\n", s.dir.display());
    out
}
