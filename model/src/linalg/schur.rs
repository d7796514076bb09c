//! Real Schur decomposition with eigenvalue reordering (std only).
//!
//! This module is a faithful, unblocked port of the LAPACK routines that
//! LAPACK's own `dgees`/`dtrsen` drivers use, specialised to the case
//! "compute T and Z for the whole matrix":
//!
//! | function here          | LAPACK model                         |
//! |------------------------|--------------------------------------|
//! | [`hessenberg`]         | `dgehd2` + `dorg2r` (via `dorghr`)   |
//! | `lahqr`                | `dlahqr` (WANTT = WANTZ = true)      |
//! | `lanv2`                | `dlanv2`                             |
//! | `larfg`                | `dlarfg`                             |
//! | `lartg`                | `dlartg` (LAPACK 3.10 safe-scaling)  |
//! | `lasy2`                | `dlasy2` (no transposes)             |
//! | `laexc`                | `dlaexc`                             |
//! | `trexc_up`             | `dtrexc` (upward moves only)         |
//! | [`RealSchur::reorder`] | `dtrsen` (JOB = 'N', COMPQ = 'V')    |
//! | [`real_schur`]         | `dgees` scaling + the above          |
//!
//! All matrices are dense, square and stored column-major: element `(i, j)`
//! of an `n × n` matrix lives at index `i + j * n`.
//!
//! The routines never panic on finite input of the right length, and every
//! loop is bounded (the QR iteration by LAPACK's `30 * max(10, n)` sweeps per
//! deflation), so there are no infinite loops either.
#![allow(clippy::needless_range_loop)]

use super::dense::{axpy, dot};

/// `dlamch('P')`: relative machine precision times the base (2^-52).
const ULP: f64 = f64::EPSILON;
/// `dlamch('E')`: unit roundoff (2^-53).
const EPS_HALF: f64 = f64::EPSILON * 0.5;
/// `dlamch('S')`: safe minimum, 1/SAFMIN does not overflow (2^-1022).
const SAFMIN: f64 = f64::MIN_POSITIVE;

/// Errors reported by [`real_schur`] and [`RealSchur::reorder`].
#[derive(Debug, Clone, PartialEq)]
pub enum SchurError {
    /// The QR iteration did not converge within LAPACK's iteration budget.
    /// `index` is the 0-based last row of the still unreduced active block;
    /// eigenvalues `index + 1 .. n` had converged (LAPACK's `INFO = index + 1`).
    NoConvergence { index: usize },
    /// A swap of adjacent diagonal blocks failed `dlaexc`'s stability test
    /// (the blocks have too close eigenvalues). `at` is the 0-based start
    /// row of the block that was being moved. The Schur form stored in the
    /// [`RealSchur`] is still valid (only partially reordered).
    SwapRejected { at: usize },
    /// The input contains NaN or ±Inf (also returned when the Schur form of a
    /// finite matrix would overflow after undoing the `dgees` scaling).
    NotFinite,
    /// `n == 0`.
    Empty,
    /// The input slice does not have `n * n` elements.
    DimensionMismatch { expected: usize, got: usize },
}

impl std::fmt::Display for SchurError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SchurError::NoConvergence { index } => {
                write!(f, "QR iteration failed to converge (row {index})")
            }
            SchurError::SwapRejected { at } => {
                write!(f, "Schur block swap rejected as ill-conditioned (row {at})")
            }
            SchurError::NotFinite => write!(f, "matrix contains NaN or infinite entries"),
            SchurError::Empty => write!(f, "empty matrix"),
            SchurError::DimensionMismatch { expected, got } => {
                write!(f, "expected {expected} matrix entries, got {got}")
            }
        }
    }
}

impl std::error::Error for SchurError {}

/// Real Schur form `A = Z T Zᵀ`: `Z` orthogonal, `T` upper quasi-triangular
/// with 1×1 blocks and 2×2 blocks in LAPACK standard form
/// (`T[k,k] == T[k+1,k+1]`, `T[k,k+1] * T[k+1,k] < 0`), both column-major.
#[derive(Debug, Clone, PartialEq)]
pub struct RealSchur {
    pub n: usize,
    pub t: Vec<f64>,
    pub z: Vec<f64>,
}

// ---------------------------------------------------------------------------
// Small BLAS/LAPACK helpers
// ---------------------------------------------------------------------------

/// Fortran `SIGN(a, b)`: `|a|` with the sign of `b`.
#[inline]
fn sign(a: f64, b: f64) -> f64 {
    a.abs().copysign(b)
}

/// Euclidean norm that neither overflows nor loses accuracy to underflow
/// (`dnrm2`). Plain sum of squares when that is safe, the classic
/// scale/sum-of-squares recurrence otherwise.
fn nrm2(x: &[f64]) -> f64 {
    let ssq: f64 = x.iter().map(|v| v * v).sum();
    // Below this, squares of small entries may have underflowed.
    const SAFE_LO: f64 = f64::MIN_POSITIVE / f64::EPSILON * 64.0;
    if ssq.is_finite() && ssq >= SAFE_LO {
        return ssq.sqrt();
    }
    let mut scale = 0.0f64;
    let mut sum = 1.0f64;
    for &v in x {
        if v != 0.0 {
            let a = v.abs();
            if scale < a {
                let r = scale / a;
                sum = 1.0 + sum * r * r;
                scale = a;
            } else {
                let r = a / scale;
                sum += r * r;
            }
        }
    }
    scale * sum.sqrt()
}

/// `sqrt(a² + b²)` without overflow or harmful underflow: the plain formula when both
/// magnitudes lie where their squares are exact enough and finite (the usual case, several
/// times cheaper than libm's `hypot`), `hypot` otherwise. Within one ulp of `hypot`.
#[inline]
fn safe_hypot(a: f64, b: f64) -> f64 {
    // 2^-500 and 2^500: squares (if not zero) and their sum neither underflow nor overflow.
    const LO: f64 = 3.054936363499605e-151;
    const HI: f64 = 3.273390607896142e150;
    let ok = |v: f64| v < HI && (v > LO || v == 0.0);
    if ok(a.abs()) && ok(b.abs()) {
        (a * a + b * b).sqrt()
    } else {
        a.hypot(b)
    }
}

