//! [`Response::respond_lanes`] for two frequencies (eight lanes), and a node pair's PSDs, in
//! AVX-512 registers.
//!
//! Why a hand-written copy: the eight lanes of one node pair are one zmm register, so every row
//! update is one multiply and one add instead of two of each, and the loads and stores halve.
//! Compiled for AVX-512 from the portable code instead, the loop vectoriser turned the row
//! updates into gathers and scatters across the rows and the nodes ran 1.2× slower than the
//! AVX2 copy. Here every lane does exactly the portable code's operations in its order (the
//! same products and sums, the 2 × 2 blocks' lane-dependent term order by blends), so the
//! values are those of [`Response::respond_lanes`] bit for bit (`model/tests/wide_kernels.rs`
//! and the tests of this module compare them).

use super::{block_scalars, Response, N_OUT_CL, PANEL};
use std::arch::x86_64::*;

/// Lanes whose (re, im) position is odd: the imaginary parts.
const IM: __mmask8 = 0xAA;

#[inline]
#[target_feature(enable = "avx512f")]
unsafe fn load(x: *const f64, i: usize) -> __m512d {
    _mm512_loadu_pd(x.add(8 * i))
}

#[inline]
#[target_feature(enable = "avx512f")]
unsafe fn store(x: *mut f64, i: usize, v: __m512d) {
    _mm512_storeu_pd(x.add(8 * i), v)
}

/// `a + t b` lane by lane (the portable `axpy_lanes`).
#[inline]
#[target_feature(enable = "avx512f")]
unsafe fn axpy(a: __m512d, t: f64, b: __m512d) -> __m512d {
    _mm512_add_pd(a, _mm512_mul_pd(_mm512_set1_pd(t), b))
}

/// Each (re, im) lane pair swapped (the portable `swap_pairs`).
#[inline]
#[target_feature(enable = "avx512f")]
unsafe fn swap(v: __m512d) -> __m512d {
    _mm512_permute_pd::<0x55>(v)
}

/// Two groups' scalars spread over their four lanes each: `[a0 ×4, a1 ×4]`.
#[inline]
#[target_feature(enable = "avx512f")]
unsafe fn groups(a: [f64; 2]) -> __m512d {
    _mm512_set_pd(a[1], a[1], a[1], a[1], a[0], a[0], a[0], a[0])
}

/// `[−a, a]` on each (re, im) pair of the two groups: the signed partner coefficient.
#[inline]
#[target_feature(enable = "avx512f")]
unsafe fn signed(a: [f64; 2]) -> __m512d {
    _mm512_set_pd(a[1], -a[1], a[1], -a[1], a[0], -a[0], a[0], -a[0])
}

/// C Z (jωI − T)⁻¹ r for the two groups of four lanes in `x`, at ω = `w[0]` and `w[1]`.
///
/// # Safety
/// The CPU must support AVX-512F, and `x` must hold at least n rows.
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn respond8(
    resp: &Response,
    w: &[f64; 2],
    x: &mut [[f64; 8]],
) -> [[f64; 8]; N_OUT_CL] {
    let n = resp.zb[0].len();
    assert!(x.len() >= n, "respond8: x must hold n rows");
    let px = x.as_mut_ptr() as *mut f64;
    back_substitute(resp, w, px);
    // The outputs five at a time, each over the states in order.
    const GROUP: usize = 5;
    let mut y = [[0.0f64; 8]; N_OUT_CL];
    for g in 0..N_OUT_CL / GROUP {
        let mut acc = [_mm512_setzero_pd(); GROUP];
        for (r, cr) in resp.cz.iter().enumerate().take(n) {
            let xr = load(px, r);
            for (o, a) in acc.iter_mut().enumerate() {
                *a = axpy(*a, cr[GROUP * g + o], xr);
            }
        }
        for (o, a) in acc.iter().enumerate() {
            _mm512_storeu_pd(y[GROUP * g + o].as_mut_ptr(), *a);
        }
    }
    y
}

