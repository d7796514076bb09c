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

mod block2;
mod hessenberg;
mod qr;
mod reflectors;
mod swap;
#[cfg(test)]
mod tests;

use block2::*;
pub use hessenberg::hessenberg;
use hessenberg::hessenberg_impl;
use qr::*;
use reflectors::*;
use swap::*;

/// `dlamch('P')`: relative machine precision times the base (2^-52).
pub(super) const ULP: f64 = f64::EPSILON;
/// `dlamch('E')`: unit roundoff (2^-53).
pub(super) const EPS_HALF: f64 = f64::EPSILON * 0.5;
/// `dlamch('S')`: safe minimum, 1/SAFMIN does not overflow (2^-1022).
pub(super) const SAFMIN: f64 = f64::MIN_POSITIVE;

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
    /// The Schur form of Aᵀ from that of A: Aᵀ = (Z P)(P Tᵀ P)(Z P)ᵀ with P the reversal
    /// permutation, since P Tᵀ P is again upper quasi-triangular (a 2×2 block [[a, b], [c, d]]
    /// becomes [[d, b], [c, a]], still in standard form). Why: the Lyapunov solver takes the
    /// Schur form of the transposed matrix, and the loop's own is already at hand.
    pub fn transposed(&self) -> RealSchur {
        let n = self.n;
        let t = (0..n * n)
            .map(|k| {
                let (i, j) = (k % n, k / n); // entry (i, j) of P Tᵀ P = T[n−1−j, n−1−i]
                self.t[(n - 1 - j) + (n - 1 - i) * n]
            })
            .collect();
        let z = (0..n * n)
            .map(|k| {
                let (i, j) = (k % n, k / n); // (Z P)[i, j] = Z[i, n−1−j]
                self.z[i + (n - 1 - j) * n]
            })
            .collect();
        RealSchur { n, t, z }
    }

    /// The Schur form of the block upper-triangular [[A₁, A₁₂], [0, A₂]] from those of A₁ and
    /// A₂ (no QR iteration): Z = diag(Z₁, Z₂), T = [[T₁, Z₁ᵀ A₁₂ Z₂], [0, T₂]]. `a12` is
    /// column-major n₁ × n₂. Why: the LQG loop is of this shape, with A₂ (the filter's error
    /// dynamics) fixed per run, so only the plant block needs a Schur form per candidate.
    pub fn compose(top: &RealSchur, a12: &[f64], bottom: &RealSchur) -> RealSchur {
        let (n1, n2) = (top.n, bottom.n);
        let n = n1 + n2;
        // W = Z₁ᵀ A₁₂ Z₂.
        let mut tmp = vec![0.0; n1 * n2]; // A₁₂ Z₂
        for j in 0..n2 {
            for k in 0..n2 {
                let zkj = bottom.z[k + j * n2];
                if zkj != 0.0 {
                    for i in 0..n1 {
                        tmp[i + j * n1] += a12[i + k * n1] * zkj;
                    }
                }
            }
        }
        let mut t = vec![0.0; n * n];
        let mut z = vec![0.0; n * n];
        for j in 0..n1 {
            for i in 0..n1 {
                t[i + j * n] = top.t[i + j * n1];
                z[i + j * n] = top.z[i + j * n1];
            }
        }
        for j in 0..n2 {
            for i in 0..n2 {
                t[n1 + i + (n1 + j) * n] = bottom.t[i + j * n2];
                z[n1 + i + (n1 + j) * n] = bottom.z[i + j * n2];
            }
            for i in 0..n1 {
                t[i + (n1 + j) * n] = (0..n1).map(|k| top.z[k + i * n1] * tmp[k + j * n1]).sum();
            }
        }
        RealSchur { n, t, z }
    }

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
