//! Reflectors, rotations and norms: the BLAS/LAPACK helpers of the Schur routines (`dlarfg`,
//! `dlartg`, and applying them to rows and columns).

#![allow(clippy::needless_range_loop)]

use super::*;
pub(super) use crate::linalg::dense::nrm2;

// ---------------------------------------------------------------------------
// Small BLAS/LAPACK helpers
// ---------------------------------------------------------------------------

/// Fortran `SIGN(a, b)`: `|a|` with the sign of `b`.
#[inline]
pub(super) fn sign(a: f64, b: f64) -> f64 {
    a.abs().copysign(b)
}

/// `sqrt(a² + b²)` without overflow or harmful underflow: the plain formula when both
/// magnitudes lie where their squares are exact enough and finite (the usual case, several
/// times cheaper than libm's `hypot`), `hypot` otherwise. Within one ulp of `hypot`.
#[inline]
pub(super) fn safe_hypot(a: f64, b: f64) -> f64 {
    // 2^-500 and 2^500: squares (if not zero) and their sum neither underflow nor overflow.
    const LO: f64 = 3.054936363499605e-151;
    const HI: f64 = 3.273390607896142e150;
    let ok = |v: f64| v < HI && (v > LO || v == 0.0);
    if ok(a.abs()) && ok(b.abs()) {
        (a * a + b * b).sqrt()
    } else {
        crate::math::hypot(a, b)
    }
}

/// Port of `dlarfg`: generates an elementary reflector
/// `H = I - tau [1; v] [1; v]ᵀ` with `H [alpha; x] = [beta; 0]`.
/// `x` is overwritten by `v`; returns `(beta, tau)`. Rescales tiny vectors
/// exactly like LAPACK so that `beta` keeps full accuracy.
pub(super) fn larfg(alpha: f64, x: &mut [f64]) -> (f64, f64) {
    if x.is_empty() {
        return (alpha, 0.0);
    }
    // Fast path (the usual case): ‖(alpha, x)‖ from one square root when neither the sum of
    // squares nor alpha² can overflow or underflow; otherwise LAPACK's scaled computation.
    {
        const SAFE_LO: f64 = f64::MIN_POSITIVE / f64::EPSILON * 64.0;
        const HI: f64 = 3.273390607896142e150; // 2^500
        const LO: f64 = 3.054936363499605e-151; // 2^-500
        let ssq = dot(x, x);
        let aa = alpha.abs();
        if (SAFE_LO..HI).contains(&ssq) && aa < HI && (aa > LO || aa == 0.0) {
            let beta = -sign((alpha * alpha + ssq).sqrt(), alpha);
            let tau = (beta - alpha) / beta;
            let scal = 1.0 / (alpha - beta);
            x.iter_mut().for_each(|v| *v *= scal);
            return (beta, tau);
        }
    }
    let mut xnorm = nrm2(x);
    if xnorm == 0.0 {
        return (alpha, 0.0);
    }
    let mut alpha = alpha;
    let mut beta = -sign(safe_hypot(alpha, xnorm), alpha);
    let safmin = SAFMIN / EPS_HALF;
    let rsafmn = 1.0 / safmin;
    let mut knt = 0;
    if beta.abs() < safmin {
        loop {
            knt += 1;
            x.iter_mut().for_each(|v| *v *= rsafmn);
            beta *= rsafmn;
            alpha *= rsafmn;
            if !(beta.abs() < safmin && knt < 20) {
                break;
            }
        }
        xnorm = nrm2(x);
        beta = -sign(safe_hypot(alpha, xnorm), alpha);
    }
    let tau = (beta - alpha) / beta;
    let scal = 1.0 / (alpha - beta);
    x.iter_mut().for_each(|v| *v *= scal);
    for _ in 0..knt {
        beta *= safmin;
    }
    (beta, tau)
}

/// Port of `dlartg` (LAPACK 3.10, safe scaling): returns `(c, s, r)` with
/// `[c s; -s c] [f; g] = [r; 0]`.
pub(super) fn lartg(f: f64, g: f64) -> (f64, f64, f64) {
    let safmax = 1.0 / SAFMIN;
    let rtmin = SAFMIN.sqrt();
    let rtmax = (safmax / 2.0).sqrt();
    if g == 0.0 {
        (1.0, 0.0, f)
    } else if f == 0.0 {
        (0.0, sign(1.0, g), g.abs())
    } else {
        let f1 = f.abs();
        let g1 = g.abs();
        if f1 > rtmin && f1 < rtmax && g1 > rtmin && g1 < rtmax {
            let d = (f * f + g * g).sqrt();
            let c = f1 / d;
            let r = sign(d, f);
            (c, g / r, r)
        } else {
            let u = SAFMIN.max(f1).max(g1).min(safmax);
            let fs = f / u;
            let gs = g / u;
            let d = (fs * fs + gs * gs).sqrt();
            let c = fs.abs() / d;
            let r = sign(d, f);
            (c, gs / r, r * u)
        }
    }
}

