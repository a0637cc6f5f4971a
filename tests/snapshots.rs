//! Snapshot files of the plug-ins, through the run loop (`triboflow::run::run`): the `gas` system
//! writes `snapshots/gas_<STEP>.vtk` beside every `snapshots/particles_<STEP>.vtk` (and the
//! ParaView file series `gas.vtk.series`), `condenser_charging` writes the 20 x 20 charge density
//! maps `maps/charge_density_<STEP>.csv` with `maps/index.csv`, and `triboflow report` draws
//! those maps.

mod common;
use std::collections::BTreeMap;
use std::fs;
use std::path::Path;
use triboflow::run::{RunDir, RunOptions, run};

const R: f64 = 5e-5;
/// Column width and height \[m\] and gas cells (nx, ny).
const WIDTH: f64 = 2e-3;
const HEIGHT: f64 = 4e-3;
const CELLS: (usize, usize) = (5, 10);
/// DEM steps: dt 1e-6 s, 400 steps, a snapshot every 100 (steps 0, 100, ..., 400) and one at
/// the time of step 250 (`snapshot_times`, off the interval's grid).
const DT: f64 = 1e-6;
const STEPS: u64 = 400;
const SNAPSHOT_EVERY: u64 = 100;
const EXTRA_SNAPSHOT: u64 = 250;

/// A small chargeable fluidized bed: 60 spheres of the two species of the reference study
/// (5.9 V, 4.1 V) on a loose lattice with random velocities of 0.5 m/s in a closed conducting
/// steel column (3.5 V), softened x 1e-3 so that dt = 1e-6 s; they collide with each other and
/// the walls within tens of steps, so the charges at the later snapshots are non-trivial. The
/// column is closed at the top for the particles so that every particle stays on the map grid.
fn scenario(dir: &Path, charging: bool) -> String {
    let mut rows = String::from(common::HEADER);
    let mut state = 12345u64;
    let mut rand = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    // 4 rows of 15, 0.3 R from the side walls and the base, gaps of 0.67 R between neighbours.
    let pitch = (WIDTH - 2.6 * R) / 14.0;
    for k in 0..60u64 {
        let (i, j) = (k % 15, k / 15);
        let (x, y) = (1.3 * R + i as f64 * pitch, 1.3 * R + j as f64 * pitch);
        let angle = 2.0 * std::f64::consts::PI * rand();
        let (vx, vy) = (0.5 * angle.cos(), 0.5 * angle.sin());
        let species = if k % 2 == 0 { "high_phi" } else { "low_phi" };
        rows += &format!(
            "{},{x:e},{y:e},0,{R:e},{species},{vx:e},{vy:e},0,0,0,0,0\n",
            k + 1
        );
    }
    fs::write(dir.join("particles.csv"), rows).unwrap();
    let charging = if charging {
        r#"(name: "condenser_charging"), (name: "coulomb_cutoff", every: 10),"#
    } else {
        ""
    };
    format!(
        r#"Scenario(
    version: 1, name: "snapshot_test", dimension: Quasi2d,
    column: (width: {WIDTH:e}, height: {HEIGHT:e}, depth: 1e-4),
    {species}
    walls: [
        (side: Left, material: "steel", conductive: true),
        (side: Right, material: "steel", conductive: true),
        (side: Bottom, material: "steel", conductive: true),
        (side: Top, material: "steel", conductive: true),
    ],
    particles: Csv(path: "particles.csv"),
    stiffness_factor: 1e-3,
    time_step: Fixed({DT:e}),
    duration: {duration:e},
    systems: [
        (name: "neighbour_grid"),
        (name: "hertz_mindlin", params: (restitution: Some(0.9))),
        {charging}
        (name: "porosity"),
        (name: "di_felice_drag"),
        (name: "gas", every: 5, params: (cells: ({nx}, {ny}, 1), inlet_velocity: 0.05)),
        (name: "gravity"),
        (name: "integration"),
        (name: "diagnostics", params: (interval: Some(1e-5))),
    ],
    output: (snapshot_interval: Some({interval:e}), snapshot_times: [{extra:e}]),
    // Softened 1000 x and stirred at up to 0.6 m/s, the pairs overlap by up to about 5 %.
    checks: (max_overlap: 0.1),
)"#,
        species = common::CHARGEABLE_SPECIES,
        duration = STEPS as f64 * DT,
        interval = SNAPSHOT_EVERY as f64 * DT,
        extra = EXTRA_SNAPSHOT as f64 * DT,
        nx = CELLS.0,
        ny = CELLS.1,
    )
}

