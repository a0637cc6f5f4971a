//! The AVX-512 kernel of the Coulomb pair loop: 8 pairs per vector, the bits of the portable
//! code of 8 lanes.

use super::COULOMB_CONSTANT;
use super::kernel::{Quad, group_slots, lane_sum};
use std::arch::x86_64::*;

/// The 128-bit lane `L` of `v`.
#[inline]
#[target_feature(enable = "avx512f")]
fn lane<const L: i32>(v: __m512d) -> __m128d {
    _mm_castps_pd(_mm512_extractf32x4_ps::<L>(_mm512_castpd_ps(v)))
}

/// [`super::row_forces`]`::<8>` on 8-wide vectors. `PLANAR`: all records have the same z,
/// so the z terms (all exactly zero) are skipped, with identical results.
///
/// # Safety
/// The CPU must have AVX-512F; every slot of `row` must index `record`, and `slot - base`
/// (also for `a`) must index `window`.
#[target_feature(enable = "avx512f")]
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
        _mm512_set1_pd(ra[0]),
        _mm512_set1_pd(ra[1]),
        _mm512_set1_pd(ra[2]),
    );
    let qa = _mm512_set1_pd(ra[3] * COULOMB_CONSTANT);
    let rc2 = _mm512_set1_pd(rc2);
    let zero = _mm512_setzero_pd();
    // Two-source permutations of the 8 x 4 transposes (indices 8.. pick from the second source).
    let pick_lo = _mm512_setr_epi64(0, 1, 8, 9, 4, 5, 12, 13);
    let pick_hi = _mm512_setr_epi64(2, 3, 10, 11, 6, 7, 14, 15);
    let out_lo = _mm512_setr_epi64(0, 1, 8, 9, 2, 3, 10, 11);
    let out_hi = _mm512_setr_epi64(4, 5, 12, 13, 6, 7, 14, 15);
    let (mut ax, mut ay, mut az) = (zero, zero, zero);
    for k in (0..row.len()).step_by(8) {
        let b = group_slots::<8>(row, k, a);
        // SAFETY (whole block): the slots index `record` and the window (caller's contract);
        // `Quad` is 32-byte aligned, as the aligned loads and stores need.
        unsafe {
            let load = |l: usize| _mm256_load_pd(rec.add(4 * b[l]));
            let pair = |lo: usize, hi: usize| {
                _mm512_insertf64x4::<1>(_mm512_castpd256_pd512(load(lo)), load(hi))
            };
            let (m0, m1, m2, m3) = (pair(0, 4), pair(1, 5), pair(2, 6), pair(3, 7));
            let t0 = _mm512_unpacklo_pd(m0, m1); // x0 x1 z0 z1 | x4 x5 z4 z5
            let t1 = _mm512_unpackhi_pd(m0, m1); // y0 y1 q0 q1 | y4 y5 q4 q5
            let t2 = _mm512_unpacklo_pd(m2, m3); // x2 x3 z2 z3 | x6 x7 z6 z7
            let t3 = _mm512_unpackhi_pd(m2, m3); // y2 y3 q2 q3 | y6 y7 q6 q7
            let dx = _mm512_sub_pd(_mm512_permutex2var_pd(t0, pick_lo, t2), xa);
            let dy = _mm512_sub_pd(_mm512_permutex2var_pd(t1, pick_lo, t3), ya);
            let q = _mm512_permutex2var_pd(t1, pick_hi, t3);
            let (dz, d2) = if PLANAR {
                (zero, _mm512_fmadd_pd(dy, dy, _mm512_mul_pd(dx, dx)))
            } else {
                let dz = _mm512_sub_pd(_mm512_permutex2var_pd(t0, pick_hi, t2), za);
                let d2 = _mm512_fmadd_pd(dz, dz, _mm512_fmadd_pd(dy, dy, _mm512_mul_pd(dx, dx)));
                (dz, d2)
            };
            let r3 = _mm512_mul_pd(d2, _mm512_sqrt_pd(d2));
            let s = _mm512_div_pd(_mm512_mul_pd(qa, q), r3);
            let inside = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(d2, rc2)
                & _mm512_cmp_pd_mask::<_CMP_GT_OQ>(d2, zero);
            let s = _mm512_maskz_mov_pd(inside, s);
            let (fx, fy) = (_mm512_mul_pd(s, dx), _mm512_mul_pd(s, dy));
            ax = _mm512_add_pd(ax, fx);
            ay = _mm512_add_pd(ay, fy);
            let u0 = _mm512_unpacklo_pd(fx, fy); // fx0 fy0 | fx2 fy2 | fx4 fy4 | fx6 fy6
            let u1 = _mm512_unpackhi_pd(fx, fy); // fx1 fy1 | fx3 fy3 | fx5 fy5 | fx7 fy7
            if PLANAR {
                // Only (F_x, F_y) change: 128-bit updates of the window entries.
                let add = |slot: usize, v: __m128d| {
                    let w = win.add(4 * (slot - base));
                    _mm_store_pd(w, _mm_add_pd(_mm_load_pd(w), v));
                };
                add(b[0], _mm512_castpd512_pd128(u0));
                add(b[1], _mm512_castpd512_pd128(u1));
                add(b[2], lane::<1>(u0));
                add(b[3], lane::<1>(u1));
                add(b[4], lane::<2>(u0));
                add(b[5], lane::<2>(u1));
                add(b[6], lane::<3>(u0));
                add(b[7], lane::<3>(u1));
            } else {
                let fz = _mm512_mul_pd(s, dz);
                az = _mm512_add_pd(az, fz);
                let u2 = _mm512_unpacklo_pd(fz, zero); // fz0 0 fz2 0 | fz4 0 fz6 0
                let u3 = _mm512_unpackhi_pd(fz, zero); // fz1 0 fz3 0 | fz5 0 fz7 0
                let e02 = _mm512_permutex2var_pd(u0, out_lo, u2);
                let e46 = _mm512_permutex2var_pd(u0, out_hi, u2);
                let o13 = _mm512_permutex2var_pd(u1, out_lo, u3);
                let o57 = _mm512_permutex2var_pd(u1, out_hi, u3);
                let add = |slot: usize, v: __m256d| {
                    let w = win.add(4 * (slot - base));
                    _mm256_store_pd(w, _mm256_add_pd(_mm256_load_pd(w), v));
                };
                add(b[0], _mm512_castpd512_pd256(e02));
                add(b[1], _mm512_castpd512_pd256(o13));
                add(b[2], _mm512_extractf64x4_pd::<1>(e02));
                add(b[3], _mm512_extractf64x4_pd::<1>(o13));
                add(b[4], _mm512_castpd512_pd256(e46));
                add(b[5], _mm512_castpd512_pd256(o57));
                add(b[6], _mm512_extractf64x4_pd::<1>(e46));
                add(b[7], _mm512_extractf64x4_pd::<1>(o57));
            }
        }
    }
    let sum = |v: __m512d| {
        let mut l = [0.0f64; 8];
        // SAFETY: `l` has room for 8 doubles.
        unsafe { _mm512_storeu_pd(l.as_mut_ptr(), v) };
        lane_sum(&l)
    };
    let w = &mut window[a - base].0;
    w[0] -= sum(ax);
    w[1] -= sum(ay);
    if !PLANAR {
        w[2] -= sum(az);
    }
}
