//! Unit tests of the Coulomb cut-off sum and the image force: the kernels against each other and
//! the direct sum, the list against a rebuild, the chunk balance.

use super::kernel::{RowKernel, Scratch, pair_forces};
use super::list::ROW_COST;
use super::*;
use crate::state::{Material, Species, Wall};

/// xorshift64*: a tiny deterministic generator for test configurations.
struct Rng(u64);
impl Rng {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn species(radius: f64) -> Species {
    let material = Material {
        name: "m".into(),
        youngs_modulus: 8.9e9,
        poisson_ratio: 0.3,
        density: 1500.0,
        friction: 0.3,
        work_function: 5.9,
    };
    Species {
        name: "s".into(),
        material,
        radius,
    }
}

/// `n` particles of radius 50 um on a jittered square lattice of spacing 110 um in a `cols`
/// wide block (quasi-2D, or 3D layers when `layers` > 1), charges +-(0.5..1.5) pC.
fn cloud(n: usize, cols: usize, layers: usize, seed: u64) -> Particles {
    let mut rng = Rng(seed);
    let s = species(50e-6);
    let mut p = Particles::default();
    let per_layer = n.div_ceil(layers);
    for k in 0..n {
        let (layer, m) = (k / per_layer, k % per_layer);
        let jitter = DVec3::new(
            rng.uniform() - 0.5,
            rng.uniform() - 0.5,
            if layers > 1 { rng.uniform() - 0.5 } else { 0.0 },
        ) * 5e-6;
        let x = DVec3::new((m % cols) as f64, (m / cols) as f64, layer as f64) * 110e-6
            + DVec3::splat(60e-6)
            + jitter;
        let x = if layers > 1 {
            x
        } else {
            DVec3::new(x.x, x.y, 0.0)
        };
        p.push(k as u64 + 1, 0, &s, 50e-6, x);
        p.charge[k] = (0.5 + rng.uniform()) * 1e-12 * if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
    }
    p
}

fn forces(p: &Particles, cutoff: f64) -> Vec<DVec3> {
    let mut state = CoulombState::new(cutoff, 0.05 * cutoff, 1);
    state.update(p, PairKernel::default());
    state.force
}

/// Two-body force equals q_i q_j/(4 pi eps0 r^2) along n_ij, repulsive for like charges,
/// exactly opposite on the two. Tolerance 4 ulp: the kernel computes k_e q_i q_j/(r^2 sqrt(r^2))
/// times the separation, the formula k_e q_i q_j / r^2 times the unit vector (different rounding).
#[test]
fn two_body_coulomb_force_equals_the_formula() {
    let s = species(50e-6);
    for (qa, qb) in [(1e-12, 2e-12), (-1e-12, 3e-12), (-2e-12, -0.5e-12)] {
        let mut p = Particles::default();
        p.push(1, 0, &s, 50e-6, DVec3::new(1e-3, 2e-3, 0.0));
        p.push(
            2,
            0,
            &s,
            50e-6,
            DVec3::new(1.0e-3 + 120e-6, 2.0e-3 + 90e-6, 0.0),
        );
        p.charge = vec![qa, qb];
        let f = forces(&p, 500e-6);
        let d = p.position[1] - p.position[0];
        let r = d.length();
        assert!((r - 150e-6).abs() < 1e-18);
        let magnitude = qa * qb / (4.0 * std::f64::consts::PI * EPSILON_0 * r * r);
        let n = d / r;
        let expected = magnitude * n;
        assert!(
            (f[1] - expected).length() <= 4.0 * f64::EPSILON * expected.length(),
            "{:?} vs {expected:?}",
            f[1]
        );
        assert_eq!(f[0], -f[1], "Newton's third law, pair by pair");
        // Like charges repel: the force on particle 2 points away from particle 1.
        assert_eq!(f[1].dot(n) > 0.0, qa * qb > 0.0);
    }
}

/// Beyond the cut-off there is no force; just inside there is.
#[test]
fn coulomb_force_is_truncated_at_the_cutoff() {
    let s = species(50e-6);
    let mut p = Particles::default();
    p.push(1, 0, &s, 50e-6, DVec3::ZERO);
    p.push(
        2,
        0,
        &s,
        50e-6,
        DVec3::new(500e-6 * (1.0 + 1e-12), 0.0, 0.0),
    );
    p.charge = vec![1e-12, 1e-12];
    assert_eq!(forces(&p, 500e-6), vec![DVec3::ZERO; 2]);
    p.position[1].x = 500e-6 * (1.0 - 1e-12);
    assert!(forces(&p, 500e-6)[1].x > 0.0);
}

/// The list kernel equals the direct O(n^2) sum with the same cut-off, in 2D and 3D. Only the
/// summation order differs, so each force agrees to a few ulp of the sum of the magnitudes
/// of its terms (bounded here by 1e-13 of the largest force).
#[test]
fn list_kernel_equals_direct_sum() {
    for (p, rc) in [
        (cloud(900, 30, 1, 1), 500e-6),
        (cloud(1000, 10, 10, 2), 330e-6),
        (cloud(300, 20, 1, 3), 5e-3),
    ] {
        let f = forces(&p, rc);
        let reference = coulomb_reference(&p, rc);
        let scale = reference.iter().map(|f| f.length()).fold(0.0, f64::max);
        for (a, b) in f.iter().zip(&reference) {
            assert!((*a - *b).length() <= 1e-13 * scale, "{a:?} vs {b:?}");
        }
    }
}

/// Newton's third law: every pair force is applied with opposite signs, so the total force is
/// zero up to the round-off of summing ~n * 40 terms: 1e-13 of the sum of |F_i|.
#[test]
fn coulomb_forces_sum_to_zero() {
    let p = cloud(2500, 40, 1, 4);
    let f = forces(&p, 500e-6);
    let total: DVec3 = f.iter().copied().sum();
    let scale: f64 = f.iter().map(|f| f.length()).sum();
    assert!(total.length() <= 1e-13 * scale, "{total:?} vs {scale}");
}

/// A quasi-2D bed of 2500 particles with r_c = 500 um and a 3D cloud of 1000 with
/// r_c = 330 um, each with its Coulomb list built (skin 0.05 r_c).
fn built_lists() -> [(Particles, CoulombList); 2] {
    [
        (cloud(2500, 40, 1, 8), 500e-6),
        (cloud(1000, 10, 10, 9), 330e-6),
    ]
    .map(|(p, rc)| {
        let mut list = CoulombList::new(rc, 0.05 * rc);
        list.rebuild(&p);
        (p, list)
    })
}

/// Each vector kernel gives the bits of its portable twin (same IEEE operations in the same
/// order).
#[test]
fn vector_and_portable_kernels_agree_bitwise() {
    for (p, list) in built_lists() {
        let run = |kernel: RowKernel| {
            let (mut out, mut scratch) = (Vec::new(), Scratch::default());
            let planar = scratch.gather(&list, &p).planar;
            pair_forces(&list, kernel, planar, &mut scratch, &mut out);
            out
        };
        #[cfg(target_arch = "x86_64")]
        for (kernel, available) in [
            (RowKernel::Avx2, is_x86_feature_detected!("avx2")),
            (RowKernel::Avx512, is_x86_feature_detected!("avx512f")),
        ] {
            if available {
                assert_eq!(run(kernel), run(kernel.portable_twin()), "{kernel:?}");
            }
        }
        let detected = RowKernel::auto();
        assert_eq!(run(detected), run(detected.portable_twin()));
    }
}

/// The `kernel` parameter: the portable kernels run anywhere, a vector kernel the CPU lacks
/// is an error naming it, and `Auto` is the default kernel.
#[test]
fn kernel_parameter_selects_or_names_what_the_cpu_lacks() {
    assert_eq!(CoulombKernel::default(), CoulombKernel::Auto);
    assert_eq!(CoulombKernel::Auto.select(), Ok(PairKernel::default()));
    assert_eq!(
        CoulombKernel::Portable.select(),
        Ok(PairKernel(RowKernel::Portable8))
    );
    assert_eq!(
        CoulombKernel::Portable4.select(),
        Ok(PairKernel(RowKernel::Portable4))
    );
    #[cfg(target_arch = "x86_64")]
    for (kernel, available) in [
        (
            CoulombKernel::Avx2,
            is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma"),
        ),
        (CoulombKernel::Avx512, is_x86_feature_detected!("avx512f")),
    ] {
        match kernel.select() {
            Ok(_) => assert!(available, "{kernel:?}"),
            Err(m) => assert!(!available && m.contains("needs a CPU with"), "{m}"),
        }
    }
}

/// Bit-identical on 1 and 2 threads (fixed chunks, chunk-order reductions).
#[test]
fn coulomb_forces_are_identical_on_one_and_two_threads() {
    let p = cloud(2500, 40, 1, 5);
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| forces(&p, 500e-6))
    };
    assert_eq!(run(1), run(2));
}

