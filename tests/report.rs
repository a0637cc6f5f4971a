//! `triboflow::report::write_report` on synthetic run directories.

use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};
use triboflow::report::{ReportOptions, write_report};

const WIDTH: f64 = 0.05;
const HEIGHT: f64 = 0.1;

/// Writes a run directory `root/dir` with scenario `name` (a gas at 50 mm/s on 10 x 20 cells,
/// left, right and bottom walls, the left one grounded, and charging if `charged`): 5
/// time-series rows (with charge columns if `charged`), two snapshots of 50 particles (half positive, half negative if
/// `charged`) and, if `charged`, two 20 x 20 charge-density maps; both with `index.csv`
/// (times 0.2 and 0.4 s) if `indexed`.
fn make_run(root: &Path, dir: &str, name: &str, charged: bool, indexed: bool) -> PathBuf {
    let run = root.join(dir);
    fs::create_dir_all(run.join("snapshots")).unwrap();
    fs::write(
        run.join("scenario.ron"),
        format!(
            "#![enable(implicit_some)]\n// resolved scenario\n(\n    species: [(name: \"glass\", density: 2500.0)],\n    \
             name: \"{name}\",\n    column: (\n        width: {WIDTH},\n        height: {HEIGHT},\n        \
             depth: 0.002,\n        dimension: Quasi2d(depth: 0.002),\n    ),\n    walls: [\n        \
             WallSpec(side: Left, material: \"steel\", conductive: true),\n        \
             WallSpec(side: Right, material: \"steel\"),\n        \
             WallSpec(side: Bottom, material: \"steel\", conductive: false),\n    ],\n    \
             systems: [{charging}(name: \"gas\", params: (cells: (10, 20, 1), inlet_velocity: 0.05))],\n)\n",
            charging = if charged { "(name: \"condenser_charging\"), " } else { "" },
        ),
    )
    .unwrap();

    let mut ts = String::from(
        "time,kinetic_energy,coordination_number,collisions,collision_rate,\
         granular_temperature,bed_height,pressure_drop",
    );
    if charged {
        ts.push_str(",positive_charge,negative_charge,net_charge,charge_to_ground");
    }
    ts.push('\n');
    for i in 0..5 {
        let f = i as f64;
        write!(
            ts,
            "{},{},{},{},{},{},{},{}",
            0.1 * f,
            1e-4 * f,
            0.5 + 0.75 * f,
            300 * i,
            3000.0 - 100.0 * f,
            0.05 / (1.0 + 0.75 * f),
            0.03 + 0.003 * f,
            650.0 + 50.0 * f,
        )
        .unwrap();
        if charged {
            write!(
                ts,
                ",{},{},{},{}",
                6.25e-10 * f,
                -5.625e-10 * f,
                6.25e-11 * f,
                1e-11 * f
            )
            .unwrap();
        }
        ts.push('\n');
    }
    fs::write(run.join("timeseries.csv"), ts).unwrap();

    let steps = [2000u64, 4000];
    for (k, step) in steps.iter().enumerate() {
        let mut csv = String::from("id,x,y,z,radius,species,vx,vy,vz,wx,wy,wz,charge\n");
        for i in 0..50 {
            let x = 0.004 + 0.0085 * (i % 6) as f64;
            let y = 0.004 + 0.008 * (i / 6) as f64 + 0.002 * k as f64;
            let q = if !charged {
                0.0
            } else if i % 2 == 0 {
                (i + 1) as f64 * 1e-12
            } else {
                -((i + 1) as f64) * 1e-12
            };
            writeln!(csv, "{i},{x},{y},0.001,0.0015,glass,0,0,0,0,0,0,{q}").unwrap();
        }
        fs::write(run.join(format!("snapshots/particles_{step:010}.csv")), csv).unwrap();
    }
    if charged {
        fs::create_dir_all(run.join("maps")).unwrap();
        for step in steps {
            let mut csv = String::from("ix,iy,x_center,y_center,positive,negative,net\n");
            for iy in 0..20 {
                for ix in 0..20 {
                    let (xc, yc) = (
                        (ix as f64 + 0.5) * WIDTH / 20.0,
                        (iy as f64 + 0.5) * HEIGHT / 20.0,
                    );
                    let pos = 1e-6 * (ix as f64 / 19.0);
                    let neg = -1e-6 * (iy as f64 / 19.0);
                    writeln!(csv, "{ix},{iy},{xc},{yc},{pos},{neg},{}", pos + neg).unwrap();
                }
            }
            fs::write(run.join(format!("maps/charge_density_{step:010}.csv")), csv).unwrap();
        }
    }
    if indexed {
        let index = |prefix: &str| {
            format!(
                "step,time,file\n2000,0.2,{prefix}_0000002000.csv\n4000,0.4,{prefix}_0000004000.csv\n"
            )
        };
        fs::write(run.join("snapshots/index.csv"), index("particles")).unwrap();
        if charged {
            fs::write(run.join("maps/index.csv"), index("charge_density")).unwrap();
        }
    }
    run
}

