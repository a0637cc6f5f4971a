//! Reading a run directory: `scenario.ron` (name and column size), `timeseries.csv`,
//! particle snapshots and charge-density maps, with their `index.csv` times.
//!
//! Absent files are `None` / empty; a present but malformed file is an error naming the file
//! and, for a bad cell, its line.

use crate::table::Table;
use anyhow::{Context, Result, bail};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Reads a CSV file of a run directory; `Ok(None)` if it does not exist. An empty file, or a
/// row with a different number of fields than the header, is an error.
pub(super) fn read_csv(path: &Path) -> Result<Option<Table>> {
    let table = Table::read(path)?;
    if let Some(t) = &table {
        if t.header.is_empty() {
            bail!("{}: empty file, expected a header row", path.display());
        }
        t.require_rectangular()?;
    }
    Ok(table)
}

/// What `scenario.ron` tells the report: the scenario name, the column, its walls and gas.
pub(super) struct Scenario {
    pub name: Option<String>,
    /// Column width (x) and height (y) \[m\].
    pub column: Option<(f64, f64)>,
    /// Column depth (z) \[m\] of a 3D run (`dimension: ThreeD`); None in quasi-2D.
    pub depth: Option<f64>,
    /// The walls: side (`Left`, `Right`, `Bottom`, `Top`, `Front`, `Back`) and whether it is a
    /// grounded conductor.
    pub walls: Vec<(String, bool)>,
    /// Superficial gas velocity at the inlet \[m/s\] (the `gas` system's `inlet_velocity`).
    pub inlet_velocity: Option<f64>,
    /// Gas cells along x and y (the `gas` system's `cells`).
    pub gas_cells: Option<(usize, usize)>,
    /// The run charges its particles (it lists `condenser_charging`).
    pub chargeable: bool,
}

/// Reads `scenario.ron` without a full RON parse (the report must read runs of plug-in
/// systems it does not know): the top-level `name`, `column: (width, height)`, the `side` and
/// `conductive` of every `walls` entry, and the first `inlet_velocity` and `cells` anywhere;
/// anything not found is `None` (or empty).
pub(super) fn read_scenario(run_dir: &Path) -> Scenario {
    let text = std::fs::read_to_string(run_dir.join("scenario.ron")).unwrap_or_default();
    let name = field(&text, "name").and_then(|v| {
        let rest = v.strip_prefix('"')?;
        Some(rest[..rest.find('"')?].to_string())
    });
    let column = field(&text, "column").and_then(|col| {
        let col = &col[col.find('(')?..];
        Some((
            number(field(col, "width")?)?,
            number(field(col, "height")?)?,
        ))
    });
    let walls = field(&text, "walls")
        .map(|w| {
            // Each entry's text after its `side`: `: Left, material: "steel", conductive: true), `.
            bracketed(w)
                .split("side")
                .skip(1)
                .filter_map(|entry| {
                    let side = identifier(entry.trim_start().strip_prefix(':')?.trim_start());
                    let conductive = values_anywhere(entry, "conductive")
                        .next()
                        .is_some_and(|v| v.starts_with("true"));
                    Some((side.to_string(), conductive))
                })
                .collect()
        })
        .unwrap_or_default();
    let depth =
        field(&text, "column").and_then(|col| number(field(&col[col.find('(')?..], "depth")?));
    let three_d = field(&text, "dimension").is_some_and(|d| d.starts_with("ThreeD"));
    let inlet_velocity = values_anywhere(&text, "inlet_velocity").find_map(number);
    let gas_cells = values_anywhere(&text, "cells").find_map(|v| {
        let inner = v.strip_prefix('(')?;
        let mut n = inner
            .split(',')
            .map(|c| c.trim().trim_end_matches(')').parse::<usize>());
        Some((n.next()?.ok()?, n.next()?.ok()?))
    });
    Scenario {
        name,
        column,
        depth: depth.filter(|_| three_d),
        walls,
        inlet_velocity,
        gas_cells,
        chargeable: text.contains("\"condenser_charging\""),
    }
}

