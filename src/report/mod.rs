//! `triboflow report`: figures (PNG) and a Markdown summary from one or more run directories.
//!
//! A run directory holds `scenario.ron`, `timeseries.csv`, `snapshots/particles_<STEP>.csv`
//! and `maps/charge_density_<STEP>.csv` (each sequence with an `index.csv` of `step,time,file`).
//! Whatever a run lacks (a neutral run has no charge columns and no maps) is skipped; a file
//! that is present but malformed is an error naming the file and line.

mod data;
mod plot;

use crate::output::write_atomic;
use anyhow::{Context, Result, bail};
use data::{Frame, TimeSeries};
use plotters::style::RGBColor;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// What to draw.
#[derive(Clone, Debug, Default)]
pub struct ReportOptions {
    /// Times \[s\] of the charge-density maps and bed pictures (the nearest snapshot/map to each
    /// is drawn); `None`: the run's middle and last snapshot/map (also used for a run whose
    /// `index.csv` is missing, as its frame times are then unknown).
    pub times: Option<Vec<f64>>,
    /// A window (from, to) \[s\]: the summary adds every observable's mean ± sd over it.
    pub window: Option<(f64, f64)>,
}

/// What [`write_report`] did.
#[derive(Clone, Debug, Default)]
pub struct ReportSummary {
    /// The files written, `summary.md` last.
    pub files: Vec<PathBuf>,
    /// What was skipped and why (also listed in `summary.md`).
    pub notes: Vec<String>,
}

impl std::fmt::Display for ReportSummary {
    /// `wrote N files: ...` (one a line), then the notes (`note: ...`).
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        writeln!(f, "wrote {} files:", self.files.len())?;
        for file in &self.files {
            writeln!(f, "  {}", file.display())?;
        }
        for note in &self.notes {
            writeln!(f, "note: {note}")?;
        }
        Ok(())
    }
}

/// Time-series figures other than charge: column (= file stem), title, y-axis label.
const FIGURES: [(&str, &str, &str); 11] = [
    (
        "coordination_number",
        "Mean coordination number",
        "coordination number [-]",
    ),
    (
        "collision_rate",
        "Particle-particle collision rate",
        "collision rate [1/s]",
    ),
    (
        "granular_temperature",
        "Granular temperature",
        "granular temperature [m²/s²]",
    ),
    ("pressure_drop", "Bed pressure drop", "pressure drop [Pa]"),
    ("bed_height", "Bed height", "bed height [m]"),
    (
        "clusters",
        "Clusters of two or more touching particles",
        "clusters [-]",
    ),
    (
        "largest_cluster",
        "Largest cluster",
        "largest cluster [particles]",
    ),
    (
        "mean_cluster_size",
        "Weight-average cluster size",
        "mean cluster size [particles]",
    ),
    (
        "clustered_fraction",
        "Share of particles in clusters",
        "clustered fraction [-]",
    ),
    (
        "unlike_contact_fraction",
        "Share of touching pairs of unlike species",
        "unlike-contact fraction [-]",
    ),
    (
        "wall_layer",
        "Particles touching a side wall",
        "wall layer [particles]",
    ),
];

/// Columns of the last-second statistics table (mean ± standard deviation over the samples of
/// the run's last simulated second): column, heading.
const STATISTICS: [(&str, &str); 16] = [
    ("pressure_drop", "pressure drop [Pa]"),
    ("bed_height", "bed height [m]"),
    ("mean_porosity", "mean porosity [-]"),
    ("coordination_number", "coordination number [-]"),
    ("collision_rate", "collision rate [1/s]"),
    ("granular_temperature", "granular temperature [m²/s²]"),
    ("positive_charge", "positive charge [C]"),
    ("negative_charge", "negative charge [C]"),
    ("net_charge", "net charge [C]"),
    ("charge_to_ground", "charge to ground [C]"),
    ("clusters", "clusters [-]"),
    ("largest_cluster", "largest cluster [particles]"),
    ("mean_cluster_size", "mean cluster size [particles]"),
    ("clustered_fraction", "clustered fraction [-]"),
    ("unlike_contact_fraction", "unlike-contact fraction [-]"),
    ("wall_layer", "wall layer [particles]"),
];

