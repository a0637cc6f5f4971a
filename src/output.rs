//! Files of a run directory. Every file is written atomically: to `NAME.tmp`, then renamed, so a
//! crash never leaves a half-written file behind.
//!
//! - `scenario.ron`: the resolved scenario (after `--set` and `--until`);
//! - `timeseries.csv`: one row per diagnostics sample, SI units (columns in README.md);
//! - `snapshots/particles_<STEP>.vtk` (ParaView) and `.csv`, `snapshots/index.csv` (`step,time,file`),
//!   `snapshots/particles.vtk.series` (ParaView file series with the times);
//! - with the gas: `snapshots/gas_<STEP>.vtk` beside each particle snapshot and
//!   `snapshots/gas.vtk.series` (written by the `gas` plug-in, [`crate::plugins::gas`]);
//! - with charging: `maps/charge_density_<STEP>.csv` and `maps/index.csv` ([`write_charge_maps`]);
//! - `final_state.csv`: the particles at the end, readable by `particles: Csv(path: ...)`;
//! - `checkpoint.bin`: the whole state, for `triboflow resume`.

pub use crate::files::write_atomic;
use crate::hooks::TimeSeries;
use crate::table::{Quote, Table, csv_text};
use anyhow::{Context, Result, bail};
use glam::DVec3;
use std::fmt::Write as _;
use std::path::Path;
use triboflow_systems::state::{Particles, SpeciesTable};

/// The time series as CSV text (header, then rows; shortest round-trip number format).
pub fn timeseries_csv(ts: &TimeSeries) -> String {
    csv_text(
        &ts.header,
        ts.rows
            .iter()
            .map(|row| row.iter().map(|v| format!("{v:e}"))),
        Quote::Needed,
    )
}

/// Header of particle CSV files.
pub const PARTICLE_CSV_HEADER: &str = "id,x,y,z,radius,species,vx,vy,vz,wx,wy,wz,charge";

/// The particles as CSV (`PARTICLE_CSV_HEADER`), numbers exact (round-trip).
pub fn particles_csv(p: &Particles, species: &SpeciesTable) -> String {
    let header: Vec<&str> = PARTICLE_CSV_HEADER.split(',').collect();
    csv_text(
        &header,
        (0..p.len()).map(|i| {
            let (x, v, w) = (p.position[i], p.velocity[i], p.angular_velocity[i]);
            let numbers = [x.x, x.y, x.z, p.radius[i]]
                .into_iter()
                .map(|a| format!("{a:e}"));
            [p.id[i].to_string()]
                .into_iter()
                .chain(numbers)
                .chain([species.species[p.species[i] as usize].name.clone()])
                .chain(
                    [v.x, v.y, v.z, w.x, w.y, w.z, p.charge[i]]
                        .into_iter()
                        .map(|a| format!("{a:e}")),
                )
        }),
        Quote::Needed,
    )
}

/// Reads particles from CSV: `id,x,y,z,radius` required (metres), then optional `species`
/// (name), `vx,vy,vz`, `wx,wy,wz`, `charge`. Rows without species take `default_species` (or the
/// first species). Errors name the line.
pub fn read_particles_csv(
    path: &Path,
    species: &SpeciesTable,
    default_species: Option<&str>,
) -> Result<Particles> {
    Ok(read_particles_csv_lines(path, species, default_species)?.0)
}

/// Reads a text file for a reader that names its lines: refuses with a clear message a file
/// that is not UTF-8 (naming the line and the byte) or that starts with a UTF-8 byte-order mark.
pub fn read_text(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    text_of(&bytes).map_err(|e| anyhow::anyhow!("{}:{e}", path.display()))
}

/// `bytes` as UTF-8 text without a byte-order mark; the error is `LINE: message`.
pub fn text_of(bytes: &[u8]) -> std::result::Result<String, String> {
    if bytes.starts_with(&[0xEF, 0xBB, 0xBF]) {
        return Err(
            "1: the file starts with a UTF-8 byte-order mark (bytes EF BB BF); save it as UTF-8 without one"
                .into(),
        );
    }
    String::from_utf8(bytes.to_vec()).map_err(|e| {
        let at = e.utf8_error().valid_up_to();
        let line = 1 + bytes[..at].iter().filter(|&&b| b == b'\n').count();
        format!(
            "{line}: not UTF-8 text (byte 0x{:02X} at offset {at}); save the file as UTF-8",
            bytes[at]
        )
    })
}