/// Runs the scenario into `dir/run` and returns that directory.
fn run_case(dir: &Path, charging: bool) -> std::path::PathBuf {
    let mut sim = common::build(&scenario(dir, charging), dir.to_path_buf());
    let out = RunDir::create(&dir.join("run")).unwrap();
    let summary = run(
        &mut sim,
        &out,
        &RunOptions {
            threads: 1,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(summary.steps, STEPS);
    out.0
}

fn snapshot_steps() -> Vec<u64> {
    let mut steps: Vec<u64> = (0..=STEPS).step_by(SNAPSHOT_EVERY as usize).collect();
    steps.push(EXTRA_SNAPSHOT);
    steps.sort_unstable();
    steps
}

/// A legacy VTK RECTILINEAR_GRID as written by `write_gas_vtk`: DIMENSIONS, the number of cell
/// data tuples, and each CELL_DATA array by name (scalars: 1 value a cell, vectors: 3).
struct GasVtk {
    dimensions: [usize; 3],
    coordinates: [Vec<f64>; 3],
    cells: usize,
    arrays: BTreeMap<String, Vec<f64>>,
}

fn read_gas_vtk(path: &Path) -> GasVtk {
    let text = fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("# vtk DataFile Version 3.0"));
    let _title = lines.next();
    assert_eq!(lines.next(), Some("ASCII"));
    assert_eq!(lines.next(), Some("DATASET RECTILINEAR_GRID"));
    let numbers = |line: &str| -> Vec<f64> {
        line.split_whitespace()
            .map(|v| {
                v.parse()
                    .unwrap_or_else(|_| panic!("`{v}` is not a number"))
            })
            .collect()
    };
    let dims: Vec<usize> = lines
        .next()
        .unwrap()
        .strip_prefix("DIMENSIONS ")
        .unwrap()
        .split_whitespace()
        .map(|v| v.parse().unwrap())
        .collect();
    let dimensions = [dims[0], dims[1], dims[2]];
    let mut coordinates: [Vec<f64>; 3] = Default::default();
    for (a, name) in ["X_COORDINATES", "Y_COORDINATES", "Z_COORDINATES"]
        .iter()
        .enumerate()
    {
        let head = lines.next().unwrap();
        assert_eq!(head, format!("{name} {} double", dimensions[a]));
        coordinates[a] = numbers(lines.next().unwrap());
        assert_eq!(coordinates[a].len(), dimensions[a], "{name}");
    }
    let cells: usize = lines
        .next()
        .unwrap()
        .strip_prefix("CELL_DATA ")
        .unwrap()
        .parse()
        .unwrap();
    let mut arrays = BTreeMap::new();
    while let Some(head) = lines.next() {
        let words: Vec<&str> = head.split_whitespace().collect();
        let width = match words[0] {
            "SCALARS" => {
                assert_eq!(lines.next(), Some("LOOKUP_TABLE default"));
                1
            }
            "VECTORS" => 3,
            other => panic!("unexpected `{other}` in {}", path.display()),
        };
        let mut values = Vec::with_capacity(cells * width);
        for _ in 0..cells {
            let row = numbers(lines.next().expect("truncated array"));
            assert_eq!(row.len(), width, "{}", words[1]);
            values.extend(row);
        }
        assert!(values.iter().all(|v| v.is_finite()), "{}", words[1]);
        arrays.insert(words[1].to_string(), values);
    }
    GasVtk {
        dimensions,
        coordinates,
        cells,
        arrays,
    }
}

/// Rows of a CSV file with a header: each row as a map column -> text.
fn read_csv(path: &Path) -> Vec<BTreeMap<String, String>> {
    let text = fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    lines
        .map(|line| {
            let cells: Vec<&str> = line.split(',').collect();
            assert_eq!(cells.len(), header.len(), "{}: `{line}`", path.display());
            header
                .iter()
                .zip(cells)
                .map(|(h, c)| (h.to_string(), c.to_string()))
                .collect()
        })
        .collect()
}

fn num(row: &BTreeMap<String, String>, column: &str) -> f64 {
    row[column].parse().unwrap()
}

fn no_temporary_files(dir: &Path) {
    let left: Vec<String> = fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .filter(|n| n.contains(".tmp"))
        .collect();
    assert!(left.is_empty(), "{}: {left:?}", dir.display());
}

#[test]
fn gas_vtk_is_written_beside_every_particle_snapshot() {
    let tmp = common::temp_dir();
    let run_dir = run_case(tmp.path(), true);
    let snapshots = run_dir.join("snapshots");
    let (nx, ny) = CELLS;
    for step in snapshot_steps() {
        assert!(snapshots.join(format!("particles_{step:010}.vtk")).exists());
        let vtk = read_gas_vtk(&snapshots.join(format!("gas_{step:010}.vtk")));
        assert_eq!(vtk.dimensions, [nx + 1, ny + 1, 2]);
        assert_eq!(vtk.cells, nx * ny, "cells of gas_{step:010}.vtk");
        // The grid spans the column (quasi-2D: z over the depth around the particle plane).
        let last = |a: usize| *vtk.coordinates[a].last().unwrap();
        assert!((last(0) - WIDTH).abs() < 1e-15 && (last(1) - HEIGHT).abs() < 1e-15);
        assert!((vtk.coordinates[2][0] + 0.5e-4).abs() < 1e-18);
        let names: Vec<&str> = vtk.arrays.keys().map(String::as_str).collect();
        assert_eq!(
            names,
            [
                "gas_density",
                "gas_velocity",
                "momentum_source",
                "porosity",
                "pressure"
            ]
        );
        for (name, values) in &vtk.arrays {
            let width = if name.starts_with("gas_v") || name.starts_with("momentum") {
                3
            } else {
                1
            };
            assert_eq!(values.len(), nx * ny * width, "{name}");
        }
        // Physical ranges: pressure near p0 (within 1 %), porosity in (0, 1].
        assert!(
            vtk.arrays["pressure"]
                .iter()
                .all(|p| (p / 101_325.0 - 1.0).abs() < 1e-2)
        );
        assert!(vtk.arrays["porosity"].iter().all(|e| *e > 0.0 && *e <= 1.0));
        if step > 0 {
            // After gas steps with the particles on the grid, some cells hold solid.
            assert!(vtk.arrays["porosity"].iter().any(|e| *e < 1.0));
        }
    }
    // The ParaView file series lists every gas file at its time.
    for stem in ["gas", "particles"] {
        let series: serde_json::Value = serde_json::from_str(
            &fs::read_to_string(snapshots.join(format!("{stem}.vtk.series"))).unwrap(),
        )
        .unwrap();
        assert_eq!(series["file-series-version"], "1.0");
        let files = series["files"].as_array().unwrap();
        assert_eq!(files.len(), snapshot_steps().len());
        for (entry, step) in files.iter().zip(snapshot_steps()) {
            assert_eq!(entry["name"], format!("{stem}_{step:010}.vtk"));
            let t = entry["time"].as_f64().unwrap();
            assert!((t - step as f64 * DT).abs() < 1e-18, "{stem}: {t}");
        }
    }
    no_temporary_files(&snapshots);
}

#[test]
fn charge_maps_are_written_beside_every_snapshot_and_integrate_to_the_particle_charge() {
    let tmp = common::temp_dir();
    let run_dir = run_case(tmp.path(), true);
    let maps = run_dir.join("maps");
    let index = read_csv(&maps.join("index.csv"));
    assert_eq!(index.len(), snapshot_steps().len());
    let n = triboflow::output::CHARGE_MAP_CELLS;
    let area = (WIDTH / n as f64) * (HEIGHT / n as f64);
    let mut charged = false;
    for (entry, step) in index.iter().zip(snapshot_steps()) {
        assert_eq!(entry["step"], step.to_string());
        assert!((num(entry, "time") - step as f64 * DT).abs() < 1e-18);
        let file = format!("charge_density_{step:010}.csv");
        assert_eq!(entry["file"], file);
        let map = read_csv(&maps.join(&file));
        assert_eq!(
            map.len(),
            n * n,
            "{file}: one row per cell of the 20 x 20 grid"
        );
        // The particles of the snapshot of the same step.
        let particles = read_csv(
            &run_dir
                .join("snapshots")
                .join(format!("particles_{step:010}.csv")),
        );
        let charges: Vec<f64> = particles.iter().map(|p| num(p, "charge")).collect();
        let total: f64 = charges.iter().sum();
        let positive: f64 = charges.iter().filter(|q| **q > 0.0).sum();
        let negative: f64 = charges.iter().filter(|q| **q < 0.0).sum();
        let magnitude = positive - negative;
        eprintln!("step {step}: positive {positive:e} C, negative {negative:e} C, net {total:e} C");
        let sum = |column: &str| map.iter().map(|c| num(c, column) * area).sum::<f64>();
        // Round-off only: each cell is a sum of particle charges divided by the cell area and
        // multiplied back here (two roundings of at most 1.1e-16 relative per cell), and the
        // 400 cells and 60 particles are summed in different orders, each addition off by at
        // most 1.1e-16 of the running sum of |q|: the difference is bounded by about
        // (2 + 400 + 60) x 1.1e-16 x sum |q| = 5e-14 sum |q|; 1e-13 sum |q| is allowed.
        let tolerance = 1e-13 * magnitude;
        for (name, map_value, particle_value) in [
            ("net", sum("net"), total),
            ("positive", sum("positive"), positive),
            ("negative", sum("negative"), negative),
        ] {
            assert!(
                (map_value - particle_value).abs() <= tolerance,
                "{file}: {name} charge of the map {map_value:e} C, of the particles {particle_value:e} C"
            );
        }
        // Every cell: net = positive + negative.
        for c in &map {
            let (p, q, net) = (num(c, "positive"), num(c, "negative"), num(c, "net"));
            assert!(p >= 0.0 && q <= 0.0 && (net - (p + q)).abs() <= 1e-15 * (p - q));
        }
        charged |= positive > 0.0 && negative < 0.0;
    }
    // The comparison is not vacuous: the bed has charged both ways by the last snapshots.
    assert!(charged, "no particle charged during the run");
    no_temporary_files(&maps);
}

#[test]
fn report_draws_the_charge_maps_of_a_run() {
    let tmp = common::temp_dir();
    let run_dir = run_case(tmp.path(), true);
    let out = tmp.path().join("report");
    let summary = triboflow::report::write_report(
        &[run_dir],
        &out,
        &triboflow::report::ReportOptions {
            times: Some(vec![2e-4, 4e-4]),
            ..Default::default()
        },
    )
    .unwrap();
    for t in ["0.0002s", "0.0004s"] {
        let png = out.join(format!("snapshot_test_charge_density_{t}.png"));
        assert!(summary.files.contains(&png), "{} not drawn", png.display());
        let bytes = fs::read(&png).unwrap();
        assert!(bytes.starts_with(b"\x89PNG"));
    }
    assert!(
        !summary
            .notes
            .iter()
            .any(|n| n.contains("no charge-density maps")),
        "{:?}",
        summary.notes
    );
}

#[test]
fn a_run_without_charging_writes_gas_snapshots_and_no_charge_maps() {
    let tmp = common::temp_dir();
    let run_dir = run_case(tmp.path(), false);
    assert!(!run_dir.join("maps").exists());
    for step in snapshot_steps() {
        assert!(
            run_dir
                .join("snapshots")
                .join(format!("gas_{step:010}.vtk"))
                .exists()
        );
    }
}