/// Charge columns of `charge.png`: column, legend name, colour.
const CHARGES: [(&str, &str, RGBColor); 3] = [
    ("positive_charge", "positive", RGBColor(214, 39, 40)),
    ("negative_charge", "negative", RGBColor(31, 119, 180)),
    ("net_charge", "net", RGBColor(0, 0, 0)),
];

/// Columns of the end-of-run table: column, heading.
const TABLE: [(&str, &str); 12] = [
    ("time", "time [s]"),
    ("positive_charge", "positive charge [C]"),
    ("negative_charge", "negative charge [C]"),
    ("net_charge", "net charge [C]"),
    ("charge_to_ground", "charge to ground [C]"),
    ("coordination_number", "coordination number [-]"),
    ("collisions", "collisions [-]"),
    ("granular_temperature", "granular temperature [m²/s²]"),
    ("pressure_drop", "pressure drop [Pa]"),
    ("bed_height", "bed height [m]"),
    ("largest_cluster", "largest cluster [particles]"),
    ("unlike_contact_fraction", "unlike-contact fraction [-]"),
];

/// A run directory as read for the report.
struct Run {
    dir: PathBuf,
    /// Scenario name (or directory name), made unique among the runs.
    name: String,
    /// `name` with characters unsafe in file names replaced by `_`.
    stem: String,
    /// Column width and height \[m\], from `scenario.ron`.
    column: Option<(f64, f64)>,
    /// What else `scenario.ron` tells (walls, gas, charging).
    scenario: data::Scenario,
    series: Option<TimeSeries>,
    snapshots: Vec<Frame>,
    maps: Vec<Frame>,
}

/// Writes the report of `run_dirs` into `out` (created if needed): the time-series figures
/// `charge.png`, `coordination_number.png`, `collision_rate.png`, `granular_temperature.png`,
/// `pressure_drop.png`, `bed_height.png` (runs overlaid; a figure no run has data for is
/// skipped), per run and chosen time `<run>_charge_density_<time>.png` and
/// `<run>_bed_<time>.png` (3D: the side view, and `<run>_slice_<time>.png` the mid-depth
/// slice), and `summary.md` embedding them with a table of end-of-run values.
/// Every file is written atomically (temporary file, then rename).
pub fn write_report(
    run_dirs: &[PathBuf],
    out: &Path,
    opts: &ReportOptions,
) -> Result<ReportSummary> {
    if run_dirs.is_empty() {
        bail!("no run directories given");
    }
    let runs = load_runs(run_dirs)?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut summary = ReportSummary::default();
    let mut md = String::from("# triboflow report\n\n## Runs\n\n");
    for run in &runs {
        writeln!(md, "- **{}**: `{}`", run.name, run.dir.display())?;
        if run.series.is_none() {
            summary
                .notes
                .push(format!("{}: no timeseries.csv", run.name));
        }
    }

    md.push_str("\n## End-of-run values\n\n");
    md.push_str(&end_of_run_table(&runs));
    md.push_str(&statistics_table(&runs, None));
    if let Some(window) = opts.window {
        md.push_str(&statistics_table(&runs, Some(window)));
    }

    set_up_figure(&runs, out, &mut md, &mut summary)?;

    md.push_str("\n## Time series\n\n");
    time_series_figures(&runs, out, &mut md, &mut summary)?;
    side_by_side_figures(&runs, out, opts.times.as_deref(), &mut md, &mut summary)?;
    for run in &runs {
        run_figures(run, out, opts.times.as_deref(), &mut md, &mut summary)?;
    }

    if !summary.notes.is_empty() {
        md.push_str("## Notes\n\n");
        for note in &summary.notes {
            writeln!(md, "- {note}")?;
        }
    }
    let md_path = out.join("summary.md");
    write_atomic(&md_path, md.as_bytes())?;
    summary.files.push(md_path);
    Ok(summary)
}

