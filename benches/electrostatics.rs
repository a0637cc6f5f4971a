//! Criterion benchmarks of the electrostatics on the anchors' reference bed
//! (../shared/bench/bed.csv, 2500 spheres; scenarios/bench/contacts_coulomb.ron: charges
//! +-1e-12 C by id parity, r_c = 500 um, as ../shared/bench/lammps/in.coulomb), on 1 and 2 threads:
//!
//! - `coulomb_update`: one recomputation of the Coulomb forces (gather, pair loop, reduction),
//!   the hot spot (about 40 pairs per particle within r_c);
//! - `contacts_coulomb_step`: a whole DEM step of the benchmark scenario (neighbour list,
//!   Hertz-Mindlin contacts, Coulomb with k = 1, integration);
//! - `contacts_step`: the same step without Coulomb (scenarios/bench/contacts.ron), for the
//!   Coulomb share of the step;
//! - `cutoff_image_update`: one recomputation of `coulomb_cutoff` + `image_force` at their
//!   defaults (r_c = 10 R) on the same charged bed in the conducting column of
//!   scenarios/bench/chargeable_50.ron;
//! - `column_update`: one recomputation of `coulomb_column` at its defaults with the mesh solved
//!   (mesh, short range and wall images; docs/electrostatics.md), the same bed and walls;
//! - `column_hold_period`: the updates of one hold period of the mesh field at the defaults
//!   (`long_range_every` = 5: one mesh solve, five short ranges): divided by 5, the cost of an
//!   update in a run, to set beside `cutoff_image_update`;
//! - `coulomb_divider_floor`: only the correctly rounded square root and division of the pair
//!   coefficient k_e q_a q_b / (r^2 sqrt(r^2)) of every listed pair, from precomputed r^2, 4 pairs
//!   per AVX2 instruction (1 thread): the floor of any f64 kernel that computes the coefficient
//!   this way, whatever its memory layout (on x86-64 without AVX2 the loop is 2-wide SSE2);
//! - `coulomb_divider_floor_f32`: the same in single precision (8 pairs per AVX2 instruction),
//!   for comparison: not a kernel triboflow has.
//!
//! `cargo bench --bench electrostatics`. The whole-run figure beside LAMMPS is `bench/run`
//! (`triboflow bench scenarios/bench/contacts_coulomb.ron --threads T`).

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use std::hint::black_box;
use std::path::Path;
use triboflow::scenario::Scenario;
use triboflow::systems::coulomb_column::{
    ColumnLongRange, ColumnState, ColumnWalls, CoulombColumn,
};
use triboflow::systems::electrostatics::{COULOMB_CONSTANT, CoulombState, ImageState, PairKernel};
use triboflow::systems::state::{Column, Walls};
use triboflow::{Registry, Simulation};

fn load(name: &str) -> Option<Simulation> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenarios/bench")
        .join(name);
    let loaded = Scenario::load(&path, &Registry::builtin()).ok()?;
    Simulation::new(&loaded).ok()
}