/// The direct cut-off converges to the untruncated sum as r_c grows, and equals it (to
/// round-off, 1e-13 of the largest force) once r_c exceeds the largest separation.
/// Convergence is measured as the RMS force error over the central particles (those whose
/// cut-off sphere fits in the cloud), which must fall by at least 2x from 5 to 20 radii.
#[test]
fn cutoff_sum_converges_to_the_untruncated_sum() {
    let p = cloud(1600, 40, 1, 6);
    let exact = coulomb_reference(&p, f64::INFINITY);
    let scale = exact.iter().map(|f| f.length()).fold(0.0, f64::max);
    let centre = DVec3::new(20.0, 20.0, 0.0) * 110e-6;
    let inner: Vec<usize> = (0..p.len())
        .filter(|&i| (p.position[i] - centre).length() < 1.0e-3)
        .collect();
    let rms = |rc: f64| {
        let f = forces(&p, rc);
        (inner
            .iter()
            .map(|&i| (f[i] - exact[i]).length_squared())
            .sum::<f64>()
            / inner.len() as f64)
            .sqrt()
    };
    let errors: Vec<f64> = [250e-6, 500e-6, 1000e-6]
        .iter()
        .map(|&rc| rms(rc))
        .collect();
    assert!(errors[2] < 0.5 * errors[0], "{errors:?}");
    let all = forces(&p, 1.0);
    for (a, b) in all.iter().zip(&exact) {
        assert!((*a - *b).length() <= 1e-13 * scale);
    }
}

