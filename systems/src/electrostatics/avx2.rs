//! The AVX2 (+FMA) kernel of the Coulomb pair loop: 4 pairs per vector, the bits of the
//! portable code of 4 lanes.

use super::COULOMB_CONSTANT;
use super::kernel::{Quad, group_slots, lane_sum};
use std::arch::x86_64::*;

/// The two doubles at offset `o` of the records of slots `lo` and `hi`, as (lo, hi) halves of
/// one vector. Built from 128-bit loads and an insert: on this machine's cores (AMD Zen) a
/// cross-half shuffle of 256-bit vectors (`vperm2f128`) costs 8 micro-ops, and the 4x4
/// transposes of the record loads and force stores needed seven of them per 4 pairs
/// (docs/PERFORMANCE.md, "Coulomb pair loop").
///
/// # Safety
/// AVX2; `lo` and `hi` index the records at `rec`, `o` is 0 or 2.
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn halves(rec: *const f64, lo: usize, hi: usize, o: usize) -> __m256d {
    // SAFETY: the caller's contract; records are 32-byte aligned, so offsets 0 and 2 are
    // 16-byte aligned.
    unsafe {
        let low = _mm256_castpd128_pd256(_mm_load_pd(rec.add(4 * lo + o)));
        _mm256_insertf128_pd(low, _mm_load_pd(rec.add(4 * hi + o)), 1)
    }
}

/// Adds the low half of `v` to the two doubles at offset `o` of window slot `lo` and the high
/// half to those of slot `hi` (the inverse of [`halves`]).
///
/// # Safety
/// AVX2; `lo` and `hi` index the window at `win`, `o` is 0 or 2.
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn add_halves(win: *mut f64, lo: usize, hi: usize, o: usize, v: __m256d) {
    // SAFETY: the caller's contract; window quads are 32-byte aligned.
    unsafe {
        for (slot, half) in [
            (lo, _mm256_castpd256_pd128(v)),
            (hi, _mm256_extractf128_pd(v, 1)),
        ] {
            let w = win.add(4 * slot + o);
            _mm_store_pd(w, _mm_add_pd(_mm_load_pd(w), half));
        }
    }
}

/// [`super::row_forces`]`::<4>` on 4-wide vectors. `PLANAR`: all records have the same z,
/// so the z terms (all exactly zero) are skipped, with identical results.
///
/// # Safety
/// The CPU must have AVX2 and FMA; every slot of `row` must index `record`, and `slot - base`
/// (also for `a`) must index `window`.
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn row_forces<const PLANAR: bool>(
    record: &[Quad],
    row: &[u32],
    a: usize,
    base: usize,
    rc2: f64,
    window: &mut [Quad],
) {
    let rec = record.as_ptr() as *const f64;
    let win = window.as_mut_ptr() as *mut f64;
    let ra = record[a].0;
    let (xa, ya, za) = (
        _mm256_set1_pd(ra[0]),
        _mm256_set1_pd(ra[1]),
        _mm256_set1_pd(ra[2]),
    );
    let qa = _mm256_set1_pd(ra[3] * COULOMB_CONSTANT);
    let rc2 = _mm256_set1_pd(rc2);
    let zero = _mm256_setzero_pd();
    let (mut ax, mut ay, mut az) = (zero, zero, zero);
    for k in (0..row.len()).step_by(4) {
        let b = group_slots::<4>(row, k, a);
        // SAFETY (whole block): the slots index `record` and the window (caller's contract);
        // `Quad` is 32-byte aligned.
        unsafe {
            // Halves of the records: (x, y) at offset 0, (z, q) at offset 2 of each Quad.
            let xy02 = halves(rec, b[0], b[2], 0); // x0 y0 x2 y2
            let xy13 = halves(rec, b[1], b[3], 0); // x1 y1 x3 y3
            let zq02 = halves(rec, b[0], b[2], 2); // z0 q0 z2 q2
            let zq13 = halves(rec, b[1], b[3], 2); // z1 q1 z3 q3
            let dx = _mm256_sub_pd(_mm256_unpacklo_pd(xy02, xy13), xa);
            let dy = _mm256_sub_pd(_mm256_unpackhi_pd(xy02, xy13), ya);
            let q = _mm256_unpackhi_pd(zq02, zq13);
            let d2 = _mm256_fmadd_pd(dy, dy, _mm256_mul_pd(dx, dx));
            // Planar: dz = 0 exactly, fma(0, 0, d2) = d2 and the z force is +-0, which
            // leaves the (zero) z sums unchanged.
            let (dz, d2) = if PLANAR {
                (zero, d2)
            } else {
                let dz = _mm256_sub_pd(_mm256_unpacklo_pd(zq02, zq13), za);
                (dz, _mm256_fmadd_pd(dz, dz, d2))
            };
            let r3 = _mm256_mul_pd(d2, _mm256_sqrt_pd(d2));
            let s = _mm256_div_pd(_mm256_mul_pd(qa, q), r3);
            let inside = _mm256_and_pd(
                _mm256_cmp_pd(d2, rc2, _CMP_LT_OQ),
                _mm256_cmp_pd(d2, zero, _CMP_GT_OQ),
            );
            let s = _mm256_and_pd(s, inside);
            let (fx, fy) = (_mm256_mul_pd(s, dx), _mm256_mul_pd(s, dy));
            ax = _mm256_add_pd(ax, fx);
            ay = _mm256_add_pd(ay, fy);
            let u02 = _mm256_unpacklo_pd(fx, fy); // fx0 fy0 fx2 fy2
            let u13 = _mm256_unpackhi_pd(fx, fy); // fx1 fy1 fx3 fy3
            add_halves(win, b[0] - base, b[2] - base, 0, u02);
            add_halves(win, b[1] - base, b[3] - base, 0, u13);
            if !PLANAR {
                let fz = _mm256_mul_pd(s, dz);
                az = _mm256_add_pd(az, fz);
                // (fz, 0) onto (F_z, 0) of each slot.
                let w02 = _mm256_unpacklo_pd(fz, zero); // fz0 0 fz2 0
                let w13 = _mm256_unpackhi_pd(fz, zero); // fz1 0 fz3 0
                add_halves(win, b[0] - base, b[2] - base, 2, w02);
                add_halves(win, b[1] - base, b[3] - base, 2, w13);
            }
        }
    }
    let sum = |v: __m256d| {
        let mut l = [0.0f64; 4];
        // SAFETY: `l` has room for 4 doubles.
        unsafe { _mm256_storeu_pd(l.as_mut_ptr(), v) };
        lane_sum(&l)
    };
    let w = &mut window[a - base].0;
    w[0] -= sum(ax);
    w[1] -= sum(ay);
    w[2] -= sum(az);
}