/// [`read_particles_csv`], also returning the file line (1-based) of every particle, in order.
/// Refuses a value that is not a finite number, an id that is not a non-negative integer, a
/// repeated id and a row with fewer columns than the header (a truncated file).
pub fn read_particles_csv_lines(
    path: &Path,
    species: &SpeciesTable,
    default_species: Option<&str>,
) -> Result<(Particles, Vec<usize>)> {
    let table = Table::parse(path, &read_text(path)?)?;
    let header = &table.header;
    let col = |name: &str| table.column(name);
    let need = |c: &str| {
        col(c).with_context(|| {
            format!(
                "{}:1: missing column `{c}` (need id,x,y,z,radius)",
                path.display()
            )
        })
    };
    let (id_c, x_c, y_c, z_c, r_c) = (
        need("id")?,
        need("x")?,
        need("y")?,
        need("z")?,
        need("radius")?,
    );
    let species_index = |name: &str| {
        species
            .species
            .iter()
            .position(|s| s.name == name)
            .map(|k| k as u16)
    };
    let default_kind = match default_species {
        Some(n) => species_index(n).with_context(|| format!("unknown species `{n}`"))?,
        None => 0,
    };
    let opt = |c: &str| col(c);
    let (sp_c, v_c, w_c, q_c) = (
        opt("species"),
        [opt("vx"), opt("vy"), opt("vz")],
        [opt("wx"), opt("wy"), opt("wz")],
        opt("charge"),
    );
    let mut p = Particles::default();
    let mut rows = Vec::new();
    let mut first_line_of_id = std::collections::HashMap::new();
    for (line, cells) in &table.rows {
        let line = *line;
        if cells.len() < header.len() {
            bail!(
                "{}:{line}: {} columns, the header has {} (a truncated file?)",
                path.display(),
                cells.len(),
                header.len()
            );
        }
        let num = |c: usize| -> Result<f64> {
            let cell = &cells[c];
            let value = cell.parse::<f64>().with_context(|| {
                format!(
                    "{}:{line}: `{cell}` is not a number (column `{}`)",
                    path.display(),
                    header[c]
                )
            })?;
            if !value.is_finite() {
                bail!(
                    "{}:{line}: `{cell}` in column `{}` is not finite (every value must be a finite number)",
                    path.display(),
                    header[c]
                );
            }
            Ok(value)
        };
        let vec3 = |cs: [Option<usize>; 3]| -> Result<DVec3> {
            Ok(match cs {
                [Some(a), Some(b), Some(c)] => DVec3::new(num(a)?, num(b)?, num(c)?),
                _ => DVec3::ZERO,
            })
        };
        let kind = match sp_c {
            Some(c) => {
                let name = &cells[c];
                species_index(name).with_context(|| {
                    format!("{}:{line}: unknown species `{name}`", path.display())
                })?
            }
            None => default_kind,
        };
        let id = cells[id_c].parse::<u64>().map_err(|_| {
            anyhow::anyhow!(
                "{}:{line}: id `{}` is not a non-negative integer",
                path.display(),
                &cells[id_c]
            )
        })?;
        if let Some(first) = first_line_of_id.insert(id, line) {
            bail!(
                "{}:{line}: id {id} is used again (first at line {first}); ids must be unique",
                path.display()
            );
        }
        let radius = num(r_c)?;
        if radius <= 0.0 {
            bail!("{}:{line}: radius must be > 0", path.display());
        }
        p.push(
            id,
            kind,
            &species.species[kind as usize],
            radius,
            DVec3::new(num(x_c)?, num(y_c)?, num(z_c)?),
        );
        let i = p.len() - 1;
        p.velocity[i] = vec3(v_c)?;
        p.angular_velocity[i] = vec3(w_c)?;
        if let Some(c) = q_c {
            p.charge[i] = num(c)?;
        }
        rows.push(line);
    }
    if p.is_empty() {
        bail!("{}: no particles", path.display());
    }
    Ok((p, rows))
}

/// The particles as a legacy ASCII VTK polydata file (points with radius, velocity, angular
/// velocity, charge and species as point data): ParaView opens it directly (Glyph filter with
/// scale by `radius` draws the spheres).
pub fn particles_vtk(p: &Particles, time: f64) -> String {
    let n = p.len();
    let mut s = String::with_capacity(n * 160);
    let _ = write!(
        s,
        "# vtk DataFile Version 3.0\ntriboflow particles t={time:e}\nASCII\nDATASET POLYDATA\nPOINTS {n} double\n"
    );
    for x in &p.position {
        let _ = writeln!(s, "{:e} {:e} {:e}", x.x, x.y, x.z);
    }
    let _ = writeln!(s, "VERTICES {n} {}", 2 * n);
    for i in 0..n {
        let _ = writeln!(s, "1 {i}");
    }
    let _ = writeln!(s, "POINT_DATA {n}");
    let scalar = |s: &mut String, name: &str, f: &dyn Fn(usize) -> f64| {
        let _ = write!(s, "SCALARS {name} double 1\nLOOKUP_TABLE default\n");
        for i in 0..n {
            let _ = writeln!(s, "{:e}", f(i));
        }
    };
    scalar(&mut s, "radius", &|i| p.radius[i]);
    scalar(&mut s, "charge", &|i| p.charge[i]);
    scalar(&mut s, "species", &|i| p.species[i] as f64);
    scalar(&mut s, "id", &|i| p.id[i] as f64);
    let vector = |s: &mut String, name: &str, v: &[DVec3]| {
        let _ = writeln!(s, "VECTORS {name} double");
        for x in v {
            let _ = writeln!(s, "{:e} {:e} {:e}", x.x, x.y, x.z);
        }
    };
    vector(&mut s, "velocity", &p.velocity);
    vector(&mut s, "angular_velocity", &p.angular_velocity);
    s
}

