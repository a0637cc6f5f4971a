//! Shared helpers of the plug-in crate's tests: quasi-2D scenarios over explicit particles, run
//! with this crate's registry.
#![allow(dead_code)]

use std::path::Path;
use std::sync::Arc;
use triboflow::scenario::Scenario;
use triboflow::{Registry, Simulation};

/// The built-in systems and this crate's.
pub fn registry() -> Arc<Registry> {
    Arc::new(triboflow_example_plugins::registry())
}

/// Two materials of the reference study's particles (5.9 V and 4.1 V) and a species of each.
pub const MATERIALS: &str = r#"materials: [
        (name: "hi", youngs_modulus: 8.9e9, poisson_ratio: 0.3, density: 1500, friction: 0.3, work_function: 5.9),
        (name: "lo", youngs_modulus: 8.9e9, poisson_ratio: 0.3, density: 1500, friction: 0.3, work_function: 4.1),
    ],
    species: [(name: "a", material: "hi", radius: 5e-5, share: 0.5), (name: "b", material: "lo", radius: 5e-5, share: 0.5)],"#;

/// Builds a quasi-2D simulation of `rows` (particle CSV rows) in a `width` x `height` column
/// with the given walls, time step and systems; `integrator` is the name of the integration
/// entry.
pub fn build(
    dir: &Path,
    rows: &str,
    column: (f64, f64),
    walls: &str,
    time_step: &str,
    systems: &str,
    integrator: &str,
) -> Simulation {
    std::fs::write(
        dir.join("particles.csv"),
        format!("id,x,y,z,radius,species,vx,vy,vz,wx,wy,wz,charge\n{rows}"),
    )
    .unwrap();
    let text = format!(
        r#"Scenario(version: 1, name: "contract", dimension: Quasi2d,
    column: (width: {:e}, height: {:e}, depth: 1e-4),
    {MATERIALS}
    walls: {walls},
    particles: Csv(path: "particles.csv"),
    time_step: {time_step},
    duration: 1.0,
    systems: [{systems} (name: "{integrator}")],
)"#,
        column.0, column.1
    );
    let loaded = Scenario::parse(&text, "contract.ron", dir.to_path_buf(), &registry())
        .unwrap_or_else(|e| panic!("{e}"));
    Simulation::new(&loaded).unwrap_or_else(|e| panic!("{e:#}"))
}

/// `s` after `steps` more steps.
pub fn run_steps(mut s: Simulation, steps: usize) -> Simulation {
    for _ in 0..steps {
        s.step();
    }
    s
}

/// The index of the particle of id `id`.
pub fn by_id(s: &Simulation, id: u64) -> usize {
    s.particles().id.iter().position(|&i| i == id).unwrap()
}