/// Draws the time-series figures of `runs` into `out`, skipping those no run has data for,
/// and embeds them in `md`.
fn time_series_figures(
    runs: &[Run],
    out: &Path,
    md: &mut String,
    summary: &mut ReportSummary,
) -> Result<()> {
    let mut charge_curves = Vec::new();
    for (i, run) in runs.iter().enumerate() {
        for (column, quantity, color) in CHARGES {
            if let Some(points) = run.series.as_ref().and_then(|s| s.points(column)) {
                charge_curves.push(plot::Curve {
                    label: format!("{}: {quantity}", run.name),
                    points,
                    color,
                    run: i,
                });
            }
        }
    }
    let mut figures = vec![(
        "charge",
        "Charge of the particles",
        "charge [C]",
        charge_curves,
    )];
    for (column, title, y_desc) in FIGURES {
        let curves = runs
            .iter()
            .enumerate()
            .filter_map(|(i, run)| {
                Some(plot::Curve {
                    label: run.name.clone(),
                    points: run.series.as_ref()?.points(column)?,
                    color: plot::PALETTE[i % plot::PALETTE.len()],
                    run: i,
                })
            })
            .collect();
        figures.push((column, title, y_desc, curves));
    }
    for (stem, title, y_desc, curves) in figures {
        if curves.iter().all(|c: &plot::Curve| c.points.is_empty()) {
            summary
                .notes
                .push(format!("{stem}.png skipped: no run has this time series"));
            continue;
        }
        let file = format!("{stem}.png");
        plot::time_series(&out.join(&file), title, y_desc, &curves)?;
        writeln!(md, "### {title}\n\n![{title}]({file})\n")?;
        summary.files.push(out.join(file));
    }
    Ok(())
}

/// The first run with a column and a gas (else the first with a column) draws `setup.png`,
/// the sketch of the set-up with its bed at t = 0, and `initial_bed.png`, that bed by charge.
fn set_up_figure(
    runs: &[Run],
    out: &Path,
    md: &mut String,
    summary: &mut ReportSummary,
) -> Result<()> {
    let with_column = || runs.iter().filter(|r| r.column.is_some());
    let Some(run) = with_column()
        .find(|r| r.scenario.inlet_velocity.is_some())
        .or_else(|| with_column().next())
    else {
        summary
            .notes
            .push("setup.png skipped: no run names its column".into());
        return Ok(());
    };
    let column = run.column.expect("filtered on the column");
    let first = data::pick(&run.snapshots, Some(&[0.0]));
    let particles = match first.first() {
        Some(frame) => data::read_particles(&frame.path)?,
        None => Vec::new(),
    };
    let title = format!("Set-up of {}", run.name);
    plot::set_up(
        &out.join("setup.png"),
        &title,
        &plot::SetUp {
            column,
            walls: &run.scenario.walls,
            gas_cells: run.scenario.gas_cells,
            inlet_velocity: run.scenario.inlet_velocity,
            particles: &particles,
        },
    )?;
    writeln!(md, "\n## Set-up\n\n![{title}](setup.png)\n")?;
    summary.files.push(out.join("setup.png"));
    if let Some(frame) = first.first().filter(|_| !particles.is_empty()) {
        let domain = (
            (0.0, column.0),
            (0.0, picture_height(&particles, column.0, column.1)),
        );
        let title = format!("{}: the bed at {}", run.name, when(frame));
        plot::bed(&out.join("initial_bed.png"), &title, &particles, domain)?;
        writeln!(md, "![{title}](initial_bed.png)\n")?;
        summary.files.push(out.join("initial_bed.png"));
    }
    Ok(())
}