/// Asserts that `path` is a well-formed 1000 x 700 PNG (see [`assert_png_sized`]).
fn assert_png(path: &Path) {
    assert_png_sized(path, (1000, 700));
}

/// Width and height of the PNG `path` from its IHDR chunk (signature and chunk checked).
fn png_size(path: &Path) -> (u32, u32) {
    let bytes = fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{}", path.display());
    assert_eq!(&bytes[12..16], b"IHDR");
    (be(&bytes[16..20]), be(&bytes[20..24]))
}

/// The big-endian u32 at the start of `b` (PNG lengths, sizes and CRCs).
fn be(b: &[u8]) -> u32 {
    u32::from_be_bytes([b[0], b[1], b[2], b[3]])
}

/// Asserts that `path` is a well-formed PNG of `size` pixels: signature, IHDR size, and a
/// chain of chunks with valid CRCs ending in IEND.
fn assert_png_sized(path: &Path, size: (u32, u32)) {
    assert_eq!(png_size(path), size, "{}", path.display());
    let bytes = fs::read(path).unwrap();
    let mut pos = 8;
    loop {
        let len = be(&bytes[pos..]) as usize;
        let chunk = &bytes[pos + 4..pos + 8 + len];
        assert_eq!(
            crc32(chunk),
            be(&bytes[pos + 8 + len..]),
            "{}",
            path.display()
        );
        pos += 12 + len;
        if &chunk[..4] == b"IEND" {
            break;
        }
    }
    assert_eq!(pos, bytes.len());
}