/// (jωI − T) x = r in place for the two groups of four lanes of the n rows at `px`, the
/// portable solve's panels and order.
#[inline]
#[target_feature(enable = "avx512f")]
unsafe fn back_substitute(resp: &Response, w: &[f64; 2], px: *mut f64) {
    let n = resp.zb[0].len();
    let t = &resp.t;
    let blocks = &resp.blocks;
    // The portable solve's panels: block by block inside one, then the rows above it take all
    // its columns in one pass, in the same column order.
    for &(b, e) in &resp.panels {
        let lo = blocks[e - 1].0;
        let mut cols = [0usize; PANEL];
        let mut count = 0;
        for &(k, size) in &blocks[b..e] {
            solve_block(t, n, w, block_scalars(t, n, w, k, size), px, k, size);
            for col in k..k + size {
                let xc = load(px, col);
                let tc = &t[col * n..col * n + k];
                for i in lo..k {
                    store(px, i, axpy(load(px, i), tc[i], xc));
                }
                cols[count] = col;
                count += 1;
            }
        }
        match count {
            1 => update_above::<1>(px, t, n, lo, [cols[0]]),
            2 => update_above::<2>(px, t, n, lo, [cols[0], cols[1]]),
            3 => update_above::<3>(px, t, n, lo, [cols[0], cols[1], cols[2]]),
            _ => update_above::<4>(px, t, n, lo, cols),
        }
    }
}

/// The one-sided PSD of every output at the node pair of `x` (the two tracks' right-hand
/// sides, the delay folded in, at ω = `w[g]`): [`super::Response::output_psds`]' values bit
/// for bit. After the solve the outputs are projected with the lanes and the outputs
/// exchanged (each lane's fifteen outputs in two registers, the same sums over the states in
/// the same order), so that the feedthrough and the PSD run on all outputs at once instead of
/// one output's lanes at a time.
///
/// # Safety
/// The CPU must support AVX-512F, and `x` must hold at least n rows.
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn psds8(
    resp: &Response,
    w: &[f64; 2],
    e: &[(f64, f64); 2],
    gq: [f64; 2],
    coh: [f64; 2],
    x: &mut [[f64; 8]],
) -> [[f64; N_OUT_CL]; 2] {
    let n = resp.zb[0].len();
    assert!(x.len() >= n, "psds8: x must hold n rows");
    const _: () = assert!(N_OUT_CL > 8 && N_OUT_CL <= 16);
    const TAIL: __mmask8 = ((1u32 << (N_OUT_CL - 8)) - 1) as __mmask8;
    let px = x.as_mut_ptr() as *mut f64;
    back_substitute(resp, w, px);
    // y[l] = Σ_r (C Z)[·, r] x_r[l]: lane l's outputs 0..8 and 8..N_OUT_CL.
    let mut y = [[_mm512_setzero_pd(); 2]; 8];
    for (r, cr) in resp.cz.iter().enumerate().take(n) {
        let c0 = _mm512_loadu_pd(cr.as_ptr());
        let c1 = _mm512_maskz_loadu_pd(TAIL, cr.as_ptr().add(8));
        let xr = &x[r];
        for (l, yl) in y.iter_mut().enumerate() {
            let v = _mm512_set1_pd(xr[l]);
            yl[0] = _mm512_add_pd(yl[0], _mm512_mul_pd(c0, v));
            yl[1] = _mm512_add_pd(yl[1], _mm512_mul_pd(c1, v));
        }
    }
    let mut out = [[0.0f64; N_OUT_CL]; 2];
    for g in 0..2 {
        let (dc, ds) = e[g];
        let (dc, ds) = (_mm512_set1_pd(dc), _mm512_set1_pd(ds));
        let (gq, coh2) = (_mm512_set1_pd(gq[g]), _mm512_set1_pd(2.0 * coh[g]));
        let mut p = [0.0f64; 16];
        for h in 0..2 {
            let d = &resp.dt[h];
            let (d0, d1) = (
                _mm512_loadu_pd(d[0].as_ptr()),
                _mm512_loadu_pd(d[1].as_ptr()),
            );
            let (d2, d3) = (
                _mm512_loadu_pd(d[2].as_ptr()),
                _mm512_loadu_pd(d[3].as_ptr()),
            );
            // y_j += D_j (q1 + q3 delayed, q2 + q4 delayed).
            let lr = _mm512_add_pd(y[4 * g][h], _mm512_add_pd(d0, _mm512_mul_pd(dc, d2)));
            let li = _mm512_add_pd(y[4 * g + 1][h], _mm512_mul_pd(ds, d2));
            let rr = _mm512_add_pd(y[4 * g + 2][h], _mm512_add_pd(d1, _mm512_mul_pd(dc, d3)));
            let ri = _mm512_add_pd(y[4 * g + 3][h], _mm512_mul_pd(ds, d3));
            // g (lr² + li² + rr² + ri² + 2γ (lr rr + li ri)), summed left to right.
            let sq = _mm512_add_pd(
                _mm512_add_pd(
                    _mm512_add_pd(_mm512_mul_pd(lr, lr), _mm512_mul_pd(li, li)),
                    _mm512_mul_pd(rr, rr),
                ),
                _mm512_mul_pd(ri, ri),
            );
            let cross = _mm512_add_pd(_mm512_mul_pd(lr, rr), _mm512_mul_pd(li, ri));
            let v = _mm512_mul_pd(gq, _mm512_add_pd(sq, _mm512_mul_pd(coh2, cross)));
            _mm512_storeu_pd(p.as_mut_ptr().add(8 * h), v);
        }
        out[g].copy_from_slice(&p[..N_OUT_CL]);
    }
    out
}

