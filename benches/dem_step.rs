//! Criterion benchmarks of the DEM step on the anchors' reference bed (../shared/bench/bed.csv,
//! 2500 spheres; scenarios/bench/contacts.ron), on 1 and 2 threads, and of the ECS bookkeeping
//! alone: a schedule of the same shape (four systems over the same resources, single-threaded
//! executor, the same clock update) whose systems do no physics, and the renumbering of the whole
//! world (`renumber_2500`: the gather of every per-particle array and of the contact list, which
//! `neighbour_grid` does at most every `sort_every` steps; two per iteration, reversed order then
//! cell order, so that data moves each time). Bookkeeping share of the step =
//! (`schedule_only` + `renumber_2500` / 2 / sort_every) / `contacts_2500`.
//!
//! `agglomerates_2500`: one measurement of the agglomerates of the settled bed (union-find over
//! its touching pairs and the side-wall contacts); a diagnostics sample takes six (one per
//! column), so their share of the run is 6 x `agglomerates_2500` / (steps per sample x
//! `contacts_2500`).
//!
//! `cargo bench --bench dem_step`

use bevy_ecs::prelude::*;
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use std::path::Path;
use triboflow::scenario::Scenario;
use triboflow::systems::cell_grid::CellGrid;
use triboflow::systems::contact::WallContactHistory;
use triboflow::systems::diagnostics::Agglomerates;
use triboflow::systems::neighbour::NeighbourList;
use triboflow::systems::renumber::{Permutation, renumber_world};
use triboflow::systems::state::{Clock, ContactStats, Particles, Wall, Walls};
use triboflow::{Registry, Simulation};

fn bed() -> Option<Simulation> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/bench/contacts.ron");
    let loaded = Scenario::load(&path, &Registry::builtin()).ok()?;
    Simulation::new(&loaded).ok()
}

fn dem_step(c: &mut Criterion) {
    let Some(mut sim) = bed() else {
        eprintln!("../shared/bench/bed.csv not found: skipping the bed benchmarks");
        return;
    };
    let n = sim.particles().len() as u64;
    let mut group = c.benchmark_group("dem_step");
    group.throughput(Throughput::Elements(n));
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        group.bench_function(format!("contacts_2500/{threads}_threads"), |b| {
            pool.install(|| b.iter(|| sim.step()))
        });
    }
    let mut schedule = Schedule::default();
    schedule.set_executor(bevy_ecs::schedule::SingleThreadedExecutor::new());
    schedule.add_systems(
        (
            |_w: &mut World| {},
            |_c: Res<Clock>,
             _l: ResMut<NeighbourList>,
             _p: ResMut<Particles>,
             _s: ResMut<ContactStats>| {},
            |_c: Res<Clock>, _p: ResMut<Particles>| {},
            |_c: Res<Clock>| {},
        )
            .chain(),
    );
    // The settled bed's contacts, found by a contact pass (whether or not the step benches ran).
    sim.step();
    let world = &mut sim.world;
    group.bench_function("schedule_only", |b| {
        b.iter(|| {
            schedule.run(world);
            world.resource_mut::<Clock>().step += 1;
        })
    });
    group.bench_function("agglomerates_2500", |b| {
        let walls = &world.resource::<Walls>().walls;
        let p = world.resource::<Particles>();
        let list = world.resource::<NeighbourList>();
        let wall_history = world.resource::<WallContactHistory>();
        b.iter(|| {
            Agglomerates::measure(
                p,
                list.touching_pairs(),
                wall_history.touching(walls, Wall::is_side).map(|(i, _)| i),
            )
        })
    });
    let reversed = Permutation::new((0..n as u32).rev().collect());
    group.bench_function("renumber_2500", |b| {
        b.iter(|| {
            renumber_world(world, &reversed);
            let p = world.resource::<Particles>();
            let cell = 2.0 * p.radius.iter().cloned().fold(0.0, f64::max);
            renumber_world(
                world,
                &Permutation::new(CellGrid::new(&p.position, cell).cell_order()),
            );
        })
    });
    group.finish();
}

criterion_group!(benches, dem_step);
criterion_main!(benches);
