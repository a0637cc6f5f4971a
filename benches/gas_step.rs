//! Criterion benchmarks of the gas phase on the reference neutral case (the anchors' bed
//! ../shared/bench/bed.csv, 2500 spheres, 10 x 80 gas cells, v_g = 25 mm/s, the settings of
//! scenarios/pei2016/neutral_25.ron: gas step every 67 DEM steps in 3 acoustic sub-steps):
//!
//! - `coupled_step`: one DEM step of the coupled case (gas systems included, amortised: the gas
//!   runs on one step in 67);
//! - `dem_only_step`: the same scenario without `porosity`, `di_felice_drag`, `gas`;
//! - `gas_step`: one gas step alone (porosity, drag coefficients, sub-steps, particle forces);
//! - `apply_held_forces`: what every DEM step adds (the held gas forces);
//! - `advance`: one acoustic sub-step of the gas alone (serial; three per gas step here);
//! - `wave_factor`: the acoustic bound of the porosity field (serial; once per gas step).
//!
//! Gas share of a coupled step = 1 - `dem_only_step` / `coupled_step`
//! (~ (`gas_step`/67 + `apply_held_forces`) / `coupled_step`).
//!
//! `cargo bench --bench gas_step` (needs `[[bench]] name = "gas_step" harness = false`).

use criterion::{Criterion, criterion_group, criterion_main};
use std::path::Path;
use triboflow::scenario::Scenario;
use triboflow::systems::gas::{
    DiFeliceParams, GasField, GasParams, GasParticleForces, PorosityParams, advance,
    coupled_gas_step, solver::wave_factor, update_porosity,
};
use triboflow::systems::state::{Gravity, Particles};
use triboflow::{Registry, Simulation};

fn scenario(with_gas: bool) -> String {
    let gas = if with_gas {
        r#"(name: "porosity"), (name: "di_felice_drag"),
           (name: "gas", params: (cells: (10, 80, 1), inlet_velocity: 0.025, cfl: 0.8, substeps: 3)),"#
    } else {
        ""
    };
    format!(
        r#"Scenario(
    version: 1, name: "gas_bench", dimension: Quasi2d,
    column: (width: 4e-3, height: 32e-3, depth: 1e-4),
    materials: [
        (name: "particle", youngs_modulus: 8.9e9, poisson_ratio: 0.3, density: 1500, friction: 0.3),
        (name: "steel", youngs_modulus: 210e9, poisson_ratio: 0.3, density: 7800, friction: 0.3),
    ],
    species: [(name: "a", material: "particle", radius: 5e-5)],
    walls: [(side: Left, material: "steel"), (side: Right, material: "steel"), (side: Bottom, material: "steel")],
    particles: Csv(path: "../../../shared/bench/bed.csv"),
    time_step: Fixed(3.4e-8),
    duration: 1.0,
    systems: [(name: "neighbour_grid"), (name: "hertz_mindlin"), {gas} (name: "gravity"), (name: "integration")],
)"#
    )
}

fn build(with_gas: bool) -> Option<Simulation> {
    let base = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/bench");
    let loaded = Scenario::parse(
        &scenario(with_gas),
        "gas_bench.ron",
        base,
        &Registry::builtin(),
    )
    .ok()?;
    Simulation::new(&loaded).ok()
}

fn gas_step(c: &mut Criterion) {
    let (Some(mut coupled), Some(mut dem)) = (build(true), build(false)) else {
        eprintln!("../shared/bench/bed.csv not found: skipping the gas benchmarks");
        return;
    };
    let mut group = c.benchmark_group("gas");
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        // Warm up past the first gas step (initialisation) and into the flow.
        pool.install(|| {
            for _ in 0..200 {
                coupled.step();
            }
        });
        group.bench_function(format!("coupled_step/{threads}_threads"), |b| {
            pool.install(|| b.iter(|| coupled.step()))
        });
        group.bench_function(format!("dem_only_step/{threads}_threads"), |b| {
            pool.install(|| b.iter(|| dem.step()))
        });
        let p: Particles = coupled.world.resource::<Particles>().clone();
        let mut field = coupled.world.resource::<GasField>().clone();
        let params = coupled.world.resource::<GasParams>().clone();
        let porosity = *coupled.world.resource::<PorosityParams>();
        let drag = *coupled.world.resource::<DiFeliceParams>();
        let mut forces = coupled.world.resource::<GasParticleForces>().clone();
        let g = coupled.world.resource::<Gravity>().0;
        group.bench_function(format!("gas_step/{threads}_threads"), |b| {
            pool.install(|| {
                b.iter(|| {
                    update_porosity(&mut field, &p, &porosity);
                    coupled_gas_step(&mut field, &params, g, 0.0, &p, Some((&drag, &mut forces)));
                })
            })
        });
        let mut pa = p.clone();
        group.bench_function(format!("apply_held_forces/{threads}_threads"), |b| {
            b.iter(|| {
                for (f, g) in pa.force.iter_mut().zip(&forces.total) {
                    *f += *g;
                }
            })
        });
    }
    let mut field = coupled.world.resource::<GasField>().clone();
    let params = coupled.world.resource::<GasParams>().clone();
    let g = coupled.world.resource::<Gravity>().0;
    let dt = field.dt / field.substeps_used as f64;
    group.bench_function("advance", |b| {
        b.iter(|| advance(&mut field, params.side_walls, g, params.inlet_velocity, dt))
    });
    group.bench_function("wave_factor", |b| b.iter(|| wave_factor(&field)));
    group.finish();
}

criterion_group!(benches, gas_step);
criterion_main!(benches);