/// `drot` on two rows `r1`, `r2` of a column-major matrix with leading
/// dimension `ld`, over columns `cols`: `x ← c x + s y`, `y ← c y − s x`.
pub(super) fn rot_rows(
    m: &mut [f64],
    ld: usize,
    r1: usize,
    r2: usize,
    cols: std::ops::Range<usize>,
    c: f64,
    s: f64,
) {
    for j in cols {
        let x = m[r1 + j * ld];
        let y = m[r2 + j * ld];
        m[r1 + j * ld] = c * x + s * y;
        m[r2 + j * ld] = c * y - s * x;
    }
}

/// `drot` on two columns `c1 < c2` over rows `0..nrows`.
pub(super) fn rot_cols(
    m: &mut [f64],
    ld: usize,
    c1: usize,
    c2: usize,
    nrows: usize,
    c: f64,
    s: f64,
) {
    debug_assert!(c1 < c2);
    let (a, b) = m.split_at_mut(c2 * ld);
    let x = &mut a[c1 * ld..c1 * ld + nrows];
    let y = &mut b[..nrows];
    for (xi, yi) in x.iter_mut().zip(y.iter_mut()) {
        let tx = *xi;
        let ty = *yi;
        *xi = c * tx + s * ty;
        *yi = c * ty - s * tx;
    }
}

/// `dlarfx('L')`: `C ← (I − tau v vᵀ) C` for the block of rows
/// `r0 .. r0 + v.len()` and columns `c0 .. c0 + ncols`.
pub(super) fn larfx_left(
    m: &mut [f64],
    ld: usize,
    r0: usize,
    c0: usize,
    ncols: usize,
    v: &[f64],
    tau: f64,
) {
    if tau == 0.0 {
        return;
    }
    for j in c0..c0 + ncols {
        let col = &mut m[j * ld + r0..j * ld + r0 + v.len()];
        let s = dot(col, v) * tau;
        axpy(-s, v, col);
    }
}

/// `dlarfx('R')` for a reflector of order 3: `C ← C (I − tau v vᵀ)` for rows
/// `0 .. nrows` and columns `c0 .. c0 + 3`.
pub(super) fn larfx_right3(
    m: &mut [f64],
    ld: usize,
    nrows: usize,
    c0: usize,
    v: &[f64; 3],
    tau: f64,
) {
    if tau == 0.0 {
        return;
    }
    let (c0s, c1s, c2s) = three_cols(m, ld, c0, nrows);
    let (t1, t2, t3) = (tau * v[0], tau * v[1], tau * v[2]);
    for ((x, y), w) in c0s.iter_mut().zip(c1s.iter_mut()).zip(c2s.iter_mut()) {
        let sum = v[0] * *x + v[1] * *y + v[2] * *w;
        *x -= sum * t1;
        *y -= sum * t2;
        *w -= sum * t3;
    }
}

/// Disjoint mutable views of rows `0..nrows` of columns `k, k+1, k+2`.
#[inline(always)]
pub(super) fn three_cols(
    m: &mut [f64],
    ld: usize,
    k: usize,
    nrows: usize,
) -> (&mut [f64], &mut [f64], &mut [f64]) {
    let blk = &mut m[k * ld..k * ld + 2 * ld + nrows];
    let (a, rest) = blk.split_at_mut(ld);
    let (b, c) = rest.split_at_mut(ld);
    (&mut a[..nrows], &mut b[..nrows], &mut c[..nrows])
}

/// Disjoint mutable views of rows `0..nrows` of columns `k, k+1`.
#[inline(always)]
pub(super) fn two_cols(
    m: &mut [f64],
    ld: usize,
    k: usize,
    nrows: usize,
) -> (&mut [f64], &mut [f64]) {
    let blk = &mut m[k * ld..k * ld + ld + nrows];
    let (a, b) = blk.split_at_mut(ld);
    (&mut a[..nrows], &mut b[..nrows])
}