fn crc32(data: &[u8]) -> u32 {
    let mut crc = 0xffff_ffffu32;
    for &b in data {
        crc ^= b as u32;
        for _ in 0..8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0xedb8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

const TIME_SERIES: [&str; 5] = [
    "coordination_number.png",
    "collision_rate.png",
    "granular_temperature.png",
    "pressure_drop.png",
    "bed_height.png",
];

#[test]
fn charged_and_neutral_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let runs = vec![
        make_run(tmp.path(), "a", "tribo", true, true),
        make_run(tmp.path(), "b", "neutral", false, true),
    ];
    let out = tmp.path().join("report");
    let summary = write_report(&runs, &out, &ReportOptions::default()).unwrap();

    let mut expected: Vec<String> = TIME_SERIES.iter().map(|s| s.to_string()).collect();
    expected.push("charge.png".into());
    for t in ["0.2s", "0.4s"] {
        expected.push(format!("tribo_charge_density_{t}.png"));
        expected.push(format!("tribo_bed_{t}.png"));
        expected.push(format!("neutral_bed_{t}.png"));
    }
    for file in &expected {
        assert!(summary.files.contains(&out.join(file)), "{file} not listed");
        assert_png(&out.join(file));
    }
    // The set-up sketch, the bed at t = 0 (the nearest snapshot, 0.2 s) and the two runs side
    // by side (2 rows of 2 instants, panels 380 px wide).
    assert_png_sized(&out.join("setup.png"), (900, 1400));
    assert_png(&out.join("initial_bed.png"));
    let (width, _) = png_size(&out.join("side_by_side_50mm_s.png"));
    assert_eq!(width, 2 * 380);
    for file in ["setup.png", "initial_bed.png", "side_by_side_50mm_s.png"] {
        expected.push(file.into());
    }
    assert_eq!(summary.files.len(), expected.len() + 1);
    assert!(!out.join("neutral_charge_density_0.4s.png").exists());
    let leftovers: Vec<_> = fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .filter(|n| n.contains(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");

    let md = fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(md.contains(
        "| run | time [s] | positive charge [C] | negative charge [C] | net charge [C] | \
         charge to ground [C] | coordination number [-] | collisions [-] | \
         granular temperature [m²/s²] | pressure drop [Pa] | bed height [m] |"
    ));
    assert!(
        md.contains("| tribo | 0.4 | 2.5e-9 | -2.25e-9 | 2.5e-10 | 4e-11 | 3.5 | 1200 | 0.0125 | 850 | 0.042 |"),
        "{md}"
    );
    assert!(
        md.contains("| neutral | 0.4 | – | – | – | – | 3.5 | 1200 | 0.0125 | 850 | 0.042 |"),
        "{md}"
    );
    for file in &expected {
        assert!(md.contains(&format!("]({file})")), "{file} not embedded");
    }
    // Last second (all 5 samples, t = 0-0.4 s): pressure drop 650-850 Pa in steps of 50, mean
    // 750, sample standard deviation sqrt(2 (100^2 + 50^2) / 4) = 79.06; charge 0-2.5e-9 C.
    assert!(md.contains("| quantity | tribo | neutral |"), "{md}");
    assert!(
        md.contains("| pressure drop [Pa] | 750 ± 79.06 | 750 ± 79.06 |"),
        "{md}"
    );
    assert!(
        md.contains("| positive charge [C] | 1.25e-9 ± 9.882e-10 | – |"),
        "{md}"
    );
}

#[test]
fn neutral_run_has_no_charge_figures() {
    let tmp = tempfile::tempdir().unwrap();
    let runs = vec![make_run(tmp.path(), "n", "neutral", false, true)];
    let out = tmp.path().join("report");
    let summary = write_report(&runs, &out, &ReportOptions::default()).unwrap();
    assert!(!out.join("charge.png").exists());
    assert!(
        summary
            .files
            .iter()
            .all(|f| !f.to_string_lossy().contains("charge"))
    );
    for file in TIME_SERIES {
        assert_png(&out.join(file));
    }
    assert_png(&out.join("neutral_bed_0.4s.png"));
}

#[test]
fn requested_times_pick_nearest_frames() {
    let tmp = tempfile::tempdir().unwrap();
    let runs = vec![make_run(tmp.path(), "a", "tribo", true, true)];
    let out = tmp.path().join("report");
    let opts = ReportOptions {
        times: Some(vec![0.0, 0.21]),
        window: Some((0.15, 0.35)),
    };
    write_report(&runs, &out, &opts).unwrap();
    // The window 0.15-0.35 s holds the samples at 0.2 and 0.3 s: pressure drop 750 and 800 Pa,
    // mean 775, sample standard deviation 25 sqrt(2) = 35.36.
    let md = fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(
        md.contains("## 0.15 s to 0.35 s: mean ± standard deviation"),
        "{md}"
    );
    assert!(md.contains("| pressure drop [Pa] | 775 ± 35.36 |"), "{md}");
    assert_png(&out.join("tribo_charge_density_0.2s.png"));
    assert_png(&out.join("tribo_bed_0.2s.png"));
    assert!(!out.join("tribo_bed_0.4s.png").exists());
}

#[test]
fn without_index_frames_are_named_by_step() {
    let tmp = tempfile::tempdir().unwrap();
    let runs = vec![make_run(tmp.path(), "a", "tribo", true, false)];
    let out = tmp.path().join("report");
    write_report(&runs, &out, &ReportOptions::default()).unwrap();
    for step in [2000, 4000] {
        assert_png(&out.join(format!("tribo_charge_density_step{step}.png")));
        assert_png(&out.join(format!("tribo_bed_step{step}.png")));
    }
}

/// A long run name widens the time-series figures by what its legend labels need, and leaves
/// them at 1000 px with short names (the tests above): the label "NAME: positive" of this
/// 43-character name has 53 characters, about 400 px at the legend's 15 px font (7-8 px per
/// character), beyond the 240 px of the narrowest legend, so the figure must be wider than
/// 1000 px, and no wider than the label could need at 15 px per character.
#[test]
fn long_run_names_widen_the_legend() {
    let tmp = tempfile::tempdir().unwrap();
    let name = "pei2016_column_soft_chargeable_50_long_name";
    let run = make_run(tmp.path(), "a", name, true, true);
    let out = tmp.path().join("report");
    write_report(&[run], &out, &ReportOptions::default()).unwrap();
    let (width, _) = png_size(&out.join("charge.png"));
    let label = format!("{name}: positive").len() as u32;
    assert!(
        width > 1000 && width <= 1000 + 15 * label,
        "charge.png is {width} px wide for a {label}-character label"
    );
    assert_png_sized(&out.join("charge.png"), (width, 700));
}

#[test]
fn run_without_scenario_is_named_by_directory() {
    let tmp = tempfile::tempdir().unwrap();
    let run = make_run(tmp.path(), "my run", "x", false, true);
    fs::remove_file(run.join("scenario.ron")).unwrap();
    let out = tmp.path().join("report");
    write_report(&[run], &out, &ReportOptions::default()).unwrap();
    assert_png(&out.join("my_run_bed_0.4s.png"));
    let md = fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(md.contains("| my run | 0.4 |"), "{md}");
}

#[test]
fn malformed_timeseries_names_file_and_line() {
    let tmp = tempfile::tempdir().unwrap();
    let run = make_run(tmp.path(), "a", "tribo", true, true);
    let path = run.join("timeseries.csv");
    let text = fs::read_to_string(&path).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    lines[3] = format!("abc{}", &lines[3][lines[3].find(',').unwrap()..]);
    fs::write(&path, lines.join("\n")).unwrap();
    let err = write_report(
        &[run],
        &tmp.path().join("report"),
        &ReportOptions::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("timeseries.csv:4:"), "{err}");
    assert!(err.contains("abc"), "{err}");
}

#[test]
fn missing_run_directory_is_an_error() {
    let tmp = tempfile::tempdir().unwrap();
    let err = write_report(
        &[tmp.path().join("nope")],
        &tmp.path().join("report"),
        &ReportOptions::default(),
    )
    .unwrap_err();
    assert!(err.to_string().contains("nope"), "{err}");
}