fn electrostatics(c: &mut Criterion) {
    let (Some(mut coulomb), Some(mut contacts), Some(conducting)) = (
        load("contacts_coulomb.ron"),
        load("contacts.ron"),
        load("chargeable_50.ron"),
    ) else {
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
            pool.install(|| b.iter(|| state.update(&particles, PairKernel::default())))
        });
        let walls = conducting.world.resource::<Walls>().clone();
        let column = *conducting.world.resource::<Column>();
        let radius = particles.radius.iter().copied().fold(0.0, f64::max);
        let mut image = ImageState::new(10.0 * radius, 1);
        let mut cutoff = CoulombState::new(10.0 * radius, 0.5 * radius, 1);
        group.bench_function(format!("cutoff_image_update/{threads}_threads"), |b| {
            pool.install(|| {
                b.iter(|| {
                    cutoff.update(&particles, PairKernel::default());
                    image.update(&particles, &walls)
                })
            })
        });
        let column_walls = ColumnWalls::new(&walls, column.dimension.is_quasi2d()).unwrap();
        let mut column_state = ColumnState::new(
            &CoulombColumn::default(),
            column_walls,
            radius,
            column.width,
            1,
        );
        group.bench_function(format!("column_update/{threads}_threads"), |b| {
            pool.install(|| b.iter(|| column_state.update(&particles)))
        });
        let period = CoulombColumn::default().long_range_every;
        let mut long = ColumnLongRange::new(period);
        group.bench_function(format!("column_hold_period/{threads}_threads"), |b| {
            pool.install(|| {
                b.iter(|| {
                    for _ in 0..period {
                        column_state.update_holding(&particles, &mut long);
                    }
                })
            })
        });
        group.bench_function(format!("contacts_coulomb_step/{threads}_threads"), |b| {
            pool.install(|| b.iter(|| coulomb.step()))
        });
        group.bench_function(format!("contacts_step/{threads}_threads"), |b| {
            pool.install(|| b.iter(|| contacts.step()))
        });
    }
    let (qq, r2) = listed_pairs(&coulomb);
    let mut s = vec![0.0; qq.len()];
    group.throughput(Throughput::Elements(qq.len() as u64));
    group.bench_function("coulomb_divider_floor", |b| {
        b.iter(|| pair_coefficients(black_box(&qq), black_box(&r2), &mut s))
    });
    let (qq, r2) = (single(&qq), single(&r2));
    let mut s = vec![0.0f32; qq.len()];
    group.bench_function("coulomb_divider_floor_f32", |b| {
        b.iter(|| pair_coefficients(black_box(&qq), black_box(&r2), &mut s))
    });
    group.finish();
}

/// (k_e q_a q_b, r^2) of every pair of the Coulomb list of `sim`, at the current positions.
fn listed_pairs(sim: &Simulation) -> (Vec<f64>, Vec<f64>) {
    let p = sim.particles();
    let mut state = sim.world.resource::<CoulombState>().clone();
    state.update(p, PairKernel::default());
    let list = &state.list;
    let (mut qq, mut r2) = (Vec::new(), Vec::new());
    for a in 0..list.order.len() {
        let i = list.order[a] as usize;
        for &b in &list.partner[list.row_start[a] as usize..list.row_start[a + 1] as usize] {
            let j = list.order[b as usize] as usize;
            qq.push(COULOMB_CONSTANT * p.charge[i] * p.charge[j]);
            r2.push((p.position[j] - p.position[i]).length_squared());
        }
    }
    (qq, r2)
}

/// The values rounded to f32.
fn single(v: &[f64]) -> Vec<f32> {
    v.iter().map(|&x| x as f32).collect()
}

/// s = qq / (r^2 sqrt(r^2)) per pair, vectorised for AVX2 where the CPU has it.
fn pair_coefficients<F: Float>(qq: &[F], r2: &[F], s: &mut [F]) {
    #[cfg(target_arch = "x86_64")]
    if is_x86_feature_detected!("avx2") {
        // SAFETY: AVX2 was detected.
        return unsafe { pair_coefficients_avx2(qq, r2, s) };
    }
    pair_coefficients_portable(qq, r2, s)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn pair_coefficients_avx2<F: Float>(qq: &[F], r2: &[F], s: &mut [F]) {
    pair_coefficients_portable(qq, r2, s)
}

#[inline(always)]
fn pair_coefficients_portable<F: Float>(qq: &[F], r2: &[F], s: &mut [F]) {
    for ((s, &q), &d2) in s.iter_mut().zip(qq).zip(r2) {
        *s = q / (d2 * d2.sqrt());
    }
}

/// f64 or f32: what the coefficient needs.
trait Float: Copy + std::ops::Mul<Output = Self> + std::ops::Div<Output = Self> {
    fn sqrt(self) -> Self;
}

impl Float for f64 {
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
}

impl Float for f32 {
    #[inline(always)]
    fn sqrt(self) -> Self {
        f32::sqrt(self)
    }
}

criterion_group!(benches, electrostatics);
criterion_main!(benches);