/// `text` (starting at an opening bracket) up to its matching closing bracket.
fn bracketed(text: &str) -> &str {
    let mut depth = 0usize;
    for (i, b) in text.bytes().enumerate() {
        match b {
            b'(' | b'[' | b'{' => depth += 1,
            b')' | b']' | b'}' => {
                depth = depth.saturating_sub(1);
                if depth == 0 {
                    return &text[..=i];
                }
            }
            _ => {}
        }
    }
    text
}

/// The text after every `key:` in `text` at any depth (`key` a whole identifier).
fn values_anywhere<'a>(text: &'a str, key: &'a str) -> impl Iterator<Item = &'a str> + 'a {
    text.match_indices(key).filter_map(move |(i, _)| {
        let before_ok = i == 0 || !is_ident(text.as_bytes()[i - 1]);
        let rest = text[i + key.len()..].trim_start();
        rest.strip_prefix(':')
            .filter(|_| before_ok)
            .map(str::trim_start)
    })
}

/// The identifier at the start of `text`.
fn identifier(text: &str) -> &str {
    let end = text
        .bytes()
        .position(|b| !is_ident(b))
        .unwrap_or(text.len());
    &text[..end]
}

/// The text after `key:` where `key` is a field of the outermost `( ... )` of `text`
/// (nesting depth 1), skipping strings, `//` comments and `#![...]` attribute lines.
fn field<'a>(text: &'a str, key: &str) -> Option<&'a str> {
    let bytes = text.as_bytes();
    let mut depth = 0usize;
    let mut i = 0;
    while i < bytes.len() {
        match bytes[i] {
            b'"' => {
                i += 1;
                while i < bytes.len() && bytes[i] != b'"' {
                    i += if bytes[i] == b'\\' { 2 } else { 1 };
                }
            }
            _ if bytes[i..].starts_with(b"//") || bytes[i..].starts_with(b"#!") => {
                while i < bytes.len() && bytes[i] != b'\n' {
                    i += 1;
                }
            }
            b'(' | b'[' | b'{' => depth += 1,
            b')' | b']' | b'}' => {
                if depth == 1 {
                    return None;
                }
                depth = depth.saturating_sub(1);
            }
            _ if depth == 1
                && bytes[i..].starts_with(key.as_bytes())
                && (i == 0 || !is_ident(bytes[i - 1])) =>
            {
                let rest = text[i + key.len()..].trim_start();
                if let Some(value) = rest.strip_prefix(':') {
                    return Some(value.trim_start());
                }
            }
            _ => {}
        }
        i += 1;
    }
    None
}

fn is_ident(b: u8) -> bool {
    b.is_ascii_alphanumeric() || b == b'_'
}

/// The number at the start of `text` (up to the next `,`, `)` or whitespace).
fn number(text: &str) -> Option<f64> {
    let end = text
        .find(|c: char| c == ',' || c == ')' || c.is_whitespace())
        .unwrap_or(text.len());
    text[..end].parse().ok()
}

/// The time series of a run: each column of `timeseries.csv` by name.
pub(super) struct TimeSeries {
    pub columns: HashMap<String, Vec<f64>>,
}

impl TimeSeries {
    /// Reads `timeseries.csv`; `Ok(None)` if absent, an error naming file and line for a
    /// non-numeric cell.
    pub(super) fn read(path: &Path) -> Result<Option<TimeSeries>> {
        let Some(csv) = read_csv(path)? else {
            return Ok(None);
        };
        let mut columns = HashMap::new();
        for name in &csv.header {
            columns.insert(name.clone(), csv.required(name)?);
        }
        Ok(Some(TimeSeries { columns }))
    }

    /// (time, value) pairs of column `name`, without non-finite values; `None` if the run has
    /// no `time` or no `name` column.
    pub(super) fn points(&self, name: &str) -> Option<Vec<(f64, f64)>> {
        let time = self.columns.get("time")?;
        let values = self.columns.get(name)?;
        Some(
            time.iter()
                .zip(values)
                .filter(|(t, v)| t.is_finite() && v.is_finite())
                .map(|(&t, &v)| (t, v))
                .collect(),
        )
    }