/// x_i += Σ_c T[i, cols[c]] x_{cols[c]} for the rows i < `lo`, the columns in the order given.
#[inline]
#[target_feature(enable = "avx512f")]
unsafe fn update_above<const C: usize>(
    px: *mut f64,
    t: &[f64],
    n: usize,
    lo: usize,
    cols: [usize; C],
) {
    let mut xc = [_mm512_setzero_pd(); C];
    for (v, &col) in xc.iter_mut().zip(&cols) {
        *v = load(px, col);
    }
    for i in 0..lo {
        let mut xi = load(px, i);
        for (v, &col) in xc.iter().zip(&cols) {
            xi = axpy(xi, t[i + col * n], *v);
        }
        store(px, i, xi);
    }
}

/// The diagonal block at row `k` (size 1 or 2) of (jωI − T) x = r, in place, given its
/// [`super::block_scalars`]: the portable `solve_block`'s lane operations in the same order.
#[inline]
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
unsafe fn solve_block(
    t: &[f64],
    n: usize,
    w: &[f64; 2],
    (p, q): ([f64; 2], [f64; 2]),
    px: *mut f64,
    k: usize,
    size: usize,
) {
    let (pl, ql) = (groups(p), signed(q));
    if size == 1 {
        let r = load(px, k);
        store(
            px,
            k,
            _mm512_add_pd(_mm512_mul_pd(r, pl), _mm512_mul_pd(swap(r), ql)),
        );
    } else {
        let (a, c) = (t[k + k * n], t[k + 1 + k * n]);
        let (b, d) = (t[k + (k + 1) * n], t[k + 1 + (k + 1) * n]);
        let wl = signed(*w);
        let (r0, r1) = (load(px, k), load(px, k + 1));
        let (s0, s1) = (swap(r0), swap(r1));
        // n0 = (−d r0 + s0 w) + b r1.
        let n0 = _mm512_add_pd(
            _mm512_add_pd(_mm512_mul_pd(_mm512_set1_pd(-d), r0), _mm512_mul_pd(s0, wl)),
            _mm512_mul_pd(_mm512_set1_pd(b), r1),
        );
        // n1 = (c r0 + second) + third: (−a r1, s1 w) in the real lanes, swapped in the
        // imaginary ones.
        let (t1, t2) = (_mm512_mul_pd(_mm512_set1_pd(-a), r1), _mm512_mul_pd(s1, wl));
        let second = _mm512_mask_blend_pd(IM, t1, t2);
        let third = _mm512_mask_blend_pd(IM, t2, t1);
        let n1 = _mm512_add_pd(
            _mm512_add_pd(_mm512_mul_pd(_mm512_set1_pd(c), r0), second),
            third,
        );
        let (m0, m1) = (swap(n0), swap(n1));
        store(
            px,
            k,
            _mm512_add_pd(_mm512_mul_pd(n0, pl), _mm512_mul_pd(m0, ql)),
        );
        store(
            px,
            k + 1,
            _mm512_add_pd(_mm512_mul_pd(n1, pl), _mm512_mul_pd(m1, ql)),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::super::{stable_schur, Response};
    use crate::closed_loop::ClosedLoop;
    use crate::config::{Config, EvaluatorKind, ScenarioKind};
    use crate::evaluator::Evaluator;
    use crate::linalg::test_rng::lcg;

    /// The AVX-512 solve against the portable eight-lane solve, bit for bit, on box-drawn
    /// closed loops (1 × 1 and 2 × 2 blocks, panels as the greedy packing makes them), frequencies from 10⁻³ to
    /// 10⁴ Hz and on the resonances, and right-hand sides with every lane different (so that a
    /// lane swapped or a term taken in another order would show); and the node pair's PSDs
    /// ([`super::psds8`], outputs and lanes exchanged) against the portable `output_psds`.
    #[test]
    fn the_avx512_solve_is_the_portable_one_bit_for_bit() {
        if !crate::linalg::dense::simd::wide() {
            eprintln!("no AVX-512F on this CPU: nothing to compare");
            return;
        }
        let cfg = Config::default();
        let ev = Evaluator::new(&cfg, EvaluatorKind::Stationary, ScenarioKind::Random).unwrap();
        let crate::evaluator::Response::Stationary(grid) = &ev.nominal().response else {
            unreachable!("a stationary evaluator")
        };
        let spec = &grid.spectrum;
        let mut seed = 8u64;
        let (mut loops, mut solves, mut pairs) = (0, 0, 0);
        while loops < 40 {
            let w: crate::control::Weights =
                std::array::from_fn(|_| 10f64.powf(15.0 * (lcg(&mut seed) + 0.5)));
            let Ok(sol) = ev.lqr(&w) else { continue };
            let cl = ClosedLoop::new(&ev.plant, &sol.k);
            let Ok((sch, poles)) = stable_schur(&cl) else {
                continue;
            };
            loops += 1;
            let mut resp = Response::new(&cl, &sch, spec.delay());
            assert!(resp.zmm, "the wide kernels are allowed here");
            pairs += resp.blocks.iter().filter(|b| b.1 == 2).count();
            let mut freqs: Vec<f64> = (0..8).map(|i| 10f64.powf(-3.0 + i as f64)).collect();
            freqs.extend(
                poles
                    .iter()
                    .map(|p| p.1.abs() / (2.0 * std::f64::consts::PI)),
            );
            for pair in freqs.chunks(2) {
                let w = [pair[0], *pair.get(1).unwrap_or(&0.37)]
                    .map(|f| 2.0 * std::f64::consts::PI * f);
                let rhs: Vec<[f64; 8]> = (0..cl.n_x())
                    .map(|_| {
                        std::array::from_fn(|_| lcg(&mut seed) * 10f64.powf(4.0 * lcg(&mut seed)))
                    })
                    .collect();
                let (mut a, mut b) = (rhs.clone(), rhs);
                let portable = resp.respond_lanes::<8, 2>(&w, &mut a);
                // SAFETY: the CPU has AVX-512F (checked above); `b` holds n rows.
                let wide = unsafe { super::respond8(&resp, &w, &mut b) };
                let bits =
                    |y: &[[f64; 8]]| y.iter().flatten().map(|v| v.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&portable), bits(&wide), "outputs at ω = {w:?}");
                assert_eq!(bits(&a), bits(&b), "states at ω = {w:?}");
                let f = w.map(|w| w / (2.0 * std::f64::consts::PI));
                let psd = |resp: &Response, x: &mut Vec<[f64; 8]>| {
                    let p = resp.output_psds(f, spec, x);
                    p.iter().flatten().map(|v| v.to_bits()).collect::<Vec<_>>()
                };
                let wide = psd(&resp, &mut a);
                resp.zmm = false;
                let portable = psd(&resp, &mut a);
                resp.zmm = true;
                assert_eq!(portable, wide, "PSDs at f = {f:?}");
                solves += 1;
            }
        }
        assert!(pairs > 100, "the draws have 2 × 2 blocks: {pairs}");
        eprintln!(
            "{loops} closed loops, {solves} eight-lane solves, {pairs} 2 × 2 blocks: the same bits"
        );
    }
}
