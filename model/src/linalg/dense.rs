//! Small dense column-major matrices and the few kernels the Riccati solver needs (products,
//! an inverse, norms), written as plain loops: for n ≈ 20 the generic faer calls cost more in
//! allocation and dispatch than in arithmetic. Every summation has a fixed order and every
//! operation is one IEEE multiply or add (Rust never fuses them), so results do not depend on
//! the machine: the AVX-512 build of the product and inverse kernels, chosen at run time,
//! rounds exactly like the portable one (tested bit for bit).
#![allow(clippy::needless_range_loop)]

use faer::{Mat, MatRef};
use std::ops::{Index, IndexMut};

/// An `r × c` column-major matrix: element `(i, j)` is `v[i + j * r]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Cm {
    pub r: usize,
    pub c: usize,
    pub v: Vec<f64>,
}

impl Index<(usize, usize)> for Cm {
    type Output = f64;
    #[inline(always)]
    fn index(&self, (i, j): (usize, usize)) -> &f64 {
        &self.v[i + j * self.r]
    }
}

impl IndexMut<(usize, usize)> for Cm {
    #[inline(always)]
    fn index_mut(&mut self, (i, j): (usize, usize)) -> &mut f64 {
        &mut self.v[i + j * self.r]
    }
}

impl Cm {
    pub fn zeros(r: usize, c: usize) -> Cm {
        Cm {
            r,
            c,
            v: vec![0.0; r * c],
        }
    }

    pub fn from_fn(r: usize, c: usize, mut f: impl FnMut(usize, usize) -> f64) -> Cm {
        let mut v = Vec::with_capacity(r * c);
        for j in 0..c {
            for i in 0..r {
                v.push(f(i, j));
            }
        }
        Cm { r, c, v }
    }

    pub fn from_ref(m: MatRef<'_, f64>) -> Cm {
        Cm::from_fn(m.nrows(), m.ncols(), |i, j| m[(i, j)])
    }

    pub fn to_mat(&self) -> Mat<f64> {
        Mat::from_fn(self.r, self.c, |i, j| self[(i, j)])
    }

    /// The transpose (a copy).
    pub fn t(&self) -> Cm {
        Cm::from_fn(self.c, self.r, |i, j| self[(j, i)])
    }

    /// Entrywise absolute value.
    pub fn abs(&self) -> Cm {
        Cm {
            r: self.r,
            c: self.c,
            v: self.v.iter().map(|x| x.abs()).collect(),
        }
    }

    pub fn add(&self, o: &Cm) -> Cm {
        debug_assert_eq!((self.r, self.c), (o.r, o.c));
        Cm {
            r: self.r,
            c: self.c,
            v: self.v.iter().zip(&o.v).map(|(x, y)| x + y).collect(),
        }
    }

    pub fn sub(&self, o: &Cm) -> Cm {
        debug_assert_eq!((self.r, self.c), (o.r, o.c));
        Cm {
            r: self.r,
            c: self.c,
            v: self.v.iter().zip(&o.v).map(|(x, y)| x - y).collect(),
        }
    }

    /// (M + Mᵀ)/2 in place (square).
    pub fn symmetrize(&mut self) {
        let n = self.r;
        for j in 0..n {
            for i in 0..j {
                let v = 0.5 * (self[(i, j)] + self[(j, i)]);
                self[(i, j)] = v;
                self[(j, i)] = v;
            }
        }
    }

    pub fn all_finite(&self) -> bool {
        all_finite(&self.v)
    }

    /// Frobenius norm, safe against overflow and underflow.
    pub fn fro(&self) -> f64 {
        nrm2(&self.v)
    }

    /// 1-norm; NaN if any entry is NaN (so a singular inverse cannot pass a condition check).
    pub fn norm1(&self) -> f64 {
        let mut best = 0.0f64;
        for j in 0..self.c {
            let s: f64 = self.v[j * self.r..(j + 1) * self.r]
                .iter()
                .map(|x| x.abs())
                .sum();
            if s.is_nan() {
                return f64::NAN;
            }
            best = best.max(s);
        }
        best
    }
}