/// Port of `dlarfg`: generates an elementary reflector
/// `H = I - tau [1; v] [1; v]ᵀ` with `H [alpha; x] = [beta; 0]`.
/// `x` is overwritten by `v`; returns `(beta, tau)`. Rescales tiny vectors
/// exactly like LAPACK so that `beta` keeps full accuracy.
fn larfg(alpha: f64, x: &mut [f64]) -> (f64, f64) {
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
fn lartg(f: f64, g: f64) -> (f64, f64, f64) {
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
fn rot_rows(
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
fn rot_cols(m: &mut [f64], ld: usize, c1: usize, c2: usize, nrows: usize, c: f64, s: f64) {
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
fn larfx_left(m: &mut [f64], ld: usize, r0: usize, c0: usize, ncols: usize, v: &[f64], tau: f64) {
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
fn larfx_right3(m: &mut [f64], ld: usize, nrows: usize, c0: usize, v: &[f64; 3], tau: f64) {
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
fn three_cols(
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
fn two_cols(m: &mut [f64], ld: usize, k: usize, nrows: usize) -> (&mut [f64], &mut [f64]) {
    let blk = &mut m[k * ld..k * ld + ld + nrows];
    let (a, b) = blk.split_at_mut(ld);
    (&mut a[..nrows], &mut b[..nrows])
}

// ---------------------------------------------------------------------------
// Hessenberg reduction
// ---------------------------------------------------------------------------

/// Householder reduction to upper Hessenberg form, `A = Q H Qᵀ`
/// (unblocked `dgehd2`, then `Q` formed by backward accumulation as in
/// `dorghr`/`dorg2r`, which costs 4/3 n³ instead of 2 n³).
///
/// Returns `(H, Q)`, column-major, with exact zeros below the subdiagonal.
///
/// # Panics
/// If `a.len() != n * n` (a programming error; [`real_schur`] checks this
/// and returns an error instead).
pub fn hessenberg(a: &[f64], n: usize) -> (Vec<f64>, Vec<f64>) {
    hessenberg_impl(a, n, true)
}

/// [`hessenberg`]; with `want_q = false` the returned `Q` is empty (not formed).
fn hessenberg_impl(a: &[f64], n: usize, want_q: bool) -> (Vec<f64>, Vec<f64>) {
    assert_eq!(a.len(), n * n, "hessenberg: a.len() must be n*n");
    let mut h = a.to_vec();
    let mut q = Vec::new();
    if want_q {
        q = vec![0.0; n * n];
        for i in 0..n {
            q[i + i * n] = 1.0;
        }
    }
    if n < 3 {
        return (h, q);
    }
    let mut taus = vec![0.0; n - 2];
    let mut v = vec![0.0; n];
    let mut w = vec![0.0; n];
    for i in 0..n - 2 {
        // Reflector annihilating H(i+2.., i); v = [1; H(i+2.., i)] stored in place.
        let tau = {
            let col = &mut h[i * n + i + 1..(i + 1) * n];
            let (alpha, x) = col.split_first_mut().expect("non-empty");
            let (beta, tau) = larfg(*alpha, x);
            *alpha = beta;
            tau
        };
        taus[i] = tau;
        if tau == 0.0 {
            continue;
        }
        let m = n - i - 1;
        v[0] = 1.0;
        v[1..m].copy_from_slice(&h[i * n + i + 2..(i + 1) * n]);
        let v = &v[..m];
        // Right: H(0..n, i+1..n) ← H (I − tau v vᵀ); w = H v via column axpys.
        w.iter_mut().for_each(|x| *x = 0.0);
        for (k, &vk) in v.iter().enumerate() {
            axpy(vk, &h[(i + 1 + k) * n..(i + 2 + k) * n], &mut w);
        }
        for (k, &vk) in v.iter().enumerate() {
            axpy(-(tau * vk), &w, &mut h[(i + 1 + k) * n..(i + 2 + k) * n]);
        }
        // Left: H(i+1..n, i+1..n) ← (I − tau v vᵀ) H.
        larfx_left(&mut h, n, i + 1, i + 1, m, v, tau);
    }
    // Q = H_0 H_1 ... H_{n-3}, accumulated from the back so that each
    // reflector only touches the trailing block it acts on.
    for i in (0..n - 2).rev() {
        let tau = taus[i];
        if tau == 0.0 || !want_q {
            continue;
        }
        let m = n - i - 1;
        v[0] = 1.0;
        v[1..m].copy_from_slice(&h[i * n + i + 2..(i + 1) * n]);
        larfx_left(&mut q, n, i + 1, i + 1, m, &v[..m], tau);
    }
    for j in 0..n {
        for r in j + 2..n {
            h[r + j * n] = 0.0;
        }
    }
    (h, q)
}

// ---------------------------------------------------------------------------
// dlanv2
// ---------------------------------------------------------------------------

/// Result of [`lanv2`]: the standardised block, its eigenvalues and the
/// rotation.
struct Lanv2 {
    a: f64,
    b: f64,
    c: f64,
    d: f64,
    rt1r: f64,
    rt1i: f64,
    rt2r: f64,
    rt2i: f64,
    cs: f64,
    sn: f64,
}

/// Port of `dlanv2` (LAPACK ≥ 3.9 version with the scaling loop): Schur
/// factorisation of a real 2×2 non-symmetric matrix in standardised form,
/// `[a b; c d] = [cs −sn; sn cs] [aa bb; cc dd] [cs sn; −sn cs]`, where either
/// `cc = 0` (real eigenvalues) or `aa = dd` and `bb·cc < 0` (complex pair).
fn lanv2(a: f64, b: f64, c: f64, d: f64) -> Lanv2 {
    const MULTPL: f64 = 4.0;
    let eps = ULP;
    // SAFMN2 = base^int(log(safmin/eps)/log(base)/2) = 2^-485.
    let safmn2 = 2f64.powi(((SAFMIN / eps).log2() / 2.0) as i32);
    let safmx2 = 1.0 / safmn2;
    let (mut a, mut b, mut c, mut d) = (a, b, c, d);
    let (cs, sn);
    if c == 0.0 {
        cs = 1.0;
        sn = 0.0;
    } else if b == 0.0 {
        // Swap rows and columns.
        cs = 0.0;
        sn = 1.0;
        std::mem::swap(&mut a, &mut d);
        b = -c;
        c = 0.0;
    } else if (a - d) == 0.0 && sign(1.0, b) != sign(1.0, c) {
        cs = 1.0;
        sn = 0.0;
    } else {
        let mut temp = a - d;
        let mut p = 0.5 * temp;
        let bcmax = b.abs().max(c.abs());
        let bcmis = b.abs().min(c.abs()) * sign(1.0, b) * sign(1.0, c);
        let mut scale = p.abs().max(bcmax);
        let mut z = (p / scale) * p + (bcmax / scale) * bcmis;
        // If z is of the order of the machine accuracy, postpone the
        // decision on the nature of the eigenvalues.
        if z >= MULTPL * eps {
            // Real eigenvalues: compute a and d.
            z = p + sign(scale.sqrt() * z.sqrt(), p);
            a = d + z;
            d -= (bcmax / z) * bcmis;
            let tau = c.hypot(z);
            cs = z / tau;
            sn = c / tau;
            b -= c;
            c = 0.0;
        } else {
            // Complex eigenvalues, or real (almost) equal eigenvalues:
            // make the diagonal elements equal.
            let mut count = 0;
            let mut sigma = b + c;
            loop {
                count += 1;
                scale = temp.abs().max(sigma.abs());
                if scale >= safmx2 {
                    sigma *= safmn2;
                    temp *= safmn2;
                    if count <= 20 {
                        continue;
                    }
                }
                if scale <= safmn2 {
                    sigma *= safmx2;
                    temp *= safmx2;
                    if count <= 20 {
                        continue;
                    }
                }
                break;
            }
            p = 0.5 * temp;
            let mut tau = sigma.hypot(temp);
            let mut cs1 = (0.5 * (1.0 + sigma.abs() / tau)).sqrt();
            let mut sn1 = -(p / (tau * cs1)) * sign(1.0, sigma);
            // [aa bb; cc dd] = [a b; c d] [cs1 −sn1; sn1 cs1]
            let aa = a * cs1 + b * sn1;
            let bb = -a * sn1 + b * cs1;
            let cc = c * cs1 + d * sn1;
            let dd = -c * sn1 + d * cs1;
            // [a b; c d] = [cs1 sn1; −sn1 cs1] [aa bb; cc dd]
            a = aa * cs1 + cc * sn1;
            b = bb * cs1 + dd * sn1;
            c = -aa * sn1 + cc * cs1;
            d = -bb * sn1 + dd * cs1;
            temp = 0.5 * (a + d);
            a = temp;
            d = temp;
            if c != 0.0 {
                if b != 0.0 {
                    if sign(1.0, b) == sign(1.0, c) {
                        // Real eigenvalues: reduce to upper triangular form.
                        let sab = b.abs().sqrt();
                        let sac = c.abs().sqrt();
                        p = sign(sab * sac, c);
                        tau = 1.0 / (b + c).abs().sqrt();
                        a = temp + p;
                        d = temp - p;
                        b -= c;
                        c = 0.0;
                        let cs2 = sab * tau;
                        let sn2 = sac * tau;
                        let t = cs1 * cs2 - sn1 * sn2;
                        sn1 = cs1 * sn2 + sn1 * cs2;
                        cs1 = t;
                    }
                } else {
                    b = -c;
                    c = 0.0;
                    let t = cs1;
                    cs1 = -sn1;
                    sn1 = t;
                }
            }
            cs = cs1;
            sn = sn1;
        }
    }
    let (rt1i, rt2i) = if c == 0.0 {
        (0.0, 0.0)
    } else {
        let im = b.abs().sqrt() * c.abs().sqrt();
        (im, -im)
    };
    Lanv2 {
        a,
        b,
        c,
        d,
        rt1r: a,
        rt1i,
        rt2r: d,
        rt2i,
        cs,
        sn,
    }
}

/// Standardise the 2×2 diagonal block starting at `j` of the quasi-triangular
/// `t` with `dlanv2` and apply the rotation to the rest of `t` and to `z`
/// (the tail of `dlahqr` and of `dlaexc`).
fn standardize_block(t: &mut [f64], z: &mut [f64], n: usize, j: usize) {
    let r = lanv2(
        t[j + j * n],
        t[j + (j + 1) * n],
        t[j + 1 + j * n],
        t[j + 1 + (j + 1) * n],
    );
    t[j + j * n] = r.a;
    t[j + (j + 1) * n] = r.b;
    t[j + 1 + j * n] = r.c;
    t[j + 1 + (j + 1) * n] = r.d;
    if j + 2 < n {
        rot_rows(t, n, j, j + 1, j + 2..n, r.cs, r.sn);
    }
    rot_cols(t, n, j, j + 1, j, r.cs, r.sn);
    rot_cols(z, n, j, j + 1, n, r.cs, r.sn);
    let _ = (r.rt1r, r.rt1i, r.rt2r, r.rt2i);
}

// ---------------------------------------------------------------------------
// dlahqr
// ---------------------------------------------------------------------------

/// Port of `dlahqr` with WANTT = WANTZ = true, ILO = 1, IHI = N: Francis
/// double-shift implicit QR on the upper Hessenberg `h`, accumulating the
/// transformations into `z`. On success `h` holds the real Schur form with
/// standardised 2×2 blocks. On failure returns the 0-based index `i` of the
/// last row of the unconverged active block.
///
/// Kept from LAPACK: the Ahues–Kressner/Tisseur "conservative" small
/// subdiagonal test, the search for two consecutive small subdiagonals to
/// start the bulge early, exceptional shifts after 10 (top-based) and 20
/// (bottom-based) iterations without deflation, the underflow-safe
/// `H(K,K-1)*(1-T1)` update and the iteration budget `30*max(10,NH)` per
/// deflation.
///
/// With `want = false` (LAPACK's WANTT = WANTZ = false) only the eigenvalues are wanted: the
/// transformations are applied to the active block alone, `z` is not referenced, and on success
/// only the diagonal blocks of `h` are meaningful (2×2 blocks standardised).
fn lahqr(n: usize, h: &mut [f64], z: &mut [f64], want: bool) -> Result<(), usize> {
    const DAT1: f64 = 3.0 / 4.0;
    const DAT2: f64 = -0.4375;
    const KEXSH: usize = 10;
    if n <= 1 {
        return Ok(());
    }
    // Clear out the trash.
    for j in 0..n.saturating_sub(3) {
        h[j + 2 + j * n] = 0.0;
        h[j + 3 + j * n] = 0.0;
    }
    if n >= 3 {
        h[(n - 1) + (n - 3) * n] = 0.0;
    }
    let nh = n;
    let smlnum = SAFMIN * (nh as f64 / ULP);
    let itmax = 30 * nh.max(10);
    let mut kdefl = 0usize;
    let idx = |r: usize, c: usize| r + c * n;

    let mut i = n - 1;
    loop {
        let mut l = 0usize;
        let mut converged = false;
        for _its in 0..=itmax {
            // Look for a single small subdiagonal element.
            let mut k = i;
            while k > l {
                let hkk1 = h[idx(k, k - 1)].abs();
                if hkk1 <= smlnum {
                    break;
                }
                let mut tst = h[idx(k - 1, k - 1)].abs() + h[idx(k, k)].abs();
                if tst == 0.0 {
                    if k >= 2 {
                        tst += h[idx(k - 1, k - 2)].abs();
                    }
                    if k + 1 < n {
                        tst += h[idx(k + 1, k)].abs();
                    }
                }
                // Conservative small subdiagonal deflation criterion due to
                // Ahues & Kressner (2004).
                if hkk1 <= ULP * tst {
                    let hk1k = h[idx(k - 1, k)].abs();
                    let ab = hkk1.max(hk1k);
                    let ba = hkk1.min(hk1k);
                    let hkk = h[idx(k, k)].abs();
                    let dif = (h[idx(k - 1, k - 1)] - h[idx(k, k)]).abs();
                    let aa = hkk.max(dif);
                    let bb = hkk.min(dif);
                    let s = aa + ab;
                    if ba * (ab / s) <= smlnum.max(ULP * (bb * (aa / s))) {
                        break;
                    }
                }
                k -= 1;
            }
            l = k;
            if l > 0 {
                // H(L,L-1) is negligible.
                h[idx(l, l - 1)] = 0.0;
            }
            // Rows/columns the transformations act on: all of H for the Schur form,
            // the active block alone for eigenvalues only.
            let (i1, i2) = if want { (0, n - 1) } else { (l, i) };
            // Exit if a submatrix of order 1 or 2 has split off.
            if l + 1 >= i {
                converged = true;
                break;
            }
            kdefl += 1;

            // Shifts.
            let (mut h11, mut h12, mut h21, mut h22);
            if kdefl.is_multiple_of(2 * KEXSH) {
                // Exceptional shift (bottom).
                let s = h[idx(i, i - 1)].abs() + h[idx(i - 1, i - 2)].abs();
                h11 = DAT1 * s + h[idx(i, i)];
                h12 = DAT2 * s;
                h21 = s;
                h22 = h11;
            } else if kdefl.is_multiple_of(KEXSH) {
                // Exceptional shift (top).
                let s = h[idx(l + 1, l)].abs() + h[idx(l + 2, l + 1)].abs();
                h11 = DAT1 * s + h[idx(l, l)];
                h12 = DAT2 * s;
                h21 = s;
                h22 = h11;
            } else {
                // Francis double shift (2nd degree generalised Rayleigh quotient).
                h11 = h[idx(i - 1, i - 1)];
                h21 = h[idx(i, i - 1)];
                h12 = h[idx(i - 1, i)];
                h22 = h[idx(i, i)];
            }
            let s = h11.abs() + h12.abs() + h21.abs() + h22.abs();
            let (rt1r, rt1i, rt2r, rt2i);
            if s == 0.0 {
                rt1r = 0.0;
                rt1i = 0.0;
                rt2r = 0.0;
                rt2i = 0.0;
            } else {
                h11 /= s;
                h21 /= s;
                h12 /= s;
                h22 /= s;
                let tr = (h11 + h22) / 2.0;
                let det = (h11 - tr) * (h22 - tr) - h12 * h21;
                let rtdisc = det.abs().sqrt();
                if det >= 0.0 {
                    // Complex conjugate shifts.
                    rt1r = tr * s;
                    rt2r = rt1r;
                    rt1i = rtdisc * s;
                    rt2i = -rt1i;
                } else {
                    // Real shifts (use only one of them, twice).
                    let r1 = tr + rtdisc;
                    let r2 = tr - rtdisc;
                    let r = if (r1 - h22).abs() <= (r2 - h22).abs() {
                        r1
                    } else {
                        r2
                    };
                    rt1r = r * s;
                    rt2r = rt1r;
                    rt1i = 0.0;
                    rt2i = 0.0;
                }
            }

            // Look for two consecutive small subdiagonal elements.
            let mut v = [0.0f64; 3];
            let mut m = i - 2;
            loop {
                let h21s0 = h[idx(m + 1, m)];
                let hmm = h[idx(m, m)];
                let s = (hmm - rt2r).abs() + rt2i.abs() + h21s0.abs();
                let h21s = h21s0 / s;
                v[0] =
                    h21s * h[idx(m, m + 1)] + (hmm - rt1r) * ((hmm - rt2r) / s) - rt1i * (rt2i / s);
                v[1] = h21s * (hmm + h[idx(m + 1, m + 1)] - rt1r - rt2r);
                v[2] = h21s * h[idx(m + 2, m + 1)];
                let s = v[0].abs() + v[1].abs() + v[2].abs();
                if s > 0.0 && s.is_finite() {
                    v.iter_mut().for_each(|x| *x /= s);
                } else {
                    // Cannot happen for an unreduced block barring extreme
                    // underflow; fall back to a harmless (identity) sweep start.
                    v = [1.0, 0.0, 0.0];
                }
                if m == l {
                    break;
                }
                let h00 = h[idx(m, m - 1)].abs() * (v[1].abs() + v[2].abs());
                let h01 = ULP
                    * v[0].abs()
                    * (h[idx(m - 1, m - 1)].abs() + hmm.abs() + h[idx(m + 1, m + 1)].abs());
                if h00 <= h01 {
                    break;
                }
                m -= 1;
            }

            // Double-shift QR step: chase the bulge from row m to row i.
            for k in m..i {
                let nr = 3.min(i - k + 1);
                if k > m {
                    for r in 0..nr {
                        v[r] = h[idx(k + r, k - 1)];
                    }
                }
                let (beta, t1) = larfg(v[0], &mut v[1..nr]);
                v[0] = beta;
                if k > m {
                    h[idx(k, k - 1)] = v[0];
                    h[idx(k + 1, k - 1)] = 0.0;
                    if k + 1 < i {
                        h[idx(k + 2, k - 1)] = 0.0;
                    }
                } else if m > l {
                    // Use this instead of H(K,K-1) = -H(K,K-1) to avoid a bug
                    // when v(2) and v(3) underflow.
                    h[idx(k, k - 1)] *= 1.0 - t1;
                }
                let v2 = v[1];
                let t2 = t1 * v2;
                if nr == 3 {
                    let v3 = v[2];
                    let t3 = t1 * v3;
                    // Apply G from the left to rows k..k+2, columns k..=i2.
                    for col in h.chunks_exact_mut(n).take(i2 + 1).skip(k) {
                        let c = &mut col[k..k + 3];
                        let sum = c[0] + v2 * c[1] + v3 * c[2];
                        c[0] -= sum * t1;
                        c[1] -= sum * t2;
                        c[2] -= sum * t3;
                    }
                    // Apply G from the right to columns k..k+2, rows i1..=min(k+3,i).
                    let rows = (k + 3).min(i) + 1;
                    let (a, b, c) = three_cols(h, n, k, rows);
                    refl3(&mut a[i1..], &mut b[i1..], &mut c[i1..], v2, v3, t1, t2, t3);
                    if want {
                        // Accumulate into Z.
                        let (a, b, c) = three_cols(z, n, k, n);
                        refl3(a, b, c, v2, v3, t1, t2, t3);
                    }
                } else if nr == 2 {
                    for col in h.chunks_exact_mut(n).take(i2 + 1).skip(k) {
                        let c = &mut col[k..k + 2];
                        let sum = c[0] + v2 * c[1];
                        c[0] -= sum * t1;
                        c[1] -= sum * t2;
                    }
                    let (a, b) = two_cols(h, n, k, i + 1);
                    refl2(&mut a[i1..], &mut b[i1..], v2, t1, t2);
                    if want {
                        let (a, b) = two_cols(z, n, k, n);
                        refl2(a, b, v2, t1, t2);
                    }
                }
            }
        }
        if !converged {
            return Err(i);
        }
        if l + 1 == i {
            // A pair has converged: standardise the 2×2 block (dlanv2) and
            // apply the rotation to the rest of H and to Z.
            if want {
                standardize_block(h, z, n, i - 1);
            } else {
                let j = i - 1;
                let r = lanv2(
                    h[idx(j, j)],
                    h[idx(j, j + 1)],
                    h[idx(j + 1, j)],
                    h[idx(i, i)],
                );
                h[idx(j, j)] = r.a;
                h[idx(j, j + 1)] = r.b;
                h[idx(j + 1, j)] = r.c;
                h[idx(i, i)] = r.d;
            }
        }
        // Reset the deflation counter and continue with the leading block.
        kdefl = 0;
        if l == 0 {
            return Ok(());
        }
        i = l - 1;
    }
}

/// Apply a 3-element reflector `I − t [1 v2 v3]ᵀ[1 v2 v3]` from the right to
/// three equally long column slices (the vectorisable inner loop of `dlahqr`).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn refl3(a: &mut [f64], b: &mut [f64], c: &mut [f64], v2: f64, v3: f64, t1: f64, t2: f64, t3: f64) {
    let len = a.len();
    let (b, c) = (&mut b[..len], &mut c[..len]);
    for r in 0..len {
        let sum = a[r] + v2 * b[r] + v3 * c[r];
        a[r] -= sum * t1;
        b[r] -= sum * t2;
        c[r] -= sum * t3;
    }
}

/// Two-element counterpart of [`refl3`].
#[inline(always)]
fn refl2(a: &mut [f64], b: &mut [f64], v2: f64, t1: f64, t2: f64) {
    let len = a.len();
    let b = &mut b[..len];
    for r in 0..len {
        let sum = a[r] + v2 * b[r];
        a[r] -= sum * t1;
        b[r] -= sum * t2;
    }
}

// ---------------------------------------------------------------------------
// dlasy2
// ---------------------------------------------------------------------------

/// Port of `dlasy2` with LTRANL = LTRANR = false: solves the tiny Sylvester
/// equation `TL X + isgn X TR = scale B` (orders `n1, n2 ∈ {1, 2}`) by
/// Gaussian elimination with complete pivoting, perturbing tiny pivots to
/// `smin` and scaling the right-hand side to avoid overflow.
///
/// Matrices are 2×2 column-major arrays (`[m11, m21, m12, m22]`); returns
/// `(scale, X, xnorm, perturbed)`.
fn lasy2(
    isgn: f64,
    n1: usize,
    n2: usize,
    tl: &[f64; 4],
    tr: &[f64; 4],
    b: &[f64; 4],
) -> (f64, [f64; 4], f64, bool) {
    const LOCU12: [usize; 4] = [2, 3, 0, 1];
    const LOCL21: [usize; 4] = [1, 0, 3, 2];
    const LOCU22: [usize; 4] = [3, 2, 1, 0];
    const XSWPIV: [bool; 4] = [false, false, true, true];
    const BSWPIV: [bool; 4] = [false, true, false, true];
    let eps = ULP;
    let smlnum = SAFMIN / eps;
    let sgn = isgn;
    let mut info = false;
    let mut x = [0.0f64; 4];
    // Element accessors (column-major 2×2).
    let g = |m: &[f64; 4], r: usize, c: usize| m[r + 2 * c];

    if n1 == 1 && n2 == 1 {
        let mut tau1 = g(tl, 0, 0) + sgn * g(tr, 0, 0);
        let mut bet = tau1.abs();
        if bet <= smlnum {
            tau1 = smlnum;
            bet = smlnum;
            info = true;
        }
        let mut scale = 1.0;
        let gam = g(b, 0, 0).abs();
        if smlnum * gam > bet {
            scale = 1.0 / gam;
        }
        x[0] = (g(b, 0, 0) * scale) / tau1;
        return (scale, x, x[0].abs(), info);
    }

    if n1 + n2 == 3 {
        // 1×2 or 2×1: an equivalent 2×2 linear system.
        let mut tmp = [0.0f64; 4];
        let mut btmp = [0.0f64; 2];
        let smin;
        if n1 == 1 {
            // TL11 [X11 X12] + isgn [X11 X12] TR = [B11 B12]
            smin = (eps
                * g(tl, 0, 0)
                    .abs()
                    .max(g(tr, 0, 0).abs())
                    .max(g(tr, 0, 1).abs())
                    .max(g(tr, 1, 0).abs())
                    .max(g(tr, 1, 1).abs()))
            .max(smlnum);
            tmp[0] = g(tl, 0, 0) + sgn * g(tr, 0, 0);
            tmp[3] = g(tl, 0, 0) + sgn * g(tr, 1, 1);
            tmp[1] = sgn * g(tr, 0, 1);
            tmp[2] = sgn * g(tr, 1, 0);
            btmp[0] = g(b, 0, 0);
            btmp[1] = g(b, 0, 1);
        } else {
            // TL [X11; X21] + isgn [X11; X21] TR11 = [B11; B21]
            smin = (eps
                * g(tr, 0, 0)
                    .abs()
                    .max(g(tl, 0, 0).abs())
                    .max(g(tl, 0, 1).abs())
                    .max(g(tl, 1, 0).abs())
                    .max(g(tl, 1, 1).abs()))
            .max(smlnum);
            tmp[0] = g(tl, 0, 0) + sgn * g(tr, 0, 0);
            tmp[3] = g(tl, 1, 1) + sgn * g(tr, 0, 0);
            tmp[1] = g(tl, 1, 0);
            tmp[2] = g(tl, 0, 1);
            btmp[0] = g(b, 0, 0);
            btmp[1] = g(b, 1, 0);
        }
        // Solve the 2×2 system with complete pivoting (IDAMAX: first max).
        let mut ipiv = 0;
        for k in 1..4 {
            if tmp[k].abs() > tmp[ipiv].abs() {
                ipiv = k;
            }
        }
        let mut u11 = tmp[ipiv];
        if u11.abs() <= smin {
            info = true;
            u11 = smin;
        }
        let u12 = tmp[LOCU12[ipiv]];
        let l21 = tmp[LOCL21[ipiv]] / u11;
        let mut u22 = tmp[LOCU22[ipiv]] - u12 * l21;
        let xswap = XSWPIV[ipiv];
        let bswap = BSWPIV[ipiv];
        if u22.abs() <= smin {
            info = true;
            u22 = smin;
        }
        if bswap {
            let temp = btmp[1];
            btmp[1] = btmp[0] - l21 * temp;
            btmp[0] = temp;
        } else {
            btmp[1] -= l21 * btmp[0];
        }
        let mut scale = 1.0;
        if (2.0 * smlnum) * btmp[1].abs() > u22.abs() || (2.0 * smlnum) * btmp[0].abs() > u11.abs()
        {
            scale = 0.5 / btmp[0].abs().max(btmp[1].abs());
            btmp[0] *= scale;
            btmp[1] *= scale;
        }
        let mut x2 = [0.0f64; 2];
        x2[1] = btmp[1] / u22;
        x2[0] = btmp[0] / u11 - (u12 / u11) * x2[1];
        if xswap {
            x2.swap(0, 1);
        }
        x[0] = x2[0];
        let xnorm;
        if n1 == 1 {
            x[2] = x2[1]; // X(1,2)
            xnorm = x[0].abs() + x[2].abs();
        } else {
            x[1] = x2[1]; // X(2,1)
            xnorm = x[0].abs().max(x[1].abs());
        }
        return (scale, x, xnorm, info);
    }

    // 2×2: equivalent 4×4 system, complete pivoting.
    let mut smin = g(tr, 0, 0)
        .abs()
        .max(g(tr, 0, 1).abs())
        .max(g(tr, 1, 0).abs())
        .max(g(tr, 1, 1).abs());
    smin = smin
        .max(g(tl, 0, 0).abs())
        .max(g(tl, 0, 1).abs())
        .max(g(tl, 1, 0).abs())
        .max(g(tl, 1, 1).abs());
    smin = (eps * smin).max(smlnum);
    // t16[r][c], row-major here for readability.
    let mut t16 = [[0.0f64; 4]; 4];
    t16[0][0] = g(tl, 0, 0) + sgn * g(tr, 0, 0);
    t16[1][1] = g(tl, 1, 1) + sgn * g(tr, 0, 0);
    t16[2][2] = g(tl, 0, 0) + sgn * g(tr, 1, 1);
    t16[3][3] = g(tl, 1, 1) + sgn * g(tr, 1, 1);
    t16[0][1] = g(tl, 0, 1);
    t16[1][0] = g(tl, 1, 0);
    t16[2][3] = g(tl, 0, 1);
    t16[3][2] = g(tl, 1, 0);
    t16[0][2] = sgn * g(tr, 1, 0);
    t16[1][3] = sgn * g(tr, 1, 0);
    t16[2][0] = sgn * g(tr, 0, 1);
    t16[3][1] = sgn * g(tr, 0, 1);
    let mut btmp = [g(b, 0, 0), g(b, 1, 0), g(b, 0, 1), g(b, 1, 1)];
    let mut jpiv = [0usize; 4];
    for i in 0..3 {
        let mut xmax = 0.0;
        let (mut ipsv, mut jpsv) = (i, i);
        for ip in i..4 {
            for jp in i..4 {
                if t16[ip][jp].abs() >= xmax {
                    xmax = t16[ip][jp].abs();
                    ipsv = ip;
                    jpsv = jp;
                }
            }
        }
        if ipsv != i {
            t16.swap(ipsv, i);
            btmp.swap(ipsv, i);
        }
        if jpsv != i {
            for row in t16.iter_mut() {
                row.swap(jpsv, i);
            }
        }
        jpiv[i] = jpsv;
        if t16[i][i].abs() < smin {
            info = true;
            t16[i][i] = smin;
        }
        for j in i + 1..4 {
            t16[j][i] /= t16[i][i];
            btmp[j] -= t16[j][i] * btmp[i];
            for k in i + 1..4 {
                t16[j][k] -= t16[j][i] * t16[i][k];
            }
        }
    }
    if t16[3][3].abs() < smin {
        info = true;
        t16[3][3] = smin;
    }
    let mut scale = 1.0;
    if (0..4).any(|k| (8.0 * smlnum) * btmp[k].abs() > t16[k][k].abs()) {
        scale = 0.125 / btmp.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        btmp.iter_mut().for_each(|v| *v *= scale);
    }
    let mut tmp = [0.0f64; 4];
    for i in 0..4 {
        let k = 3 - i;
        let temp = 1.0 / t16[k][k];
        tmp[k] = btmp[k] * temp;
        for j in k + 1..4 {
            tmp[k] -= (temp * t16[k][j]) * tmp[j];
        }
    }
    for i in 0..3 {
        let k = 2 - i;
        if jpiv[k] != k {
            tmp.swap(k, jpiv[k]);
        }
    }
    x[0] = tmp[0];
    x[1] = tmp[1];
    x[2] = tmp[2];
    x[3] = tmp[3];
    let xnorm = (tmp[0].abs() + tmp[2].abs()).max(tmp[1].abs() + tmp[3].abs());
    (scale, x, xnorm, info)
}

// ---------------------------------------------------------------------------
// dlaexc / dtrexc
// ---------------------------------------------------------------------------

/// Port of `dlaexc` with WANTQ = true: swaps the adjacent diagonal blocks
/// `T11` (order `n1`, starting at row `j1`) and `T22` (order `n2`) of the
/// quasi-triangular `t` by an orthogonal similarity, updating `z`.
///
/// For swaps involving a 2×2 block the Sylvester equation
/// `T11 X − X T22 = scale T12` is solved with `dlasy2`, the swap is first
/// performed on a local copy, and it is rejected (`Err(())`, `t` and `z`
/// untouched) if LAPACK's weak stability test fails: the entries that should
/// become zero exceed `max(10 eps ‖D‖_max, smlnum)`. In addition the strong
/// test of `dtgex2` is applied (the swapped block transformed back must
/// reproduce the original block to `max(20 eps ‖D‖_F, smlnum)`), which
/// guards against an inaccurate `X` that the weak test would not see.
fn laexc(
    t: &mut [f64],
    z: &mut [f64],
    n: usize,
    j1: usize,
    n1: usize,
    n2: usize,
) -> Result<(), ()> {
    if n == 0 || n1 == 0 || n2 == 0 || j1 + n1 + n2 > n {
        return Ok(());
    }
    let j2 = j1 + 1;
    let j3 = j1 + 2;
    let j4 = j1 + 3;
    let ix = |r: usize, c: usize| r + c * n;

    if n1 == 1 && n2 == 1 {
        // Swap two 1×1 blocks with a single rotation.
        let t11 = t[ix(j1, j1)];
        let t22 = t[ix(j2, j2)];
        let (cs, sn, _) = lartg(t[ix(j1, j2)], t22 - t11);
        if j3 < n {
            rot_rows(t, n, j1, j2, j3..n, cs, sn);
        }
        rot_cols(t, n, j1, j2, j1, cs, sn);
        t[ix(j1, j1)] = t22;
        t[ix(j2, j2)] = t11;
        rot_cols(z, n, j1, j2, n, cs, sn);
        return Ok(());
    }

    // Copy the diagonal block of order n1+n2 to the local 4×4 array d.
    let nd = n1 + n2;
    let mut d = [0.0f64; 16];
    for c in 0..nd {
        for r in 0..nd {
            d[r + 4 * c] = t[ix(j1 + r, j1 + c)];
        }
    }
    let d0 = d;
    let dnorm = d.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let dnorm_f = d.iter().map(|v| v * v).sum::<f64>().sqrt();
    let eps = ULP;
    let smlnum = SAFMIN / eps;
    let thresh = (10.0 * eps * dnorm).max(smlnum);
    let thresh_strong = (20.0 * eps * dnorm_f).max(smlnum);

    // Solve T11 X − X T22 = scale T12.
    let mut tl = [0.0f64; 4];
    let mut tr = [0.0f64; 4];
    let mut b = [0.0f64; 4];
    for c in 0..n1 {
        for r in 0..n1 {
            tl[r + 2 * c] = d[r + 4 * c];
        }
    }
    for c in 0..n2 {
        for r in 0..n2 {
            tr[r + 2 * c] = d[n1 + r + 4 * (n1 + c)];
        }
    }
    for c in 0..n2 {
        for r in 0..n1 {
            b[r + 2 * c] = d[r + 4 * (n1 + c)];
        }
    }
    let (scale, x, _xnorm, _perturbed) = lasy2(-1.0, n1, n2, &tl, &tr, &b);
    let xg = |r: usize, c: usize| x[r + 2 * c];

    // Strong test: transform the swapped block back and compare.
    let strong_ok = |back: &[f64; 16]| -> bool {
        let mut s = 0.0;
        for k in 0..16 {
            let e = back[k] - d0[k];
            s += e * e;
        }
        let r = s.sqrt();
        r.is_finite() && r <= thresh_strong
    };

    match (n1, n2) {
        (1, 2) => {
            // Reflector H with (scale, X11, X12) H = (0, 0, *).
            let mut u = [scale, xg(0, 0), xg(0, 1)];
            let (_beta, tau) = larfg(u[2], &mut u[..2]);
            u[2] = 1.0;
            let t11 = t[ix(j1, j1)];
            // Perform the swap provisionally on d.
            larfx_left(&mut d, 4, 0, 0, 3, &u, tau);
            larfx_right3(&mut d, 4, 3, 0, &u, tau);
            // Weak test.
            if d[2].abs().max(d[2 + 4].abs()).max((d[2 + 8] - t11).abs()) > thresh {
                return Err(());
            }
            let mut back = d;
            back[2] = 0.0;
            back[2 + 4] = 0.0;
            back[2 + 8] = t11;
            larfx_left(&mut back, 4, 0, 0, 3, &u, tau);
            larfx_right3(&mut back, 4, 3, 0, &u, tau);
            if !strong_ok(&back) {
                return Err(());
            }
            // Accept: apply to the whole of T and Z.
            larfx_left(t, n, j1, j1, n - j1, &u, tau);
            larfx_right3(t, n, j2 + 1, j1, &u, tau);
            t[ix(j3, j1)] = 0.0;
            t[ix(j3, j2)] = 0.0;
            t[ix(j3, j3)] = t11;
            larfx_right3(z, n, n, j1, &u, tau);
        }
        (2, 1) => {
            // Reflector H with H (−X11, −X21, scale)ᵀ = (*, 0, 0)ᵀ.
            let mut u = [-xg(0, 0), -xg(1, 0), scale];
            let (_beta, tau) = larfg(u[0], &mut u[1..]);
            u[0] = 1.0;
            let t33 = t[ix(j3, j3)];
            larfx_left(&mut d, 4, 0, 0, 3, &u, tau);
            larfx_right3(&mut d, 4, 3, 0, &u, tau);
            if d[1].abs().max(d[2].abs()).max((d[0] - t33).abs()) > thresh {
                return Err(());
            }
            let mut back = d;
            back[1] = 0.0;
            back[2] = 0.0;
            back[0] = t33;
            larfx_left(&mut back, 4, 0, 0, 3, &u, tau);
            larfx_right3(&mut back, 4, 3, 0, &u, tau);
            if !strong_ok(&back) {
                return Err(());
            }
            larfx_right3(t, n, j3 + 1, j1, &u, tau);
            larfx_left(t, n, j1, j2, n - j1 - 1, &u, tau);
            t[ix(j1, j1)] = t33;
            t[ix(j2, j1)] = 0.0;
            t[ix(j3, j1)] = 0.0;
            larfx_right3(z, n, n, j1, &u, tau);
        }
        _ => {
            // (2, 2): reflectors H1, H2 with
            // H2 H1 [−X; scale I] = [*; 0].
            let mut u1 = [-xg(0, 0), -xg(1, 0), scale];
            let (_b1, tau1) = larfg(u1[0], &mut u1[1..]);
            u1[0] = 1.0;
            let temp = -tau1 * (xg(0, 1) + u1[1] * xg(1, 1));
            let mut u2 = [-temp * u1[1] - xg(1, 1), -temp * u1[2], scale];
            let (_b2, tau2) = larfg(u2[0], &mut u2[1..]);
            u2[0] = 1.0;
            larfx_left(&mut d, 4, 0, 0, 4, &u1, tau1);
            larfx_right3(&mut d, 4, 4, 0, &u1, tau1);
            larfx_left(&mut d, 4, 1, 0, 4, &u2, tau2);
            larfx_right3(&mut d, 4, 4, 1, &u2, tau2);
            if d[2]
                .abs()
                .max(d[2 + 4].abs())
                .max(d[3].abs())
                .max(d[3 + 4].abs())
                > thresh
            {
                return Err(());
            }
            let mut back = d;
            back[2] = 0.0;
            back[2 + 4] = 0.0;
            back[3] = 0.0;
            back[3 + 4] = 0.0;
            larfx_left(&mut back, 4, 1, 0, 4, &u2, tau2);
            larfx_right3(&mut back, 4, 4, 1, &u2, tau2);
            larfx_left(&mut back, 4, 0, 0, 4, &u1, tau1);
            larfx_right3(&mut back, 4, 4, 0, &u1, tau1);
            if !strong_ok(&back) {
                return Err(());
            }
            larfx_left(t, n, j1, j1, n - j1, &u1, tau1);
            larfx_right3(t, n, j4 + 1, j1, &u1, tau1);
            larfx_left(t, n, j2, j1, n - j1, &u2, tau2);
            larfx_right3(t, n, j4 + 1, j2, &u2, tau2);
            t[ix(j3, j1)] = 0.0;
            t[ix(j3, j2)] = 0.0;
            t[ix(j4, j1)] = 0.0;
            t[ix(j4, j2)] = 0.0;
            larfx_right3(z, n, n, j1, &u1, tau1);
            larfx_right3(z, n, n, j2, &u2, tau2);
        }
    }

    if n2 == 2 {
        // Standardise the new 2×2 block T11.
        standardize_block(t, z, n, j1);
    }
    if n1 == 2 {
        // Standardise the new 2×2 block T22.
        standardize_block(t, z, n, j1 + n2);
    }
    Ok(())
}

/// Upward half of `dtrexc` (COMPQ = 'V'): moves the diagonal block starting
/// at row `ifst` up to row `ilst < ifst` by a sequence of adjacent swaps,
/// handling 2×2 blocks that split into two 1×1 blocks along the way.
/// Returns `Err(here)` (the current position of the block) if a swap was
/// rejected; `t`/`z` then hold a valid, partially reordered Schur form.
fn trexc_up(t: &mut [f64], z: &mut [f64], n: usize, ifst: usize, ilst: usize) -> Result<(), usize> {
    let sub = |t: &[f64], r: usize| t[r + (r - 1) * n] != 0.0; // T(r, r-1) ≠ 0
    let mut ifst = ifst;
    if ifst > 0 && sub(t, ifst) {
        ifst -= 1;
    }
    let mut nbf = if ifst + 1 < n && sub(t, ifst + 1) {
        2
    } else {
        1
    };
    let mut ilst = ilst;
    if ilst > 0 && sub(t, ilst) {
        ilst -= 1;
    }
    if ifst <= ilst {
        return Ok(());
    }
    let mut here = ifst;
    loop {
        if nbf == 1 || nbf == 2 {
            // Current block is 1×1 or 2×2: swap it with the block above.
            let nbnext = if here >= 2 && sub(t, here - 1) { 2 } else { 1 };
            laexc(t, z, n, here - nbnext, nbnext, nbf).map_err(|_| here)?;
            here -= nbnext;
            // Test if the 2×2 block broke into two 1×1 blocks.
            if nbf == 2 && !sub(t, here + 1) {
                nbf = 3;
            }
        } else {
            // Current block consists of two 1×1 blocks, each of which must be
            // swapped individually.
            let mut nbnext = if here >= 2 && sub(t, here - 1) { 2 } else { 1 };
            laexc(t, z, n, here - nbnext, nbnext, 1).map_err(|_| here)?;
            if nbnext == 1 {
                // Swap two 1×1 blocks, no problems possible.
                let _ = laexc(t, z, n, here, nbnext, 1);
                here -= 1;
            } else {
                // Recompute nbnext in case the 2×2 block split.
                if !sub(t, here) {
                    nbnext = 1;
                }
                if nbnext == 2 {
                    laexc(t, z, n, here - 1, 2, 1).map_err(|_| here)?;
                } else {
                    let _ = laexc(t, z, n, here, 1, 1);
                    let _ = laexc(t, z, n, here - 1, 1, 1);
                }
                here -= 2;
            }
        }
        if here <= ilst {
            return Ok(());
        }
    }
}

// ---------------------------------------------------------------------------
// Drivers
// ---------------------------------------------------------------------------

/// Real Schur decomposition `A = Z T Zᵀ` of the column-major `n × n` matrix
/// `a` (the `dgees` path without sorting or balancing): Householder
/// Hessenberg reduction with accumulated `Q`, then `dlahqr` accumulating
/// into `Z = Q`.
///
/// Like `dgees`, the matrix is scaled first if its largest entry lies
/// outside `[smlnum, bignum]` (`smlnum = sqrt(safmin)/eps`), so that no
/// finite input overflows during the iteration; the scaling is undone on
/// `T` at the end.
///
/// Errors: [`SchurError::Empty`] for `n == 0`,
/// [`SchurError::DimensionMismatch`] if `a.len() != n*n`,
/// [`SchurError::NotFinite`] for NaN/Inf input,
/// [`SchurError::NoConvergence`] if the QR iteration budget is exhausted.
pub fn real_schur(a: &[f64], n: usize) -> Result<RealSchur, SchurError> {
    let anrm = checked_max_abs(a, n)?;
    let cscale = dgees_scale_target(anrm);
    let (mut h, mut z) = match cscale {
        Some(cs) => {
            let f = cs / anrm;
            let scaled: Vec<f64> = a.iter().map(|v| v * f).collect();
            hessenberg(&scaled, n)
        }
        None => hessenberg(a, n),
    };
    lahqr(n, &mut h, &mut z, true).map_err(|index| SchurError::NoConvergence { index })?;
    if let Some(cs) = cscale {
        rescale_schur(&mut h, &mut z, n, anrm / cs);
    }
    if h.iter().chain(z.iter()).any(|v| !v.is_finite()) {
        return Err(SchurError::NotFinite);
    }
    Ok(RealSchur { n, t: h, z })
}

/// The input checks of [`real_schur`] and [`eigenvalues_only`]; returns max |a_ij|.
fn checked_max_abs(a: &[f64], n: usize) -> Result<f64, SchurError> {
    if n == 0 {
        return Err(SchurError::Empty);
    }
    if a.len() != n * n {
        return Err(SchurError::DimensionMismatch {
            expected: n * n,
            got: a.len(),
        });
    }
    if a.iter().any(|v| !v.is_finite()) {
        return Err(SchurError::NotFinite);
    }
    Ok(a.iter().fold(0.0f64, |m, v| m.max(v.abs())))
}

/// Eigenvalues `(re, im)` of the column-major `n × n` matrix `a`, in the
/// diagonal order of its real Schur form, without forming the Schur form:
/// `dgees`-style scaling, Householder Hessenberg reduction without `Q`, and
/// `dlahqr` with WANTT = WANTZ = false (the transformations act on the active
/// block only), about a third of the work of [`real_schur`]. The eigenvalues
/// are backward stable like those of [`real_schur`] but not bitwise equal to
/// them. Errors as for [`real_schur`].
pub fn eigenvalues_only(a: &[f64], n: usize) -> Result<Vec<(f64, f64)>, SchurError> {
    let anrm = checked_max_abs(a, n)?;
    let cscale = dgees_scale_target(anrm);
    let (mut h, _) = match cscale {
        Some(cs) => {
            let f = cs / anrm;
            let scaled: Vec<f64> = a.iter().map(|v| v * f).collect();
            hessenberg_impl(&scaled, n, false)
        }
        None => hessenberg_impl(a, n, false),
    };
    lahqr(n, &mut h, &mut [], false).map_err(|index| SchurError::NoConvergence { index })?;
    let undo = cscale.map_or(1.0, |cs| anrm / cs);
    let mut out = Vec::with_capacity(n);
    let mut k = 0;
    while k < n {
        if k + 1 < n && h[k + 1 + k * n] != 0.0 {
            let (re, im) = block_eig(&h, n, k);
            out.push((re * undo, im * undo));
            out.push((re * undo, -im * undo));
            k += 2;
        } else {
            out.push((h[k + k * n] * undo, 0.0));
            k += 1;
        }
    }
    if out.iter().any(|e| !e.0.is_finite() || !e.1.is_finite()) {
        return Err(SchurError::NotFinite);
    }
    Ok(out)
}

impl RealSchur {
    /// Eigenvalues `(re, im)` in diagonal order; a 2×2 block gives the pair
    /// `(re, +im)`, `(re, −im)` (computed as in `dlanv2`:
    /// `im = sqrt|b|·sqrt|c|`, which avoids overflow in `b·c`).
    pub fn eigenvalues(&self) -> Vec<(f64, f64)> {
        let n = self.n;
        let t = &self.t;
        let mut out = Vec::with_capacity(n);
        let mut k = 0;
        while k < n {
            if k + 1 < n && t[k + 1 + k * n] != 0.0 {
                let (re, im) = block_eig(t, n, k);
                out.push((re, im));
                out.push((re, -im));
                k += 2;
            } else {
                out.push((t[k + k * n], 0.0));
                k += 1;
            }
        }
        out
    }

    /// Reorder so that all eigenvalues with `select(re, im) == true` come
    /// first (port of the `dtrsen` reordering loop, `Z` kept updated).
    /// A complex pair is selected if either member is. Returns how many
    /// eigenvalues (counting each member of a pair) lead.
    ///
    /// Two safeguards beyond `dtrsen`:
    /// * like `dgees` (which calls `dtrsen` before unscaling), `T` is
    ///   temporarily scaled into `[smlnum, bignum]` so that the absolute
    ///   thresholds of `dlaexc`/`dlasy2` stay meaningful for tiny or huge
    ///   matrices;
    /// * swaps perturb eigenvalues by O(eps‖T‖), so an ill-conditioned 2×2
    ///   block can change from complex to real (or the sign of a real part
    ///   near the boundary can flip). The `dtrsen` pass is therefore repeated
    ///   (at most 4 passes; a pass over an already ordered form does no
    ///   swaps) until the selected blocks are exactly the leading ones, as
    ///   evaluated on the final `T`.
    ///
    /// On [`SchurError::SwapRejected`] the decomposition stored in `self`
    /// remains a valid real Schur form of the same matrix, only partially
    /// reordered (as LAPACK's `INFO = 1`).
    pub fn reorder<F: Fn(f64, f64) -> bool>(&mut self, select: F) -> Result<usize, SchurError> {
        let n = self.n;
        if n == 0 {
            return Ok(0);
        }
        if self.t.len() != n * n || self.z.len() != n * n {
            return Err(SchurError::DimensionMismatch {
                expected: n * n,
                got: self.t.len().min(self.z.len()),
            });
        }
        if self.t.iter().chain(self.z.iter()).any(|v| !v.is_finite()) {
            return Err(SchurError::NotFinite);
        }
        let anrm = self.t.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let cscale = dgees_scale_target(anrm);
        if let Some(cs) = cscale {
            rescale_schur(&mut self.t, &mut self.z, n, cs / anrm);
        }
        let mut result = Ok(0);
        for _pass in 0..4 {
            result = self.trsen_pass(&select);
            match result {
                Ok(ks) if self.leading_selected(&select) != Some(ks) => continue,
                _ => break,
            }
        }
        if let Some(cs) = cscale {
            rescale_schur(&mut self.t, &mut self.z, n, anrm / cs);
        }
        result
    }

    /// Whether diagonal block starting at `k` (a pair if `is_pair`) is selected.
    fn block_selected<F: Fn(f64, f64) -> bool>(&self, select: &F, k: usize, is_pair: bool) -> bool {
        let n = self.n;
        if is_pair {
            let (re, im) = block_eig(&self.t, n, k);
            select(re, im) || select(re, -im)
        } else {
            select(self.t[k + k * n], 0.0)
        }
    }

    /// `Some(ks)` if exactly the leading `ks` eigenvalues are selected.
    fn leading_selected<F: Fn(f64, f64) -> bool>(&self, select: &F) -> Option<usize> {
        let n = self.n;
        let mut k = 0;
        let mut ks = 0;
        let mut seen_unselected = false;
        while k < n {
            let is_pair = k + 1 < n && self.t[k + 1 + k * n] != 0.0;
            let bs = if is_pair { 2 } else { 1 };
            if self.block_selected(select, k, is_pair) {
                if seen_unselected {
                    return None;
                }
                ks += bs;
            } else {
                seen_unselected = true;
            }
            k += bs;
        }
        Some(ks)
    }

    /// One pass of the `dtrsen` reordering loop.
    fn trsen_pass<F: Fn(f64, f64) -> bool>(&mut self, select: &F) -> Result<usize, SchurError> {
        let n = self.n;
        let mut ks = 0usize;
        let mut pair = false;
        for k in 0..n {
            if pair {
                pair = false;
                continue;
            }
            let is_pair = k + 1 < n && self.t[k + 1 + k * n] != 0.0;
            let swap = self.block_selected(select, k, is_pair);
            pair = is_pair;
            if swap {
                if k != ks {
                    trexc_up(&mut self.t, &mut self.z, n, k, ks)
                        .map_err(|at| SchurError::SwapRejected { at })?;
                }
                ks += if pair { 2 } else { 1 };
            }
        }
        Ok(ks)
    }
}

/// `dgees`-style scaling target: `Some(smlnum)` or `Some(bignum)` if the
/// max-abs norm `anrm` lies outside `[smlnum, bignum]`,
/// `smlnum = sqrt(safmin)/eps`.
fn dgees_scale_target(anrm: f64) -> Option<f64> {
    let smlnum = SAFMIN.sqrt() / ULP;
    let bignum = 1.0 / smlnum;
    if anrm > 0.0 && anrm < smlnum {
        Some(smlnum)
    } else if anrm > bignum {
        Some(bignum)
    } else {
        None
    }
}

/// Multiply the quasi-triangular `t` by `f > 0` and re-standardise its 2×2
/// blocks (`dlanv2` is an exact no-op on blocks still in standard form; it
/// repairs blocks whose off-diagonal under/overflowed).
fn rescale_schur(t: &mut [f64], z: &mut [f64], n: usize, f: f64) {
    t.iter_mut().for_each(|v| *v *= f);
    let mut k = 0;
    while k + 1 < n {
        if t[k + 1 + k * n] != 0.0 {
            standardize_block(t, z, n, k);
            k += 2;
        } else {
            k += 1;
        }
    }
}

/// Eigenvalue `(re, +im)` of the 2×2 block at `k`. For a block in standard
/// form (`a == d`, `b·c < 0`) this is `(a, sqrt|b|·sqrt|c|)` as in `dlanv2`;
/// the general formula is kept as a fallback for robustness.
fn block_eig(t: &[f64], n: usize, k: usize) -> (f64, f64) {
    let a = t[k + k * n];
    let d = t[k + 1 + (k + 1) * n];
    let b = t[k + (k + 1) * n];
    let c = t[k + 1 + k * n];
    let p = 0.5 * (a - d);
    let im = if p == 0.0 {
        if b != 0.0 && c != 0.0 && (b < 0.0) != (c < 0.0) {
            b.abs().sqrt() * c.abs().sqrt()
        } else {
            0.0
        }
    } else {
        (-(p * p + b * c)).max(0.0).sqrt()
    };
    (0.5 * (a + d), im)
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::linalg::test_rng::lcg;

    /// Random, graded, nearly defective, Hamiltonian-like and badly scaled test matrices.
    fn test_matrices() -> Vec<(String, usize, Vec<f64>)> {
        let mut s = 11u64;
        let mut out = Vec::new();
        for n in [1usize, 2, 3, 4, 7, 12, 22, 31, 44] {
            let a: Vec<f64> = (0..n * n).map(|_| lcg(&mut s)).collect();
            out.push((format!("random {n}"), n, a));
            // Graded over 12 decades.
            let g: Vec<f64> = (0..n * n)
                .map(|k| {
                    lcg(&mut s) * 10f64.powf(12.0 * ((k % n) as f64 - (k / n) as f64) / n as f64)
                })
                .collect();
            out.push((format!("graded {n}"), n, g));
            // A Jordan-like block plus a tiny perturbation (close eigenvalues).
            let j: Vec<f64> = (0..n * n)
                .map(|k| {
                    let (r, c) = (k % n, k / n);
                    (if c == r + 1 {
                        1.0
                    } else if r == c {
                        -0.5
                    } else {
                        0.0
                    }) + 1e-10 * lcg(&mut s)
                })
                .collect();
            out.push((format!("jordan {n}"), n, j));
            for scale in [1e-160, 1e160] {
                let t: Vec<f64> = (0..n * n).map(|_| scale * lcg(&mut s)).collect();
                out.push((format!("scaled {scale:e} {n}"), n, t));
            }
        }
        // Hamiltonian [[A, -G], [-Q, -Aᵀ]] of order 44 with stiff A.
        let n = 22;
        let a: Vec<f64> = (0..n * n)
            .map(|k| lcg(&mut s) * if k % (n + 1) == 0 { 1e3 } else { 1.0 })
            .collect();
        let mut h = vec![0.0; 4 * n * n];
        for j in 0..n {
            for i in 0..n {
                h[i + j * 2 * n] = a[i + j * n];
                h[(i + n) + (j + n) * 2 * n] = -a[j + i * n];
                let gq = if i == j { 1.0 } else { 0.0 };
                h[i + (j + n) * 2 * n] = -gq;
                h[(i + n) + j * 2 * n] = -1e4 * gq;
            }
        }
        out.push(("hamiltonian 44".into(), 2 * n, h));
        out
    }

    fn max_abs(v: &[f64]) -> f64 {
        v.iter().fold(0.0f64, |m, x| m.max(x.abs()))
    }

    #[test]
    fn real_schur_is_an_orthogonal_similarity() {
        for (name, n, a) in test_matrices() {
            let s = real_schur(&a, n).unwrap_or_else(|e| panic!("{name}: {e}"));
            let (t, z) = (&s.t, &s.z);
            // Zᵀ Z = I.
            let mut worst: f64 = 0.0;
            for i in 0..n {
                for j in 0..n {
                    let d: f64 = (0..n).map(|k| z[k + i * n] * z[k + j * n]).sum();
                    worst = worst.max((d - if i == j { 1.0 } else { 0.0 }).abs());
                }
            }
            assert!(
                worst < 1e-13 * n.max(1) as f64,
                "{name}: orthogonality {worst:e}"
            );
            // Z T Zᵀ = A.
            let mut zt = vec![0.0; n * n];
            for j in 0..n {
                for k in 0..n {
                    for i in 0..n {
                        zt[i + j * n] += z[i + k * n] * t[k + j * n];
                    }
                }
            }
            let mut err: f64 = 0.0;
            for j in 0..n {
                for i in 0..n {
                    let v: f64 = (0..n).map(|k| zt[i + k * n] * z[j + k * n]).sum();
                    err = err.max((v - a[i + j * n]).abs());
                }
            }
            let scale = max_abs(&a).max(f64::MIN_POSITIVE);
            assert!(
                err <= 1e-13 * n as f64 * scale,
                "{name}: backward error {:e}",
                err / scale
            );
            // Quasi-triangular with standardised 2×2 blocks.
            for j in 0..n {
                for i in j + 2..n {
                    assert_eq!(t[i + j * n], 0.0, "{name}: T({i},{j})");
                }
            }
            for k in 0..n.saturating_sub(1) {
                if t[k + 1 + k * n] != 0.0 {
                    assert_eq!(t[k + k * n], t[k + 1 + (k + 1) * n], "{name}: block {k}");
                    assert!(
                        t[k + (k + 1) * n] * t[k + 1 + k * n] < 0.0,
                        "{name}: block {k}"
                    );
                    if k + 2 < n {
                        assert_eq!(t[k + 2 + (k + 1) * n], 0.0, "{name}: adjacent blocks");
                    }
                }
            }
        }
    }

    /// Greedy matching of two eigenvalue lists; the largest distance relative to `scale`.
    fn eig_distance(a: &[(f64, f64)], b: &[(f64, f64)], scale: f64) -> f64 {
        assert_eq!(a.len(), b.len());
        let mut used = vec![false; b.len()];
        let mut worst: f64 = 0.0;
        for x in a {
            let (k, d) = b
                .iter()
                .enumerate()
                .filter(|(k, _)| !used[*k])
                .map(|(k, y)| (k, (x.0 - y.0).hypot(x.1 - y.1)))
                .fold(
                    (usize::MAX, f64::INFINITY),
                    |m, c| if c.1 < m.1 { c } else { m },
                );
            used[k] = true;
            worst = worst.max(d / scale);
        }
        worst
    }

    #[test]
    fn eigenvalues_only_agree_with_the_schur_form() {
        for (name, n, a) in test_matrices() {
            let full = real_schur(&a, n).unwrap().eigenvalues();
            let only = eigenvalues_only(&a, n).unwrap_or_else(|e| panic!("{name}: {e}"));
            let scale = max_abs(&a).max(f64::MIN_POSITIVE) * n as f64;
            // Eigenvalues are only as well determined as their condition allows: the Jordan
            // block's cluster spreads like (1e-10)^(1/n); the others agree to rounding.
            let tol = if name.starts_with("jordan") {
                1e-1
            } else {
                1e-11
            };
            let d = eig_distance(&full, &only, scale);
            assert!(d < tol, "{name}: eigenvalues differ by {d:e}");
            // Conjugate pairs are adjacent, (re, +im) first.
            let mut k = 0;
            while k < n {
                if only[k].1 != 0.0 {
                    assert!(
                        only[k].1 > 0.0 && only[k + 1] == (only[k].0, -only[k].1),
                        "{name}"
                    );
                    k += 2;
                } else {
                    k += 1;
                }
            }
        }
    }

    #[test]
    fn eigenvalues_only_rejects_bad_input() {
        assert_eq!(eigenvalues_only(&[], 0), Err(SchurError::Empty));
        assert_eq!(
            eigenvalues_only(&[1.0; 3], 2),
            Err(SchurError::DimensionMismatch {
                expected: 4,
                got: 3
            })
        );
        assert_eq!(
            eigenvalues_only(&[1.0, f64::NAN, 0.0, 1.0], 2),
            Err(SchurError::NotFinite)
        );
    }

    #[test]
    fn safe_hypot_matches_hypot() {
        let mut s = 5u64;
        for _ in 0..10_000 {
            let e1 = (lcg(&mut s) * 1300.0) as i32;
            let e2 = (lcg(&mut s) * 1300.0) as i32;
            let a = lcg(&mut s) * 2f64.powi(e1);
            let b = lcg(&mut s) * 2f64.powi(e2);
            let (h, r) = (safe_hypot(a, b), a.hypot(b));
            assert!(
                (h - r).abs() <= 2.0 * f64::EPSILON * r,
                "{a:e} {b:e}: {h:e} vs {r:e}"
            );
        }
        assert_eq!(safe_hypot(0.0, 0.0), 0.0);
        assert_eq!(safe_hypot(3.0, 4.0), 5.0);
        assert!(safe_hypot(f64::NAN, 1.0).is_nan());
        assert_eq!(safe_hypot(f64::INFINITY, 1.0), f64::INFINITY);
    }
}