/// For every gas velocity with a neutral and a chargeable run (the first of each, in the order
/// given), `side_by_side_<v>mm_s.png`: their bed pictures at `times` in two rows, neutral
/// above, on one charge scale.
fn side_by_side_figures(
    runs: &[Run],
    out: &Path,
    times: Option<&[f64]>,
    md: &mut String,
    summary: &mut ReportSummary,
) -> Result<()> {
    let mut velocities: Vec<f64> = Vec::new();
    for v in runs.iter().filter_map(|r| r.scenario.inlet_velocity) {
        if !velocities.contains(&v) {
            velocities.push(v);
        }
    }
    for v in velocities {
        let at_v = |chargeable: bool| {
            runs.iter().find(|r| {
                r.scenario.inlet_velocity == Some(v)
                    && r.scenario.chargeable == chargeable
                    && r.column.is_some()
            })
        };
        let (Some(neutral), Some(chargeable)) = (at_v(false), at_v(true)) else {
            continue;
        };
        let mut rows = Vec::new();
        let mut top: f64 = 0.0;
        let (w, h) = chargeable.column.expect("filtered on the column");
        for (run, kind) in [(neutral, "neutral"), (chargeable, "chargeable")] {
            let mut row = Vec::new();
            for frame in data::pick(&run.snapshots, times) {
                let particles = data::read_particles(&frame.path)?;
                top = top.max(picture_height(&particles, w, h));
                row.push(plot::Panel {
                    caption: format!("{kind}, {}", when(&frame)),
                    particles,
                });
            }
            rows.push(row);
        }
        if rows.iter().all(Vec::is_empty) {
            continue;
        }
        let mm_s = plot::fmt_num(v * 1e3);
        let file = format!("side_by_side_{mm_s}mm_s.png");
        let title = format!("v_g = {mm_s} mm/s: neutral (top), chargeable (bottom)");
        plot::bed_grid(&out.join(&file), &title, &rows, ((0.0, w), (0.0, top)))?;
        writeln!(
            md,
            "## Neutral and chargeable at {mm_s} mm/s\n\n{} (top) and {} (bottom), particles \
             by charge on one scale.\n\n![{title}]({file})\n",
            neutral.name, chargeable.name
        )?;
        summary.files.push(out.join(file));
    }
    Ok(())
}

/// Draws the charge-density maps and bed pictures of `run` at `times` into `out` and embeds
/// them in `md`.
fn run_figures(
    run: &Run,
    out: &Path,
    times: Option<&[f64]>,
    md: &mut String,
    summary: &mut ReportSummary,
) -> Result<()> {
    let maps = data::pick(&run.maps, times);
    let snapshots = data::pick(&run.snapshots, times);
    if !maps.is_empty() || !snapshots.is_empty() {
        writeln!(md, "## {}\n", run.name)?;
    }
    if maps.is_empty() {
        summary
            .notes
            .push(format!("{}: no charge-density maps", run.name));
    }
    // In 3D the map sums the charge over the depth: a depth-integrated (surface) density.
    let density = if run.scenario.depth.is_some() {
        "depth-integrated charge density"
    } else {
        "surface charge density"
    };
    for frame in maps {
        let map = data::read_map(&frame.path, run.column)?;
        let file = format!("{}_charge_density_{}.png", run.stem, tag(&frame));
        let title = format!("{}: {density}, {}", run.name, when(&frame));
        plot::charge_density(&out.join(&file), &title, &map)?;
        writeln!(
            md,
            "### Charge density, {}\n\n![{title}]({file})\n",
            when(&frame)
        )?;
        summary.files.push(out.join(file));
    }
    if snapshots.is_empty() {
        summary.notes.push(format!("{}: no snapshots", run.name));
    }
    for frame in snapshots {
        let particles = data::read_particles(&frame.path)?;
        let Some(domain) = run
            .column
            .map(|(w, h)| ((0.0, w), (0.0, picture_height(&particles, w, h))))
            .or_else(|| extent(&particles))
        else {
            summary
                .notes
                .push(format!("{}: no particles", frame.path.display()));
            continue;
        };
        let file = format!("{}_bed_{}.png", run.stem, tag(&frame));
        let Some(depth) = run.scenario.depth else {
            let title = format!("{}: particles by charge, {}", run.name, when(&frame));
            plot::bed(&out.join(&file), &title, &particles, domain)?;
            writeln!(md, "### Bed, {}\n\n![{title}]({file})\n", when(&frame))?;
            summary.files.push(out.join(file));
            continue;
        };
        let title = format!("{}: side view by charge, {}", run.name, when(&frame));
        plot::bed(&out.join(&file), &title, &particles, domain)?;
        writeln!(
            md,
            "### Bed (side view), {}\n\n![{title}]({file})\n",
            when(&frame)
        )?;
        summary.files.push(out.join(file));
        let file = format!("{}_slice_{}.png", run.stem, tag(&frame));
        let title = format!("{}: mid-depth slice by charge, {}", run.name, when(&frame));
        plot::bed(
            &out.join(&file),
            &title,
            &mid_depth_slice(&particles, depth),
            domain,
        )?;
        writeln!(
            md,
            "### Bed (mid-depth slice), {}\n\n![{title}]({file})\n",
            when(&frame)
        )?;
        summary.files.push(out.join(file));
    }
    Ok(())
}