    /// Mean and sample standard deviation of column `name` over the samples with
    /// `from <= t <= to` \[s\], non-finite values skipped; `None` if the run has no such column
    /// or no finite sample there (sd 0 for a single sample).
    pub(super) fn window(&self, name: &str, from: f64, to: f64) -> Option<(f64, f64)> {
        let values: Vec<f64> = self
            .points(name)?
            .iter()
            .filter(|(t, _)| (from..=to).contains(t))
            .map(|&(_, v)| v)
            .collect();
        if values.is_empty() {
            return None;
        }
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let variance = if values.len() > 1 {
            values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)
        } else {
            0.0
        };
        Some((mean, variance.sqrt()))
    }

    /// The last value of column `name`, if the column exists and has rows.
    pub(super) fn last(&self, name: &str) -> Option<f64> {
        self.columns.get(name)?.last().copied()
    }
}

/// One output file of a sequence (`<prefix>_<STEP>.csv`), with its time from `index.csv`.
#[derive(Clone)]
pub(super) struct Frame {
    pub step: u64,
    /// \[s\]; `None` if `index.csv` is absent or does not list the step.
    pub time: Option<f64>,
    pub path: PathBuf,
}

/// The files `<dir>/<prefix>_<digits>.csv`, sorted by step; empty if `dir` does not exist.
pub(super) fn frames(dir: &Path, prefix: &str) -> Result<Vec<Frame>> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Ok(Vec::new());
    };
    let times: HashMap<u64, f64> = match read_csv(&dir.join("index.csv"))? {
        Some(index) => {
            let steps = index.required("step")?;
            let times = index.required("time")?;
            steps.into_iter().map(|s| s as u64).zip(times).collect()
        }
        None => HashMap::new(),
    };
    let mut frames = Vec::new();
    for entry in entries {
        let path = entry?.path();
        let Some(name) = path.file_name().and_then(|n| n.to_str()) else {
            continue;
        };
        let step = name
            .strip_prefix(prefix)
            .and_then(|s| s.strip_prefix('_'))
            .and_then(|s| s.strip_suffix(".csv"))
            .filter(|s| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit()))
            .and_then(|s| s.parse::<u64>().ok());
        if let Some(step) = step {
            frames.push(Frame {
                step,
                time: times.get(&step).copied(),
                path,
            });
        }
    }
    frames.sort_by_key(|f| f.step);
    Ok(frames)
}

/// The frames to draw: for each requested time the frame nearest to it; without requested
/// times, or if no frame has a known time, the middle and the last frame.
pub(super) fn pick(frames: &[Frame], times: Option<&[f64]>) -> Vec<Frame> {
    let timed: Vec<&Frame> = frames.iter().filter(|f| f.time.is_some()).collect();
    let mut chosen: Vec<Frame> = match times {
        Some(times) if !timed.is_empty() => times
            .iter()
            .filter_map(|&t| {
                timed
                    .iter()
                    .min_by(|a, b| {
                        let da = (a.time.unwrap_or(f64::NAN) - t).abs();
                        let db = (b.time.unwrap_or(f64::NAN) - t).abs();
                        da.total_cmp(&db)
                    })
                    .map(|f| (*f).clone())
            })
            .collect(),
        _ if frames.is_empty() => Vec::new(),
        _ => vec![
            frames[(frames.len() - 1) / 2].clone(),
            frames[frames.len() - 1].clone(),
        ],
    };
    chosen.sort_by_key(|f| f.step);
    chosen.dedup_by_key(|f| f.step);
    chosen
}

/// One particle of a snapshot: position and radius \[m\], charge \[C\].
#[derive(Clone)]
pub(super) struct Particle {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub radius: f64,
    pub charge: f64,
}

/// Reads a `particles_<STEP>.csv` snapshot; a missing `charge` column means neutral particles.
pub(super) fn read_particles(path: &Path) -> Result<Vec<Particle>> {
    let csv = read_csv(path)?.with_context(|| format!("{} disappeared", path.display()))?;
    let x = csv.required("x")?;
    let y = csv.required("y")?;
    let z = csv.numeric("z")?.unwrap_or_else(|| vec![0.0; x.len()]);
    let radius = csv.required("radius")?;
    let charge = csv.numeric("charge")?.unwrap_or_else(|| vec![0.0; x.len()]);
    Ok((0..x.len())
        .map(|i| Particle {
            x: x[i],
            y: y[i],
            z: z[i],
            radius: radius[i],
            charge: charge[i],
        })
        .collect())
}