/// Cells of the charge density maps along x and y (docs/physics.md section 7).
pub const CHARGE_MAP_CELLS: usize = 20;

/// Charge density maps on a 20 x 20 grid over the column: per cell the positive charge, the
/// negative charge and the net charge of the particles whose centres lie in it, over the cell
/// area dx dy [C/m^2]. CSV `ix,iy,x_center,y_center,positive,negative,net`.
pub fn charge_maps_csv(p: &Particles, column: &triboflow_systems::state::Column) -> String {
    let n = CHARGE_MAP_CELLS;
    let (dx, dy) = (column.width / n as f64, column.height / n as f64);
    let mut cells = vec![[0.0f64; 2]; n * n];
    for i in 0..p.len() {
        let x = p.position[i];
        let (ix, iy) = ((x.x / dx).floor(), (x.y / dy).floor());
        if ix < 0.0 || iy < 0.0 || ix >= n as f64 || iy >= n as f64 {
            continue;
        }
        let c = &mut cells[iy as usize * n + ix as usize];
        let q = p.charge[i];
        c[if q > 0.0 { 0 } else { 1 }] += q;
    }
    let area = dx * dy;
    csv_text(
        &[
            "ix", "iy", "x_center", "y_center", "positive", "negative", "net",
        ],
        (0..n * n).map(|k| {
            let (ix, iy) = (k % n, k / n);
            let [pos, neg] = cells[k];
            [ix.to_string(), iy.to_string()].into_iter().chain(
                [
                    (ix as f64 + 0.5) * dx,
                    (iy as f64 + 0.5) * dy,
                    pos / area,
                    neg / area,
                    (pos + neg) / area,
                ]
                .into_iter()
                .map(|a| format!("{a:e}")),
            )
        }),
        Quote::Needed,
    )
}

/// Snapshot writer of the charge density maps: `maps/charge_density_<STEP>.csv` and
/// `maps/index.csv` (`step,time,file`).
pub fn write_charge_maps(world: &bevy_ecs::world::World, run_dir: &Path, step: u64) -> Result<()> {
    let dir = run_dir.join("maps");
    std::fs::create_dir_all(&dir)?;
    let p = world.resource::<Particles>();
    let column = world.resource::<triboflow_systems::state::Column>();
    write_atomic(
        &dir.join(format!("charge_density_{step:010}.csv")),
        charge_maps_csv(p, column).as_bytes(),
    )?;
    write_step_index(
        &dir,
        "charge_density_",
        world.resource::<triboflow_systems::state::Clock>().dt,
    )
}

/// The steps of the files `<prefix><STEP><suffix>` in `dir`, sorted.
fn steps_of(dir: &Path, prefix: &str, suffix: &str) -> Result<Vec<u64>> {
    let mut steps: Vec<u64> = std::fs::read_dir(dir)
        .with_context(|| format!("listing {}", dir.display()))?
        .filter_map(|e| {
            e.ok()?
                .file_name()
                .to_str()?
                .strip_prefix(prefix)?
                .strip_suffix(suffix)?
                .parse()
                .ok()
        })
        .collect();
    steps.sort_unstable();
    Ok(steps)
}

/// Writes `dir/index.csv` (`step,time,file`) listing the files `<prefix><STEP>.csv` of `dir`.
pub fn write_step_index(dir: &Path, prefix: &str, dt: f64) -> Result<()> {
    let index = csv_text(
        &["step", "time", "file"],
        steps_of(dir, prefix, ".csv")?.into_iter().map(|s| {
            [
                s.to_string(),
                format!("{:e}", s as f64 * dt),
                format!("{prefix}{s:010}.csv"),
            ]
        }),
        Quote::Needed,
    );
    write_atomic(&dir.join("index.csv"), index.as_bytes())
}

/// Writes the ParaView file-series file `dir/<stem>.vtk.series` (JSON, `file-series-version`
/// 1.0) listing the files `<stem>_<STEP>.vtk` of `dir` with their times \[s\]: opening it in
/// ParaView loads the files as one time series at the simulated times.
pub fn write_vtk_series(dir: &Path, stem: &str, dt: f64) -> Result<()> {
    #[derive(serde::Serialize)]
    struct Series {
        #[serde(rename = "file-series-version")]
        version: &'static str,
        files: Vec<File>,
    }
    #[derive(serde::Serialize)]
    struct File {
        name: String,
        time: f64,
    }
    let prefix = format!("{stem}_");
    let series = Series {
        version: "1.0",
        files: steps_of(dir, &prefix, ".vtk")?
            .into_iter()
            .map(|s| File {
                name: format!("{prefix}{s:010}.vtk"),
                time: s as f64 * dt,
            })
            .collect(),
    };
    let mut text = serde_json::to_string_pretty(&series)?;
    text.push('\n');
    write_atomic(&dir.join(format!("{stem}.vtk.series")), text.as_bytes())
}