/// After moving particles the list is rebuilt when needed and the forces stay equal to the
/// direct sum (tolerance as in `list_kernel_equals_direct_sum`).
#[test]
fn list_follows_moving_particles() {
    let mut p = cloud(900, 30, 1, 7);
    let mut state = CoulombState::new(500e-6, 25e-6, 1);
    let mut rng = Rng(99);
    for round in 0..6 {
        for x in &mut p.position {
            *x += DVec3::new(rng.uniform() - 0.5, rng.uniform() - 0.5, 0.0)
                * if round % 2 == 0 { 10e-6 } else { 60e-6 };
        }
        state.update(&p, PairKernel::default());
        let reference = coulomb_reference(&p, 500e-6);
        let scale = reference.iter().map(|f| f.length()).fold(0.0, f64::max);
        for (a, b) in state.force.iter().zip(&reference) {
            assert!((*a - *b).length() <= 1e-13 * scale);
        }
    }
    assert!(
        state.list.builds >= 3 && state.list.builds <= 6,
        "{}",
        state.list.builds
    );
}

/// A bed without particles (a fresh list, which is never built otherwise) gives no forces.
#[test]
fn no_particles_give_no_forces() {
    let mut state = CoulombState::new(500e-6, 25e-6, 1);
    state.update(&Particles::default(), PairKernel::default());
    assert!(state.force.is_empty());
    assert_eq!((state.list.builds, state.list.chunk_start.len()), (1, 1));
}

/// The row chunks cover every row once, in order, and each costs (pairs + ROW_COST per row)
/// the even share of the total within one row's cost, the finest a row boundary allows.
#[test]
fn row_chunks_have_balanced_costs() {
    for (p, list) in built_lists() {
        let (bounds, rows) = (&list.chunk_start, &list.row_start);
        assert_eq!(bounds.len(), p.len().div_ceil(CHUNK) + 1);
        assert_eq!((bounds[0], *bounds.last().unwrap() as usize), (0, p.len()));
        assert!(bounds.windows(2).all(|b| b[0] <= b[1]));
        let cost = |a: u32| rows[a as usize] as u64 + ROW_COST * a as u64;
        let row_max = (0..p.len() as u32)
            .map(|a| cost(a + 1) - cost(a))
            .max()
            .unwrap();
        let share = cost(p.len() as u32) as f64 / (bounds.len() - 1) as f64;
        for b in bounds.windows(2) {
            let c = (cost(b[1]) - cost(b[0])) as f64;
            assert!((c - share).abs() <= row_max as f64, "{c} vs {share}");
        }
    }
}

/// Image force equals q^2/(4 pi eps0 (2 s)^2) towards each conducting wall within the cut-off,
/// nothing from insulating walls or beyond the cut-off. Tolerance 1e-15 relative: the kernel
/// uses the rounded k_e = 1/(4 pi eps0) and 4 s^2 instead of (2 s)^2, about six roundings of
/// half an ulp (1.1e-16) each.
#[test]
fn image_force_equals_the_formula() {
    let s = species(50e-6);
    let mut m = s.material.clone();
    m.work_function = 3.5;
    let wall = |name: &str, normal: DVec3, offset: f64, conductive: bool| Wall {
        name: name.into(),
        normal,
        offset,
        material: m.clone(),
        conductive,
    };
    let walls = Walls {
        walls: vec![
            wall("left", DVec3::X, 0.0, true),
            wall("right", -DVec3::X, -4e-3, true),
            wall("bottom", DVec3::Y, 0.0, false),
        ],
    };
    let mut p = Particles::default();
    p.push(1, 0, &s, 50e-6, DVec3::new(80e-6, 100e-6, 0.0));
    p.push(2, 0, &s, 50e-6, DVec3::new(2e-3, 100e-6, 0.0));
    p.push(3, 0, &s, 50e-6, DVec3::new(4e-3 - 300e-6, 1e-3, 0.0));
    p.charge = vec![-2e-12, 1e-12, 3e-12];
    let mut state = ImageState::new(500e-6, 1);
    state.update(&p, &walls);
    let magnitude =
        |q: f64, s: f64| q * q / (4.0 * std::f64::consts::PI * EPSILON_0 * (2.0 * s) * (2.0 * s));
    let expected = [
        DVec3::new(-magnitude(-2e-12, 80e-6), 0.0, 0.0),
        DVec3::ZERO,
        DVec3::new(magnitude(3e-12, 300e-6), 0.0, 0.0),
    ];
    for (f, e) in state.force.iter().zip(expected) {
        assert!((*f - e).length() <= 1e-15 * e.length(), "{f:?} vs {e:?}");
    }
}
