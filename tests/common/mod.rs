//! Shared helpers of the integration tests: scenarios built from text and particle rows.
#![allow(dead_code)]

use std::path::PathBuf;
use std::sync::Arc;
use triboflow::scenario::Scenario;
use triboflow::{Registry, Simulation};

/// Material block used by the tests: particles as in the reference study, walls of the same
/// elastic properties unless a test says otherwise.
pub const MATERIALS: &str = r#"[
    (name: "particle", youngs_modulus: 8.9e9, poisson_ratio: 0.3, density: 1500, friction: 0.3, work_function: 5.9),
    (name: "wall", youngs_modulus: 8.9e9, poisson_ratio: 0.3, density: 1500, friction: 0.3, work_function: 3.5),
]"#;

/// A scenario over explicit particles (`rows` in the particle CSV format, header included).
pub struct Case<'a> {
    pub dimension: &'a str,
    pub column: (f64, f64, f64),
    pub walls: &'a str,
    pub rows: &'a str,
    pub time_step: &'a str,
    pub duration: f64,
    pub systems: &'a str,
}

impl Default for Case<'_> {
    fn default() -> Self {
        Case {
            dimension: "Quasi2d",
            column: (4e-3, 4e-3, 1e-4),
            walls: "[]",
            rows: "",
            time_step: "RayleighFraction(0.3)",
            duration: 1e-3,
            systems: "[]",
        }
    }
}

/// The system entries of a small coupled chargeable bed (contacts with restitution 0.9,
/// charging, Coulomb and image forces every 10 steps, gas on a 3 x 15 grid at the superficial
/// velocity `inlet` [m/s]), without diagnostics; `neighbour` is the `neighbour_grid` entry's
/// parameters.
pub fn coupled_chargeable_systems(neighbour: &str, inlet: f64) -> String {
    format!(
        r#"(name: "neighbour_grid", params: {neighbour}),
        (name: "hertz_mindlin", params: (restitution: Some(0.9))),
        (name: "condenser_charging"),
        (name: "coulomb_cutoff", every: 10),
        (name: "image_force", every: 10),
        (name: "porosity"),
        (name: "di_felice_drag"),
        (name: "gas", params: (cells: (3, 15, 1), inlet_velocity: {inlet:e})),
        (name: "gravity"),
        (name: "integration"),"#
    )
}

/// A temporary directory that lives as long as the value.
pub fn temp_dir() -> tempfile::TempDir {
    tempfile::tempdir().expect("temp dir")
}

impl Case<'_> {
    /// The scenario text; the particle rows are written to `dir/particles.csv`.
    pub fn text(&self, dir: &std::path::Path) -> String {
        std::fs::write(dir.join("particles.csv"), self.rows).unwrap();
        format!(
            r#"Scenario(
    version: 1, name: "test", dimension: {dim},
    column: (width: {w:e}, height: {h:e}, depth: {d:e}),
    materials: {MATERIALS},
    species: [(name: "a", material: "particle", radius: 5e-5)],
    walls: {walls},
    particles: Csv(path: "particles.csv"),
    time_step: {ts},
    duration: {dur:e},
    systems: {systems},
)"#,
            dim = self.dimension,
            w = self.column.0,
            h = self.column.1,
            d = self.column.2,
            walls = self.walls,
            ts = self.time_step,
            dur = self.duration,
            systems = self.systems,
        )
    }

    /// Builds the simulation (its CSV lives in `dir`).
    pub fn build(&self, dir: &std::path::Path) -> Simulation {
        build(&self.text(dir), dir.to_path_buf())
    }
}

/// Parses scenario text (relative paths against `base`) and builds the simulation.
pub fn build(text: &str, base: PathBuf) -> Simulation {
    let registry = Registry::builtin();
    build_with(text, base, &registry)
}

pub fn build_with(text: &str, base: PathBuf, registry: &Arc<Registry>) -> Simulation {
    let loaded =
        Scenario::parse(text, "test.ron", base, registry).unwrap_or_else(|e| panic!("{e}"));
    Simulation::new(&loaded).unwrap_or_else(|e| panic!("{e:#}"))
}

/// A CSV particle row: id, position, velocity (radius 50 um, species a).
pub fn row(id: u64, x: [f64; 3], v: [f64; 3]) -> String {
    format!(
        "{id},{:e},{:e},{:e},5e-5,a,{:e},{:e},{:e},0,0,0,0\n",
        x[0], x[1], x[2], v[0], v[1], v[2]
    )
}

pub const HEADER: &str = "id,x,y,z,radius,species,vx,vy,vz,wx,wy,wz,charge\n";

/// Materials and species of the reference study's chargeable bed: two species of radius 50 um
/// (5.9 V and 4.1 V, half each) and a 3.5 V steel column (`material: "steel"` for the walls).
pub const CHARGEABLE_SPECIES: &str = r#"materials: [
        (name: "particle_hi", youngs_modulus: 8.9e9, poisson_ratio: 0.3, density: 1500, friction: 0.3, work_function: 5.9),
        (name: "particle_lo", youngs_modulus: 8.9e9, poisson_ratio: 0.3, density: 1500, friction: 0.3, work_function: 4.1),
        (name: "steel", youngs_modulus: 210e9, poisson_ratio: 0.3, density: 7800, friction: 0.3, work_function: 3.5),
    ],
    species: [
        (name: "high_phi", material: "particle_hi", radius: 5e-5, share: 0.5),
        (name: "low_phi", material: "particle_lo", radius: 5e-5, share: 0.5),
    ],"#;
