//! Criterion benchmarks of the electrostatics on the anchors' reference bed
//! (../shared/bench/bed.csv, 2500 spheres; scenarios/bench/contacts_coulomb.ron: charges
//! +-1e-12 C by id parity, r_c = 500 um, as ../shared/bench/lammps/in.coulomb), on 1 and 2 threads:
//!
//! - `coulomb_update`: one recomputation of the Coulomb forces (gather, pair loop, reduction),
//!   the hot spot (about 40 pairs per particle within r_c);
//! - `contacts_coulomb_step`: a whole DEM step of the benchmark scenario (neighbour list,
//!   Hertz-Mindlin contacts, Coulomb with k = 1, integration);
//! - `contacts_step`: the same step without Coulomb (scenarios/bench/contacts.ron), for the
//!   Coulomb share of the step.
//!
//! `cargo bench --bench electrostatics`. The whole-run figure beside LAMMPS is `bench/run`
//! (`triboflow bench scenarios/bench/contacts_coulomb.ron --threads T`).

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use std::path::Path;
use triboflow::scenario::Scenario;
use triboflow::systems::electrostatics::CoulombState;
use triboflow::{Registry, Simulation};

fn load(name: &str) -> Option<Simulation> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenarios/bench")
        .join(name);
    let loaded = Scenario::load(&path, &Registry::builtin()).ok()?;
    Simulation::new(&loaded).ok()
}

fn electrostatics(c: &mut Criterion) {
    let (Some(mut coulomb), Some(mut contacts)) =
        (load("contacts_coulomb.ron"), load("contacts.ron"))
    else {
        eprintln!("../shared/bench/bed.csv not found: skipping the electrostatics benchmarks");
        return;
    };
    let n = coulomb.particles().len() as u64;
    let mut group = c.benchmark_group("electrostatics");
    group.throughput(Throughput::Elements(n));
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let particles = coulomb.particles().clone();
        let mut state = coulomb.world.resource::<CoulombState>().clone();
        group.bench_function(format!("coulomb_update/{threads}_threads"), |b| {
            pool.install(|| b.iter(|| state.update(&particles)))
        });
        group.bench_function(format!("contacts_coulomb_step/{threads}_threads"), |b| {
            pool.install(|| b.iter(|| coulomb.step()))
        });
        group.bench_function(format!("contacts_step/{threads}_threads"), |b| {
            pool.install(|| b.iter(|| contacts.step()))
        });
    }
    group.finish();
}

criterion_group!(benches, electrostatics);
criterion_main!(benches);