/// The section of a 3D bed by the plane z = depth / 2: each sphere the plane cuts, as its
/// circle of section (radius sqrt(R^2 - (z - depth/2)^2)).
fn mid_depth_slice(particles: &[data::Particle], depth: f64) -> Vec<data::Particle> {
    let z = 0.5 * depth;
    particles
        .iter()
        .filter(|p| (p.z - z).abs() < p.radius)
        .map(|p| data::Particle {
            radius: (p.radius * p.radius - (p.z - z).powi(2)).sqrt(),
            ..p.clone()
        })
        .collect()
}

/// Height \[m\] of a bed picture of a column `w` x `h`: 1.1 x the highest particle top, so that the
/// bed fills the picture, but at least the width and at most the column.
fn picture_height(particles: &[data::Particle], w: f64, h: f64) -> f64 {
    let top = particles.iter().map(|p| p.y + p.radius).fold(0.0, f64::max);
    (1.1 * top).clamp(w.min(h), h)
}

/// Reads the run directories; names are the scenario names (else the directory names),
/// suffixed `_2`, `_3`, ... where they repeat.
fn load_runs(run_dirs: &[PathBuf]) -> Result<Vec<Run>> {
    let mut runs: Vec<Run> = Vec::new();
    for dir in run_dirs {
        if !dir.is_dir() {
            bail!("run directory {} does not exist", dir.display());
        }
        if !["scenario.ron", "timeseries.csv", "snapshots"]
            .iter()
            .any(|f| dir.join(f).exists())
        {
            bail!(
                "{} is not a run directory (no scenario.ron, timeseries.csv or snapshots/): give the directory a `triboflow run` wrote",
                dir.display()
            );
        }
        let scenario = data::read_scenario(dir);
        let base = scenario.name.clone().unwrap_or_else(|| {
            dir.canonicalize()
                .ok()
                .and_then(|d| Some(d.file_name()?.to_string_lossy().into_owned()))
                .unwrap_or_else(|| "run".to_string())
        });
        let mut name = base.clone();
        let mut k = 1;
        while runs.iter().any(|r| r.name == name) {
            k += 1;
            name = format!("{base}_{k}");
        }
        runs.push(Run {
            dir: dir.clone(),
            stem: name
                .chars()
                .map(|c| match c {
                    'a'..='z' | 'A'..='Z' | '0'..='9' | '-' | '_' | '.' => c,
                    _ => '_',
                })
                .collect(),
            name,
            column: scenario.column,
            scenario,
            series: TimeSeries::read(&dir.join("timeseries.csv"))?,
            snapshots: data::frames(&dir.join("snapshots"), "particles")?,
            maps: data::frames(&dir.join("maps"), "charge_density")?,
        });
    }
    Ok(runs)
}

/// The Markdown table of the last time-series row of each run, with the [`TABLE`] columns
/// that at least one run has.
fn end_of_run_table(runs: &[Run]) -> String {
    let columns: Vec<(&str, &str)> = TABLE
        .into_iter()
        .filter(|(c, _)| {
            runs.iter()
                .any(|r| r.series.as_ref().is_some_and(|s| s.last(c).is_some()))
        })
        .collect();
    let mut md = String::from("| run |");
    for (_, heading) in &columns {
        md.push_str(&format!(" {heading} |"));
    }
    md.push_str("\n|---|");
    md.push_str(&"---:|".repeat(columns.len()));
    md.push('\n');
    for run in runs {
        md.push_str(&format!("| {} |", run.name));
        for (column, _) in &columns {
            let value = run.series.as_ref().and_then(|s| s.last(column));
            md.push_str(&format!(
                " {} |",
                value.map_or("–".to_string(), plot::fmt_num)
            ));
        }
        md.push('\n');
    }
    md
}