/// Euclidean norm: the plain sum of squares when that neither overflows nor underflows,
/// the scaled recurrence of `dnrm2` otherwise.
pub fn nrm2(x: &[f64]) -> f64 {
    let ssq = dot(x, x);
    // Below this, squares of small entries may have underflowed.
    const SAFE_LO: f64 = f64::MIN_POSITIVE / f64::EPSILON * 64.0;
    if ssq.is_finite() && ssq >= SAFE_LO {
        return ssq.sqrt();
    }
    if x.iter().any(|v| v.is_nan()) {
        return f64::NAN;
    }
    let mut scale = 0.0f64;
    let mut sum = 1.0f64;
    for &v in x {
        if v != 0.0 {
            let a = v.abs();
            if a.is_infinite() {
                return f64::INFINITY;
            }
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

/// `xᵀ y` with four interleaved partial sums (vectorisable; a fixed summation order, so the
/// result is deterministic). `y` must be at least as long as `x`.
#[inline]
pub fn dot(x: &[f64], y: &[f64]) -> f64 {
    let len = x.len();
    let y = &y[..len];
    let mut acc = [0.0f64; 4];
    let body = len - len % 4;
    let mut i = 0;
    while i < body {
        acc[0] += x[i] * y[i];
        acc[1] += x[i + 1] * y[i + 1];
        acc[2] += x[i + 2] * y[i + 2];
        acc[3] += x[i + 3] * y[i + 3];
        i += 4;
    }
    let mut s = (acc[0] + acc[2]) + (acc[1] + acc[3]);
    for k in body..len {
        s += x[k] * y[k];
    }
    s
}

/// `y ← y + alpha x` over `x.len()` entries.
#[inline]
pub fn axpy(alpha: f64, x: &[f64], y: &mut [f64]) {
    let len = x.len();
    let y = &mut y[..len];
    for i in 0..len {
        y[i] += alpha * x[i];
    }
}

/// A B.
pub fn mul(a: &Cm, b: &Cm) -> Cm {
    assert_eq!(a.c, b.r, "mul: inner dimensions");
    let mut c = Cm::zeros(a.r, b.c);
    gemm_acc(&mut c.v, &a.v, a.r, a.c, &b.v, b.c);
    c
}

/// `c += a b` for column-major `a` (m×k), `b` (k×n), `c` (m×n) stored densely.
pub fn gemm_acc(c: &mut [f64], a: &[f64], m: usize, k: usize, b: &[f64], n: usize) {
    gemm_acc_ld(c, m, a, m, b, k, m, k, n);
}

/// `c += a b` on column-major sub-matrices given by their first element and leading
/// dimensions: `a[i + p·lda]` (m×k), `b[p + j·ldb]` (k×n), `c[i + j·ldc]` (m×n), with
/// `lda, ldc ≥ m` and `ldb ≥ k` (asserted: overlapping columns would break the tiling).
///
/// Register tiles of up to 8 rows × 4 columns (8 × 8 on the wide path). Every entry still
/// accumulates its k products in increasing order, one rounded multiply and one rounded add
/// each, so the result is bitwise that of the plain column-by-column axpy loop, whatever the
/// tiling or the vector width.
#[allow(clippy::too_many_arguments)]
pub fn gemm_acc_ld(
    c: &mut [f64],
    ldc: usize,
    a: &[f64],
    lda: usize,
    b: &[f64],
    ldb: usize,
    m: usize,
    k: usize,
    n: usize,
) {
    if m == 0 || n == 0 || k == 0 {
        return;
    }
    assert!(
        lda >= m && ldb >= k && ldc >= m,
        "gemm_acc_ld: leading dimensions"
    );
    assert!(
        a.len() > (m - 1) + (k - 1) * lda && b.len() > (k - 1) + (n - 1) * ldb,
        "gemm_acc_ld: operand sizes"
    );
    assert!(
        c.len() > (m - 1) + (n - 1) * ldc,
        "gemm_acc_ld: result size"
    );
    #[cfg(target_arch = "x86_64")]
    if simd::wide() {
        // SAFETY: the CPU supports the features `gemm_wide` is compiled for.
        unsafe { simd::gemm_wide(c, ldc, a, lda, b, ldb, m, k, n) };
        return;
    }
    gemm_tiles::<4>(c, ldc, a, lda, b, ldb, m, k, n);
}

/// In-place inverse of the column-major `n × n` matrix `a` by Gauss–Jordan elimination with
/// partial pivoting (every update a full-length column axpy, which is what makes it fast at
/// n ≈ 20). Returns false, with `a` undefined, when an entry is not finite, a pivot is zero,
/// or a pivot is at most `rel_pivot` times the largest pivot chosen before it (0 disables that
/// test; it is order- and scale-dependent, a cheap guard only).
pub fn gauss_jordan_inverse(a: &mut [f64], n: usize, rel_pivot: f64) -> bool {
    assert_eq!(a.len(), n * n, "gauss_jordan_inverse: a.len() must be n*n");
    match n {
        1..=8 => padded::<8>(a, n, rel_pivot),
        9..=16 => padded::<16>(a, n, rel_pivot),
        17..=24 => padded::<24>(a, n, rel_pivot),
        25..=32 => padded::<32>(a, n, rel_pivot),
        _ => {
            #[cfg(target_arch = "x86_64")]
            if simd::wide() {
                // SAFETY: the CPU supports the features `gauss_jordan_wide` is compiled for.
                return unsafe { simd::gauss_jordan_wide(a, n, rel_pivot) };
            }
            gauss_jordan_body(a, n, rel_pivot)
        }
    }
}

/// [`gauss_jordan_inverse`] of a small matrix in a copy whose columns are padded with zero rows
/// to `LD`, a multiple of the vector width: every column update is then whole vectors, with
/// no scalar remainder (for n = 22, 6 of every 22 entries were scalar). The padding rows never
/// mix into the real ones, and each real entry sees the same operations in the same order,
/// so the inverse is bitwise that of the unpadded elimination (tested).
fn padded<const LD: usize>(a: &mut [f64], n: usize, rel_pivot: f64) -> bool {
    #[cfg(target_arch = "x86_64")]
    if simd::wide() {
        // SAFETY: the CPU supports the features `gauss_jordan_padded_wide` is compiled for.
        return unsafe { simd::gauss_jordan_padded_wide::<LD>(a, n, rel_pivot) } && all_finite(a);
    }
    padded_portable::<LD>(a, n, rel_pivot)
}

/// [`padded`] without the AVX-512 kernel: the portable elimination in a padded copy.
fn padded_portable<const LD: usize>(a: &mut [f64], n: usize, rel_pivot: f64) -> bool {
    // LD × LD, not 32 × 32: zeroing the whole largest buffer was 1 % of an evaluation.
    let mut store = [[0.0f64; LD]; LD];
    let buf = &mut store.as_flattened_mut()[..LD * n];
    for j in 0..n {
        buf[j * LD..j * LD + n].copy_from_slice(&a[j * n..(j + 1) * n]);
    }
    let ok = gauss_jordan_ld::<LD>(buf, n, rel_pivot);
    for j in 0..n {
        a[j * n..(j + 1) * n].copy_from_slice(&buf[j * LD..j * LD + n]);
    }
    ok && all_finite(a)
}

/// [`gauss_jordan_body`] on n columns of `LD` rows, the rows from n on zero (see [`padded`]).
#[inline(always)]
fn gauss_jordan_ld<const LD: usize>(a: &mut [f64], n: usize, rel_pivot: f64) -> bool {
    let (mut rows, mut mk) = ([0usize; LD], [0.0f64; LD]);
    gauss_jordan_strided(a, n, LD, rel_pivot, &mut rows[..n], &mut mk)
}

/// The portable body of [`gauss_jordan_inverse`].
#[inline(always)]
fn gauss_jordan_body(a: &mut [f64], n: usize, rel_pivot: f64) -> bool {
    let (mut rows, mut mk) = (vec![0usize; n], vec![0.0f64; n]);
    gauss_jordan_strided(a, n, n, rel_pivot, &mut rows, &mut mk) && a.iter().all(|v| v.is_finite())
}

/// The elimination on n columns of `ld` ≥ n rows (the rows from n on are padding, updated like
/// the others but never read into them), with `rows` (n) and `mk` (ld) as scratch. Whether the
/// result is finite is the caller's check.
#[inline(always)]
fn gauss_jordan_strided(
    a: &mut [f64],
    n: usize,
    ld: usize,
    rel_pivot: f64,
    rows: &mut [usize],
    mk: &mut [f64],
) -> bool {
    if a.iter().any(|v| !v.is_finite()) {
        return false;
    }
    let mut scale = 0.0f64;
    for k in 0..n {
        // The largest |a_ik| (in eight partial maxima: one running maximum is a chain of
        // dependent comparisons, and a maximum does not depend on the order), then its first
        // position. NaN compares false, so it is passed over as `f64::max` passes it over.
        let col = &a[k * ld + k..k * ld + n];
        let best = max_abs(col);
        let p = k + col.iter().position(|v| v.abs() == best).unwrap_or(0);
        scale = scale.max(best);
        if !(best.is_finite() && best > rel_pivot * scale) {
            return false;
        }
        rows[k] = p;
        if p != k {
            for j in 0..n {
                a.swap(k + j * ld, p + j * ld);
            }
        }
        mk.copy_from_slice(&a[k * ld..(k + 1) * ld]);
        let inv = 1.0 / mk[k];
        for j in 0..n {
            if j == k {
                continue;
            }
            let col = &mut a[j * ld..(j + 1) * ld];
            let akj = col[k] * inv;
            for i in 0..ld {
                col[i] -= mk[i] * akj;
            }
            col[k] = akj;
        }
        let col = &mut a[k * ld..(k + 1) * ld];
        for i in 0..ld {
            col[i] = -mk[i] * inv;
        }
        col[k] = inv;
    }
    // Row interchanges of A are column interchanges of A⁻¹, undone in reverse order.
    for k in (0..n).rev() {
        let p = rows[k];
        if p != k {
            for i in 0..n {
                a.swap(i + k * ld, i + p * ld);
            }
        }
    }
    true
}

/// Whether every entry is finite, in eight partial sums of x − x (0 for a finite x, NaN for an
/// infinite or NaN one, and NaN stays NaN): a vector loop, where `iter().all(is_finite)` is one
/// compare and branch per entry (it was a tenth of the inverse's time).
#[allow(clippy::eq_op)] // x − x is the point: 0 exactly when x is finite
pub fn all_finite(x: &[f64]) -> bool {
    let mut acc = [0.0f64; 8];
    let chunks = x.chunks_exact(8);
    let rest = chunks.remainder();
    for c in chunks {
        for l in 0..8 {
            acc[l] += c[l] - c[l];
        }
    }
    for (l, v) in rest.iter().enumerate() {
        acc[l] += v - v;
    }
    acc.iter().all(|a| *a == 0.0)
}

/// max |x_i| (0 for an empty slice), NaN passed over.
#[inline(always)]
fn max_abs(x: &[f64]) -> f64 {
    let mut m = [0.0f64; 8];
    let chunks = x.chunks_exact(8);
    let rest = chunks.remainder();
    for c in chunks {
        for l in 0..8 {
            let v = c[l].abs();
            m[l] = if v > m[l] { v } else { m[l] };
        }
    }
    for (l, v) in rest.iter().enumerate() {
        let v = v.abs();
        m[l] = if v > m[l] { v } else { m[l] };
    }
    m.iter().fold(0.0f64, |a, &b| if b > a { b } else { a })
}

/// Allows (the default) or forbids the AVX-512 builds of the kernels for the whole process.
/// Results are the same bit for bit either way; forbidding them is how that is checked.
pub fn set_wide_kernels(on: bool) {
    #[cfg(target_arch = "x86_64")]
    simd::allow(on);
    #[cfg(not(target_arch = "x86_64"))]
    let _ = on;
}

/// Wider vectors for the same arithmetic. Rust never contracts `a * b + c` into a fused
/// multiply-add, so code compiled for AVX-512 performs exactly the roundings of the baseline
/// build, lane by lane: the results are bitwise those of the portable path (tested), and a run
/// is reproducible across machines whichever path each of them takes.
#[cfg(target_arch = "x86_64")]
pub(crate) mod simd {
    use std::sync::atomic::{AtomicBool, Ordering};

    /// Cleared by [`super::set_wide_kernels`]: the shell's way to force the portable kernels
    /// (to check the bitwise identity on a whole run), since this crate reads no environment.
    static ALLOWED: AtomicBool = AtomicBool::new(true);

    pub fn allow(on: bool) {
        ALLOWED.store(on, Ordering::Relaxed);
    }

    /// Whether the wide path is used: the CPU has AVX-512F and it was not switched off.
    #[inline]
    pub fn wide() -> bool {
        ALLOWED.load(Ordering::Relaxed) && std::arch::is_x86_feature_detected!("avx512f")
    }

    /// Whether the AVX2 copies (the stationary integrals) are used: the CPU has AVX2 and
    /// the wide kernels were not switched off.
    #[inline]
    pub fn avx2() -> bool {
        ALLOWED.load(Ordering::Relaxed) && std::arch::is_x86_feature_detected!("avx2")
    }

    /// [`super::gauss_jordan_inverse`] compiled for AVX-512.
    ///
    /// # Safety
    /// The CPU must support AVX-512F ([`wide`]).
    #[target_feature(enable = "avx512f")]
    pub unsafe fn gauss_jordan_wide(a: &mut [f64], n: usize, rel_pivot: f64) -> bool {
        super::gauss_jordan_body(a, n, rel_pivot)
    }

    /// [`super::padded`]'s elimination in AVX-512 registers, bit for bit, on the unpadded
    /// n × n `a` (`linalg::inverse_zmm`).
    ///
    /// # Safety
    /// The CPU must support AVX-512F ([`wide`]); `LD` is the least of 8, 16, 24, 32 ≥ n.
    #[target_feature(enable = "avx512f")]
    pub unsafe fn gauss_jordan_padded_wide<const LD: usize>(
        a: &mut [f64],
        n: usize,
        rel_pivot: f64,
    ) -> bool {
        super::all_finite(a) && crate::linalg::inverse_zmm::gauss_jordan::<LD>(a, n, rel_pivot)
    }

    /// [`super::gemm_acc_ld`]'s tiles compiled for AVX-512.
    ///
    /// # Safety
    /// The CPU must support AVX-512F ([`wide`]).
    #[target_feature(enable = "avx512f")]
    #[allow(clippy::too_many_arguments)]
    pub unsafe fn gemm_wide(
        c: &mut [f64],
        ldc: usize,
        a: &[f64],
        lda: usize,
        b: &[f64],
        ldb: usize,
        m: usize,
        k: usize,
        n: usize,
    ) {
        super::gemm_tiles::<8>(c, ldc, a, lda, b, ldb, m, k, n)
    }
}

/// The portable body of [`gemm_acc_ld`], with column tiles of at most `NRMAX` (4 or 8).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn gemm_tiles<const NRMAX: usize>(
    c: &mut [f64],
    ldc: usize,
    a: &[f64],
    lda: usize,
    b: &[f64],
    ldb: usize,
    m: usize,
    k: usize,
    n: usize,
) {
    // Full tiles, then for a ragged edge one more full-size tile that overlaps the previous
    // one and stores only its new rows (columns): the overlapped entries are recomputed from
    // already updated values and discarded, the stored ones are computed exactly as by a
    // smaller tile. Smaller tiles only where the matrix itself is smaller than a tile.
    if k == 0 {
        return;
    }
    let mut jpos = 0;
    while let Some((j, nr, jskip)) = next_col_tile(&mut jpos, n, NRMAX) {
        let bp = &b[j * ldb..];
        let mut ipos = 0;
        while let Some((i, mr, iskip)) = next_tile(&mut ipos, m, 8) {
            let cc = &mut c[i + j * ldc..];
            let aa = &a[i..];
            let sk = (iskip, jskip);
            match (mr, nr) {
                (8, 8) => tile::<8, 8>(cc, ldc, aa, lda, bp, ldb, k, sk),
                (8, 6) => tile::<8, 6>(cc, ldc, aa, lda, bp, ldb, k, sk),
                (8, 4) => tile::<8, 4>(cc, ldc, aa, lda, bp, ldb, k, sk),
                (8, 2) => tile::<8, 2>(cc, ldc, aa, lda, bp, ldb, k, sk),
                (8, _) => tile::<8, 1>(cc, ldc, aa, lda, bp, ldb, k, sk),
                (4, 8) => tile::<4, 8>(cc, ldc, aa, lda, bp, ldb, k, sk),
                (4, 6) => tile::<4, 6>(cc, ldc, aa, lda, bp, ldb, k, sk),
                (4, 4) => tile::<4, 4>(cc, ldc, aa, lda, bp, ldb, k, sk),
                (4, 2) => tile::<4, 2>(cc, ldc, aa, lda, bp, ldb, k, sk),
                (4, _) => tile::<4, 1>(cc, ldc, aa, lda, bp, ldb, k, sk),
                (2, 8) => tile::<2, 8>(cc, ldc, aa, lda, bp, ldb, k, sk),
                (2, 6) => tile::<2, 6>(cc, ldc, aa, lda, bp, ldb, k, sk),
                (2, 4) => tile::<2, 4>(cc, ldc, aa, lda, bp, ldb, k, sk),
                (2, 2) => tile::<2, 2>(cc, ldc, aa, lda, bp, ldb, k, sk),
                (2, _) => tile::<2, 1>(cc, ldc, aa, lda, bp, ldb, k, sk),
                (_, 8) => tile::<1, 8>(cc, ldc, aa, lda, bp, ldb, k, sk),
                (_, 6) => tile::<1, 6>(cc, ldc, aa, lda, bp, ldb, k, sk),
                (_, 4) => tile::<1, 4>(cc, ldc, aa, lda, bp, ldb, k, sk),
                (_, 2) => tile::<1, 2>(cc, ldc, aa, lda, bp, ldb, k, sk),
                _ => tile::<1, 1>(cc, ldc, aa, lda, bp, ldb, k, sk),
            }
        }
    }
}

/// The next column tile: as [`next_tile`], except that six columns left after full tiles of
/// eight are one exact tile of six (for n = 22 the overlapping tile of eight recomputed two
/// columns of every product, 8 % of its work). Tile shapes do not change any entry's sum.
#[inline(always)]
fn next_col_tile(pos: &mut usize, len: usize, full: usize) -> Option<(usize, usize, usize)> {
    let s = *pos;
    if full == 8 && len > 8 && len.checked_sub(s) == Some(6) {
        *pos = len;
        return Some((s, 6, 0));
    }
    next_tile(pos, len, full)
}

/// The next tile along a dimension of length `len` from `*pos`: `(start, size, skip)`.
#[inline(always)]
fn next_tile(pos: &mut usize, len: usize, full: usize) -> Option<(usize, usize, usize)> {
    let s = *pos;
    if s >= len {
        return None;
    }
    if len >= full {
        if s + full <= len {
            *pos = s + full;
            return Some((s, full, 0));
        }
        *pos = len;
        return Some((len - full, full, full - (len - s)));
    }
    let size = match len - s {
        1 => 1,
        2 | 3 => 2,
        4..=7 => 4,
        _ => 8,
    };
    *pos = s + size;
    Some((s, size, 0))
}

/// One `MR × NR` tile of [`gemm_acc_ld`], kept in registers over k; the first `skip.0` rows
/// and `skip.1` columns are computed but not stored (overlap with the previous tile).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn tile<const MR: usize, const NR: usize>(
    c: &mut [f64],
    ldc: usize,
    a: &[f64],
    lda: usize,
    b: &[f64],
    ldb: usize,
    k: usize,
    skip: (usize, usize),
) {
    let mut acc = [[0.0f64; MR]; NR];
    for jj in 0..NR {
        acc[jj].copy_from_slice(&c[jj * ldc..jj * ldc + MR]);
    }
    let bcols: [&[f64]; NR] = std::array::from_fn(|jj| &b[jj * ldb..jj * ldb + k]);
    for p in 0..k {
        let ap: &[f64; MR] = a[p * lda..p * lda + MR].try_into().expect("tile rows");
        for jj in 0..NR {
            let bpj = bcols[jj][p];
            for ii in 0..MR {
                acc[jj][ii] += bpj * ap[ii];
            }
        }
    }
    // Constant indices into `acc` (a dynamic slice of it would keep it out of registers).
    for jj in 0..NR {
        if jj >= skip.1 {
            let col = &mut c[jj * ldc..jj * ldc + MR];
            for ii in 0..MR {
                if ii >= skip.0 {
                    col[ii] = acc[jj][ii];
                }
            }
        }
    }
}

/// Aᵀ B (a transposed copy of A, then the tiled product).
pub fn mul_tn(a: &Cm, b: &Cm) -> Cm {
    assert_eq!(a.r, b.r, "mul_tn: inner dimensions");
    mul(&a.t(), b)
}

/// A Bᵀ.
pub fn mul_nt(a: &Cm, b: &Cm) -> Cm {
    assert_eq!(a.c, b.c, "mul_nt: inner dimensions");
    mul(a, &b.t())
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::linalg::test_rng::lcg;

    #[test]
    fn tiled_product_is_bitwise_the_axpy_loop() {
        let mut s = 5u64;
        for (r, k, c) in [
            (1, 1, 1),
            (3, 5, 2),
            (22, 22, 22),
            (5, 7, 14),
            (3, 4, 30),
            (22, 4, 22),
            (7, 22, 4),
            (44, 9, 13),
            (9, 3, 9),
            (17, 5, 10),
            (8, 0, 8),
            (9, 0, 3),
        ] {
            let a = Cm::from_fn(r, k, |_, _| {
                lcg(&mut s) * 10f64.powi((lcg(&mut s) * 20.0) as i32)
            });
            let b = Cm::from_fn(k, c, |_, _| lcg(&mut s));
            let mut plain = Cm::zeros(r, c);
            for j in 0..c {
                for p in 0..k {
                    axpy(
                        b[(p, j)],
                        &a.v[p * r..(p + 1) * r],
                        &mut plain.v[j * r..(j + 1) * r],
                    );
                }
            }
            let tiled = mul(&a, &b);
            let same =
                |x: &[f64], y: &[f64]| x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits());
            assert!(same(&tiled.v, &plain.v), "{r}×{k}×{c}");
            // Both instruction sets, whichever the dispatcher picks on this machine.
            // Both tile shapes in portable code on every machine, and the AVX-512 build where
            // the CPU has it.
            {
                type Tiles =
                    fn(&mut [f64], usize, &[f64], usize, &[f64], usize, usize, usize, usize);
                for (name, tiles) in [
                    ("4-column", gemm_tiles::<4> as Tiles),
                    ("8-column", gemm_tiles::<8> as Tiles),
                ] {
                    let mut narrow = Cm::zeros(r, c);
                    tiles(&mut narrow.v, r, &a.v, r, &b.v, k, r, k, c);
                    assert!(same(&narrow.v, &plain.v), "portable {name} {r}×{k}×{c}");
                }
            }
            #[cfg(target_arch = "x86_64")]
            if simd::wide() {
                let mut wide = Cm::zeros(r, c);
                // SAFETY: checked by `wide()`.
                unsafe { simd::gemm_wide(&mut wide.v, r, &a.v, r, &b.v, k, r, k, c) };
                assert!(same(&wide.v, &plain.v), "AVX-512 {r}×{k}×{c}");
            }
        }
    }

    #[test]
    fn strided_product_touches_only_its_block() {
        // C[2..7, 1..4] += A[1..6, 0..3] B[0..3, 2..5] inside larger matrices.
        let mut s = 9u64;
        let a = Cm::from_fn(8, 5, |_, _| lcg(&mut s));
        let b = Cm::from_fn(4, 6, |_, _| lcg(&mut s));
        let c0 = Cm::from_fn(9, 5, |_, _| lcg(&mut s));
        let mut c = c0.clone();
        gemm_acc_ld(
            &mut c.v[2 + 9..],
            9,
            &a.v[1..],
            8,
            &b.v[2 * 4..],
            4,
            5,
            3,
            3,
        );
        for j in 0..5 {
            for i in 0..9 {
                let want = if (2..7).contains(&i) && (1..4).contains(&j) {
                    let mut acc = c0[(i, j)];
                    for p in 0..3 {
                        acc += b[(p, j + 1)] * a[(i - 1, p)];
                    }
                    acc
                } else {
                    c0[(i, j)]
                };
                assert_eq!(c[(i, j)].to_bits(), want.to_bits(), "({i}, {j})");
            }
        }
    }

    #[test]
    fn gauss_jordan_inverts_and_refuses_singular_matrices() {
        let mut s = 4u64;
        // Every padded width (8, 16, 24, 32) at and between its edges, and the unpadded path.
        let sizes = [1usize, 2, 5, 8, 9, 16, 17, 22, 24, 25, 26, 32, 33];
        for (trial, n) in sizes
            .iter()
            .chain(&sizes)
            .chain(&sizes)
            .copied()
            .enumerate()
        {
            // Random with a permutation-heavy structure so that pivoting matters; every other
            // draw also with exact zeros and negative zeros (signs of zero must survive).
            let sparse = trial % 2 == 1;
            let a = Cm::from_fn(n, n, |i, j| {
                let x = lcg(&mut s);
                let shift = if (i + 1) % n == j { 3.0 } else { 0.0 };
                match (sparse, (x * 10.0) as u32) {
                    (true, 0..=2) if shift == 0.0 => 0.0,
                    (true, 3) if shift == 0.0 => -0.0,
                    _ => x - 0.5 + shift,
                }
            });
            let mut inv = a.clone();
            assert!(gauss_jordan_inverse(&mut inv.v, n, 1e-14), "n = {n}");
            let prod = mul(&a, &inv);
            for j in 0..n {
                for i in 0..n {
                    let want = if i == j { 1.0 } else { 0.0 };
                    assert!(
                        (prod[(i, j)] - want).abs() < 1e-12,
                        "n = {n}: ({i}, {j}) {}",
                        prod[(i, j)]
                    );
                }
            }
            // The padded (and, on x86-64, wide) path and the unpadded one against the
            // textbook elimination, bit for bit.
            let mut portable = a.clone();
            assert!(gauss_jordan_body(&mut portable.v, n, 1e-14));
            let mut textbook = a.clone();
            assert!(textbook_gauss_jordan(&mut textbook.v, n, 1e-14));
            // The portable padded copy too, which the dispatcher skips on an AVX-512 machine.
            let mut padded_copy = a.clone();
            let ok = match n {
                1..=8 => padded_portable::<8>(&mut padded_copy.v, n, 1e-14),
                9..=16 => padded_portable::<16>(&mut padded_copy.v, n, 1e-14),
                17..=24 => padded_portable::<24>(&mut padded_copy.v, n, 1e-14),
                25..=32 => padded_portable::<32>(&mut padded_copy.v, n, 1e-14),
                _ => gauss_jordan_body(&mut padded_copy.v, n, 1e-14),
            };
            assert!(ok, "n = {n}");
            for (path, got) in [
                ("unpadded", &portable),
                ("dispatched", &inv),
                ("portable padded", &padded_copy),
            ] {
                assert!(
                    same_bits(&got.v, &textbook.v),
                    "n = {n}: the {path} elimination is not bitwise the textbook one"
                );
            }
        }
        // Entries of equal magnitude (±1, ±2): ties for the pivot (certainly on the first
        // step), which go to the first row in the interchanged order.
        for n in [5usize, 13, 22, 30] {
            let a = Cm::from_fn(n, n, |_, _| match (lcg(&mut s) * 8.0 + 4.0) as u32 {
                0 | 1 => -2.0,
                2 | 3 => -1.0,
                4 | 5 => 1.0,
                _ => 2.0,
            });
            let (mut inv, mut textbook) = (a.clone(), a.clone());
            let ok = textbook_gauss_jordan(&mut textbook.v, n, 1e-14);
            assert_eq!(gauss_jordan_inverse(&mut inv.v, n, 1e-14), ok, "n = {n}");
            if ok {
                assert!(
                    same_bits(&inv.v, &textbook.v),
                    "n = {n}: ties broken differently from the textbook elimination"
                );
            }
        }
        // A tie after an interchange: the first pivot is row 2, so rows 0 and 2 trade places;
        // the second column then ties between row 1 (second in the interchanged order) and
        // row 0 (now third), and the textbook takes row 1, not the lowest row by index. The
        // pivot row's zero in that column leaves the tie exact through the first update.
        for n in [3usize, 5, 13, 22, 30] {
            let a = Cm::from_fn(n, n, |i, j| match (i, j) {
                (2, 0) => 4.0,
                (2, 1) => 0.0,
                (0, 1) => 3.0,
                (1, 1) => -3.0,
                _ => lcg(&mut s) - 0.5,
            });
            let (mut inv, mut textbook) = (a.clone(), a.clone());
            assert!(textbook_gauss_jordan(&mut textbook.v, n, 1e-14), "n = {n}");
            assert!(gauss_jordan_inverse(&mut inv.v, n, 1e-14), "n = {n}");
            // Pivoting on row 0 instead gives other roundings: the test can tell them apart.
            let mut other = a.clone();
            for j in 0..n {
                other.v.swap(j * n, j * n + 1);
            }
            assert!(textbook_gauss_jordan(&mut other.v, n, 1e-14));
            let swapped_back =
                Cm::from_fn(n, n, |i, j| other[(i, [1, 0].get(j).map_or(j, |&c| c))]);
            assert!(
                !same_bits(&swapped_back.v, &textbook.v),
                "n = {n}: both tie-breaks give the same bits, the case tests nothing"
            );
            assert!(
                same_bits(&inv.v, &textbook.v),
                "n = {n}: a tie after an interchange broken differently from the textbook"
            );
        }
        // Rank 1 and a NaN: refused.
        let mut r1 = Cm::from_fn(4, 4, |i, j| (i + 1) as f64 * (j + 2) as f64);
        assert!(!gauss_jordan_inverse(&mut r1.v, 4, 1e-14));
        let mut nan = Cm::from_fn(3, 3, |i, j| if i == j { 1.0 } else { 0.0 });
        nan[(1, 1)] = f64::NAN;
        assert!(!gauss_jordan_inverse(&mut nan.v, 3, 1e-14));
    }

    /// Whether `x` and `y` hold the same numbers bit for bit (signs of zero and NaN payloads
    /// included).
    fn same_bits(x: &[f64], y: &[f64]) -> bool {
        x.len() == y.len() && x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits())
    }

    /// Gauss–Jordan with partial pivoting as in a textbook: the row interchange in every
    /// column, then each column's update, then its entry in the pivot row. The reference for
    /// the order of the operations on each entry.
    fn textbook_gauss_jordan(a: &mut [f64], n: usize, rel_pivot: f64) -> bool {
        let mut rows = vec![0usize; n];
        let mut scale = 0.0f64;
        for k in 0..n {
            let best = a[k * n + k..(k + 1) * n].iter().fold(0.0f64, |m, v| {
                if v.abs() > m {
                    v.abs()
                } else {
                    m
                }
            });
            let p = k + a[k * n + k..(k + 1) * n]
                .iter()
                .position(|v| v.abs() == best)
                .unwrap_or(0);
            scale = scale.max(best);
            if !(best.is_finite() && best > rel_pivot * scale) {
                return false;
            }
            rows[k] = p;
            for j in 0..n {
                a.swap(k + j * n, p + j * n);
            }
            let mk = a[k * n..(k + 1) * n].to_vec();
            let inv = 1.0 / mk[k];
            for j in (0..n).filter(|&j| j != k) {
                let col = &mut a[j * n..(j + 1) * n];
                let akj = col[k] * inv;
                for i in 0..n {
                    col[i] -= mk[i] * akj;
                }
                col[k] = akj;
            }
            let col = &mut a[k * n..(k + 1) * n];
            for i in 0..n {
                col[i] = -mk[i] * inv;
            }
            col[k] = inv;
        }
        for k in (0..n).rev() {
            for i in 0..n {
                a.swap(i + k * n, i + rows[k] * n);
            }
        }
        a.iter().all(|v| v.is_finite())
    }

    #[test]
    fn all_finite_finds_every_infinity_and_nan() {
        for len in [0usize, 1, 7, 8, 9, 22, 484] {
            let x = vec![1.5f64; len];
            assert!(all_finite(&x));
            for at in 0..len {
                for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                    let mut y = x.clone();
                    y[at] = bad;
                    assert!(!all_finite(&y), "{bad} at {at} of {len}");
                }
            }
        }
        assert!(all_finite(&[
            f64::MAX,
            -f64::MAX,
            f64::MIN_POSITIVE / 4.0,
            -0.0
        ]));
    }

    #[test]
    fn products_match_faer() {
        let mut s = 3u64;
        for (r, k, c) in [(1, 1, 1), (3, 5, 2), (22, 22, 22), (22, 4, 22), (7, 22, 4)] {
            let a = Cm::from_fn(r, k, |_, _| lcg(&mut s));
            let b = Cm::from_fn(k, c, |_, _| lcg(&mut s));
            let bt = b.t();
            let at = a.t();
            let want = a.to_mat() * b.to_mat();
            for (name, got) in [
                ("mul", mul(&a, &b)),
                ("mul_tn", mul_tn(&at, &b)),
                ("mul_nt", mul_nt(&a, &bt)),
            ] {
                let e = (got.to_mat() - &want).norm_l2();
                assert!(
                    e < 1e-14 * want.norm_l2().max(1.0),
                    "{name} {r}x{k}x{c}: {e:e}"
                );
            }
        }
    }

    #[test]
    fn norms_are_safe() {
        let m = Cm::from_fn(3, 2, |i, j| (i + 3 * j) as f64 - 2.0);
        let want = m.to_mat().norm_l2();
        assert!((m.fro() - want).abs() < 1e-15 * want);
        for scale in [1e-300, 1e300, 1e-170, 1e170] {
            let big = Cm::from_fn(3, 2, |i, j| scale * ((i + 3 * j) as f64 - 2.0));
            assert!(
                (big.fro() / (scale * want) - 1.0).abs() < 1e-14,
                "{scale:e}"
            );
        }
        assert_eq!(Cm::zeros(2, 2).fro(), 0.0);
        assert!(
            Cm::from_fn(1, 2, |_, j| if j == 0 { f64::NAN } else { 1.0 })
                .fro()
                .is_nan()
        );
        assert_eq!(
            Cm::from_fn(1, 2, |_, j| if j == 0 { f64::INFINITY } else { 1.0 }).fro(),
            f64::INFINITY
        );
        assert_eq!(m.norm1(), 1.0 + 2.0 + 3.0); // columns (−2, −1, 0) and (1, 2, 3)
    }
}