/// A surface charge density map [C/m^2] on a regular grid of cells.
pub(super) struct ChargeMap {
    /// Cell size \[m\] along x and y.
    pub cell: (f64, f64),
    /// Cell centres \[m\].
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    pub positive: Vec<f64>,
    pub negative: Vec<f64>,
    pub net: Vec<f64>,
}

/// Reads a `charge_density_<STEP>.csv` map. The cell size is the spacing of the cell centres
/// along each axis, or the column size divided by the number of cells when there is one cell.
pub(super) fn read_map(path: &Path, column: Option<(f64, f64)>) -> Result<ChargeMap> {
    let csv = read_csv(path)?.with_context(|| format!("{} disappeared", path.display()))?;
    let ix = csv.required("ix")?;
    let iy = csv.required("iy")?;
    let x = csv.required("x_center")?;
    let y = csv.required("y_center")?;
    if x.is_empty() {
        bail!("{}: no cells", path.display());
    }
    let spacing = |index: &[f64], centre: &[f64], extent: Option<f64>| {
        let (lo, hi) = min_max(index);
        let (clo, chi) = min_max(centre);
        if hi > lo {
            (chi - clo) / (hi - lo)
        } else {
            extent.map_or(1e-3, |e| e / (hi + 1.0))
        }
    };
    Ok(ChargeMap {
        cell: (
            spacing(&ix, &x, column.map(|c| c.0)),
            spacing(&iy, &y, column.map(|c| c.1)),
        ),
        positive: csv.required("positive")?,
        negative: csv.required("negative")?,
        net: csv.required("net")?,
        x,
        y,
    })
}

/// Minimum and maximum of the finite values (`(inf, -inf)` if there are none).
pub(super) fn min_max(values: &[f64]) -> (f64, f64) {
    values
        .iter()
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fields the report takes from a resolved `scenario.ron` (as `triboflow run` writes
    /// it), found at any depth, and their defaults when absent.
    #[test]
    fn read_scenario_finds_walls_gas_and_charging() {
        let dir = tempfile::tempdir().unwrap();
        let text = r#"Scenario(
    name: "case",
    column: ColumnSpec(width: 0.004, height: 0.032, depth: 0.0001),
    walls: [
        WallSpec(side: Left, material: "steel", conductive: true),
        WallSpec(side: Right, material: "steel", conductive: false),
        WallSpec(side: Bottom, material: "steel"),
    ],
    systems: [
        System(name: "condenser_charging", every: 1, params: CondenserCharging()),
        System(name: "gas", every: 1, params: Gas(cells: (10, 80, 1), inlet_velocity: 0.05)),
    ],
)"#;
        std::fs::write(dir.path().join("scenario.ron"), text).unwrap();
        let s = read_scenario(dir.path());
        assert_eq!(s.name.as_deref(), Some("case"));
        assert_eq!(s.column, Some((0.004, 0.032)));
        let walls: Vec<(&str, bool)> = s.walls.iter().map(|(n, c)| (n.as_str(), *c)).collect();
        assert_eq!(walls, [("Left", true), ("Right", false), ("Bottom", false)]);
        assert_eq!(s.inlet_velocity, Some(0.05));
        assert_eq!(s.gas_cells, Some((10, 80)));
        assert!(s.chargeable);
        assert_eq!(s.depth, None, "a quasi-2D run has no depth to slice");
        let three_d = text.replace("name: \"case\",", "name: \"case\",\n    dimension: ThreeD,");
        std::fs::write(dir.path().join("scenario.ron"), three_d).unwrap();
        assert_eq!(read_scenario(dir.path()).depth, Some(0.0001));

        let empty = tempfile::tempdir().unwrap();
        let s = read_scenario(empty.path());
        assert!(s.name.is_none() && s.walls.is_empty() && s.inlet_velocity.is_none());
        assert!(!s.chargeable && s.gas_cells.is_none());
    }
}