/// The Markdown table of the mean ± sample standard deviation of the [`STATISTICS`] columns
/// over `window` (from, to) \[s\], or over each run's last simulated second (the samples with
/// t >= t_end - 1 s) if `None`; one row per column that at least one run has.
fn statistics_table(runs: &[Run], window: Option<(f64, f64)>) -> String {
    let stats = |run: &Run, column: &str| {
        let series = run.series.as_ref()?;
        match window {
            Some((from, to)) => series.window(column, from, to),
            None => series.window(
                column,
                series.points(column)?.last()?.0 - 1.0,
                f64::INFINITY,
            ),
        }
    };
    let heading = match window {
        Some((from, to)) => format!(
            "\n## {from} s to {to} s: mean ± standard deviation\n\nOver the samples with {from} \
             s <= t <= {to} s.\n\n| quantity |"
        ),
        None => "\n## Last second: mean ± standard deviation\n\nOver the samples of each run's \
                 last simulated second (t >= t_end - 1 s; the whole run if shorter).\n\n| quantity |"
            .to_string(),
    };
    let mut md = heading;
    for run in runs {
        md.push_str(&format!(" {} |", run.name));
    }
    md.push_str("\n|---|");
    md.push_str(&"---:|".repeat(runs.len()));
    md.push('\n');
    for (column, heading) in STATISTICS {
        if runs.iter().all(|r| stats(r, column).is_none()) {
            continue;
        }
        md.push_str(&format!("| {heading} |"));
        for run in runs {
            let cell = stats(run, column).map_or("–".to_string(), |(mean, sd)| {
                format!("{} ± {}", plot::fmt_num(mean), plot::fmt_num(sd))
            });
            md.push_str(&format!(" {cell} |"));
        }
        md.push('\n');
    }
    md
}

/// The x and y extent of the particles including their radii \[m\], `None` if there are none.
fn extent(particles: &[data::Particle]) -> Option<((f64, f64), (f64, f64))> {
    let lo_hi = |f: &dyn Fn(&data::Particle) -> (f64, f64)| {
        particles
            .iter()
            .map(f)
            .fold(None, |acc: Option<(f64, f64)>, (lo, hi)| {
                Some(acc.map_or((lo, hi), |(a, b)| (a.min(lo), b.max(hi))))
            })
    };
    Some((
        lo_hi(&|p| (p.x - p.radius, p.x + p.radius))?,
        lo_hi(&|p| (p.y - p.radius, p.y + p.radius))?,
    ))
}

/// File-name tag of a frame: its time (`0.25s`) or, if unknown, its step (`step120`).
fn tag(frame: &Frame) -> String {
    match frame.time {
        Some(t) => format!("{}s", trimmed_time(t)),
        None => format!("step{}", frame.step),
    }
}

/// Human-readable moment of a frame: `t = 0.25 s` or `step 120`.
fn when(frame: &Frame) -> String {
    match frame.time {
        Some(t) => format!("t = {} s", trimmed_time(t)),
        None => format!("step {}", frame.step),
    }
}

/// `t` \[s\] to 5 significant digits, trailing zeros dropped (a snapshot at step k has t = k dt,
/// 0.999999 s for the requested 1 s: shown as `1`).
fn trimmed_time(t: f64) -> String {
    let decimals = if t > 0.0 {
        (4 - t.log10().floor() as i32).clamp(0, 12) as usize
    } else {
        0
    };
    let s = format!("{t:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The mid-depth slice keeps the spheres the plane z = depth/2 cuts, each as its circle of
    /// section: at a distance 0.6 R from the plane, radius 0.8 R (3-4-5); a sphere 1.01 R away
    /// is not cut.
    #[test]
    fn mid_depth_slice_keeps_the_circles_of_section() {
        let r = 5e-5;
        let at = |z: f64| data::Particle {
            x: 1e-3,
            y: 1e-3,
            z,
            radius: r,
            charge: 1e-15,
        };
        let depth = 1e-3;
        let slice = mid_depth_slice(
            &[at(0.5e-3), at(0.5e-3 + 0.6 * r), at(0.5e-3 - 1.01 * r)],
            depth,
        );
        assert_eq!(slice.len(), 2);
        assert_eq!(slice[0].radius, r);
        assert!(
            (slice[1].radius / (0.8 * r) - 1.0).abs() < 1e-12,
            "{}",
            slice[1].radius
        );
        assert_eq!(slice[1].charge, 1e-15);
    }
}
