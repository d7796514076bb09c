//! Complex numbers and the small dense complex matrices of the margin computation (m × m with
//! m the number of loop channels: 4 at the plant input, the sensor count at its output). Own
//! arithmetic, in a fixed order, so that a margin is the same bits wherever the same loop is
//! evaluated.

use std::ops::{Add, AddAssign, Div, Mul, Neg, Sub};

/// A complex number.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct C {
    pub re: f64,
    pub im: f64,
}

impl C {
    pub const ZERO: C = C { re: 0.0, im: 0.0 };
    pub const ONE: C = C { re: 1.0, im: 0.0 };
    pub fn new(re: f64, im: f64) -> C {
        C { re, im }
    }
    pub fn conj(self) -> C {
        C::new(self.re, -self.im)
    }
    pub fn norm_sqr(self) -> f64 {
        self.re * self.re + self.im * self.im
    }
    pub fn abs(self) -> f64 {
        crate::math::hypot(self.re, self.im)
    }
    pub fn scale(self, s: f64) -> C {
        C::new(self.re * s, self.im * s)
    }
    /// 1/z (Smith's algorithm: no overflow for large |z|).
    pub fn inv(self) -> C {
        C::ONE / self
    }
    pub fn is_finite(self) -> bool {
        self.re.is_finite() && self.im.is_finite()
    }
    /// e^{iθ}.
    pub fn cis(theta: f64) -> C {
        let (s, c) = crate::math::sin_cos(theta);
        C::new(c, s)
    }
}

impl Add for C {
    type Output = C;
    fn add(self, o: C) -> C {
        C::new(self.re + o.re, self.im + o.im)
    }
}
impl AddAssign for C {
    fn add_assign(&mut self, o: C) {
        self.re += o.re;
        self.im += o.im;
    }
}
impl Sub for C {
    type Output = C;
    fn sub(self, o: C) -> C {
        C::new(self.re - o.re, self.im - o.im)
    }
}
impl Neg for C {
    type Output = C;
    fn neg(self) -> C {
        C::new(-self.re, -self.im)
    }
}
impl Mul for C {
    type Output = C;
    fn mul(self, o: C) -> C {
        C::new(
            self.re * o.re - self.im * o.im,
            self.re * o.im + self.im * o.re,
        )
    }
}
impl Div for C {
    type Output = C;
    fn div(self, o: C) -> C {
        if o.re.abs() >= o.im.abs() {
            let r = o.im / o.re;
            let d = o.re + o.im * r;
            C::new((self.re + self.im * r) / d, (self.im - self.re * r) / d)
        } else {
            let r = o.re / o.im;
            let d = o.re * r + o.im;
            C::new((self.re * r + self.im) / d, (self.im * r - self.re) / d)
        }
    }
}

/// A square complex matrix, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Cmat {
    pub m: usize,
    pub v: Vec<C>,
}

impl Cmat {
    pub fn zeros(m: usize) -> Cmat {
        Cmat {
            m,
            v: vec![C::ZERO; m * m],
        }
    }
    pub fn identity(m: usize) -> Cmat {
        let mut a = Cmat::zeros(m);
        for i in 0..m {
            a.v[i * m + i] = C::ONE;
        }
        a
    }
    #[inline]
    pub fn at(&self, i: usize, j: usize) -> C {
        self.v[i * self.m + j]
    }
    #[inline]
    pub fn set(&mut self, i: usize, j: usize, z: C) {
        self.v[i * self.m + j] = z;
    }
    pub fn is_finite(&self) -> bool {
        self.v.iter().all(|z| z.is_finite())
    }

    /// The inverse by Gauss–Jordan elimination with partial pivoting; `None` when a pivot
    /// vanishes (I + L singular: the loop has a closed-loop pole on the evaluated point).
    pub fn inverse(&self) -> Option<Cmat> {
        self.clone().into_inverse()
    }

    /// [`Self::inverse`], eliminating in `self`'s own storage (no copy) or, for the 4 × 4 of
    /// the plant input, in a fixed-size copy on the stack (see [`Square`]).
    pub fn into_inverse(mut self) -> Option<Cmat> {
        if self.m == 4 {
            #[cfg(target_arch = "x86_64")]
            let inv = if crate::linalg::dense::simd::wide() {
                // SAFETY: `wide()` checked that the CPU has AVX-512F.
                unsafe { wide::inverse4(&self.v) }
            } else {
                inverse4(&self.v)
            };
            #[cfg(not(target_arch = "x86_64"))]
            let inv = inverse4(&self.v);
            // The inverse in the storage of the matrix it replaces (one allocation less).
            self.v.copy_from_slice(&inv?);
            return Some(self);
        }
        let mut inv = Cmat::identity(self.m);
        gauss_jordan(&mut self, &mut inv).then_some(inv)
    }

    /// d_i a_ij / d_j: the diagonal similarity D A D⁻¹.
    pub fn scaled(&self, d: &[f64]) -> Cmat {
        let mut out = Cmat::zeros(self.m);
        scale_into(self, d, &mut out);
        out
    }

    /// The Frobenius norm of D A D⁻¹: an upper bound of σ̄(D A D⁻¹) that costs no
    /// eigenproblem.
    pub fn scaled_frobenius(&self, d: &[f64]) -> f64 {
        let m = self.m;
        let mut s = 0.0;
        for i in 0..m {
            for j in 0..m {
                let f = d[i] / d[j];
                s += self.v[i * m + j].norm_sqr() * f * f;
            }
        }
        s.sqrt()
    }
}

/// The storage the small kernels below are written against, once: the heap matrix of any
/// size, and [`Fixed`], whose constant size lets the compiler unroll the loops and drop the
/// index checks (a 4 × 4 complex inverse was mostly loop control and checks). Both run the
/// same operations in the same order, so they give the same bits (tested).
trait Square {
    fn size(&self) -> usize;
    fn get(&self, i: usize, j: usize) -> C;
    fn put(&mut self, i: usize, j: usize, z: C);
}

impl Square for Cmat {
    #[inline(always)]
    fn size(&self) -> usize {
        self.m
    }
    #[inline(always)]
    fn get(&self, i: usize, j: usize) -> C {
        self.v[i * self.m + j]
    }
    #[inline(always)]
    fn put(&mut self, i: usize, j: usize, z: C) {
        self.v[i * self.m + j] = z;
    }
}

/// An N × N complex matrix on the stack.
#[derive(Clone, Copy)]
struct Fixed<const N: usize>([[C; N]; N]);

impl<const N: usize> Fixed<N> {
    fn zeros() -> Self {
        Fixed([[C::ZERO; N]; N])
    }
    fn from_cmat(a: &Cmat) -> Self {
        assert_eq!(a.m, N);
        let mut out = Self::zeros();
        for (row, src) in out.0.iter_mut().zip(a.v.chunks_exact(N)) {
            row.copy_from_slice(src);
        }
        out
    }
}

impl<const N: usize> Square for Fixed<N> {
    #[inline(always)]
    fn size(&self) -> usize {
        N
    }
    #[inline(always)]
    fn get(&self, i: usize, j: usize) -> C {
        self.0[i][j]
    }
    #[inline(always)]
    fn put(&mut self, i: usize, j: usize, z: C) {
        self.0[i][j] = z;
    }
}

/// Gauss–Jordan elimination with partial pivoting of `a` (destroyed) into `inv`, which
/// enters as the identity; false when a pivot vanishes or is not finite.
///
/// Only the columns of `a` right of the pivot are updated: the pivot search and the
/// multipliers read `a` from the pivot's column on, and eliminating a column writes only that
/// column and those left of it, so the columns at and left of the pivot are never read again.
/// `inv` sees every operation of the full elimination in the same order: the result is
/// bitwise that of updating every column (tested against it).
#[inline(always)]
fn gauss_jordan<S: Square>(a: &mut S, inv: &mut S) -> bool {
    let m = a.size();
    for col in 0..m {
        // The last of equal pivots, as `max_by` gives.
        let Some(p) = (col..m).max_by(|&x, &y| {
            a.get(x, col)
                .norm_sqr()
                .partial_cmp(&a.get(y, col).norm_sqr())
                .unwrap_or(std::cmp::Ordering::Equal)
        }) else {
            return false;
        };
        let piv = a.get(p, col);
        if !(piv.norm_sqr() > 0.0) || !piv.is_finite() {
            return false;
        }
        if p != col {
            for j in col..m {
                let t = a.get(p, j);
                a.put(p, j, a.get(col, j));
                a.put(col, j, t);
            }
            for j in 0..m {
                let t = inv.get(p, j);
                inv.put(p, j, inv.get(col, j));
                inv.put(col, j, t);
            }
        }
        let pinv = piv.inv();
        for j in col + 1..m {
            a.put(col, j, a.get(col, j) * pinv);
        }
        for j in 0..m {
            inv.put(col, j, inv.get(col, j) * pinv);
        }
        for r in 0..m {
            if r == col {
                continue;
            }
            let f = a.get(r, col);
            if f == C::ZERO {
                continue;
            }
            for j in col + 1..m {
                a.put(r, j, a.get(r, j) - f * a.get(col, j));
            }
            for j in 0..m {
                inv.put(r, j, inv.get(r, j) - f * inv.get(col, j));
            }
        }
    }
    true
}

/// [`gauss_jordan`] of a 4 × 4 (row-major `v`), with the real and imaginary parts in
/// separate arrays so that a row operation is a few four-wide vector operations (each complex
/// product as `C` forms it: a·b − c·d and a·d + c·b, then the subtraction from the entry).
/// Every row operation here spans the whole row, the columns at and left of the pivot
/// included, unlike [`gauss_jordan`]'s: a row operation mixes entries of one column only and
/// those columns are never read again, so the extra entries change nothing else; the inverse
/// is bitwise [`gauss_jordan`]'s (tested).
#[inline(always)]
fn inverse4(v: &[C]) -> Option<[C; 16]> {
    const M: usize = 4;
    assert_eq!(v.len(), M * M);
    let (mut ar, mut ai) = ([[0.0f64; M]; M], [[0.0f64; M]; M]);
    let (mut vr, mut vi) = ([[0.0f64; M]; M], [[0.0f64; M]; M]);
    for i in 0..M {
        for j in 0..M {
            ar[i][j] = v[i * M + j].re;
            ai[i][j] = v[i * M + j].im;
        }
        vr[i][i] = 1.0;
    }
    for col in 0..M {
        let norm = |x: usize| C::new(ar[x][col], ai[x][col]).norm_sqr();
        let p = (col..M)
            .max_by(|&x, &y| {
                norm(x)
                    .partial_cmp(&norm(y))
                    .unwrap_or(std::cmp::Ordering::Equal)
            })
            .unwrap_or(col);
        let piv = C::new(ar[p][col], ai[p][col]);
        if !(piv.norm_sqr() > 0.0) || !piv.is_finite() {
            return None;
        }
        if p != col {
            ar.swap(p, col);
            ai.swap(p, col);
            vr.swap(p, col);
            vi.swap(p, col);
        }
        let q = piv.inv();
        for (xr, xi) in [(&mut ar, &mut ai), (&mut vr, &mut vi)] {
            for j in 0..M {
                let (a, b) = (xr[col][j], xi[col][j]);
                xr[col][j] = a * q.re - b * q.im;
                xi[col][j] = a * q.im + b * q.re;
            }
        }
        for r in 0..M {
            if r == col {
                continue;
            }
            let f = C::new(ar[r][col], ai[r][col]);
            if f == C::ZERO {
                continue;
            }
            for (xr, xi) in [(&mut ar, &mut ai), (&mut vr, &mut vi)] {
                for j in 0..M {
                    let (br, bi) = (xr[col][j], xi[col][j]);
                    xr[r][j] -= f.re * br - f.im * bi;
                    xi[r][j] -= f.re * bi + f.im * br;
                }
            }
        }
    }
    let mut out = [C::ZERO; 16];
    for i in 0..M {
        for j in 0..M {
            out[i * M + j] = C::new(vr[i][j], vi[i][j]);
        }
    }
    Some(out)
}

/// out = D A D⁻¹ (d_i a_ij / d_j).
#[inline(always)]
fn scale_into<S: Square>(a: &Cmat, d: &[f64], out: &mut S) {
    let m = out.size();
    assert!(a.m == m && d.len() == m);
    for i in 0..m {
        for j in 0..m {
            out.put(i, j, a.v[i * m + j].scale(d[i] / d[j]));
        }
    }
}

/// g = Aᴴ A (Hermitian, positive semi-definite; g enters as zeros).
#[inline(always)]
fn gram<S: Square>(a: &S, g: &mut S) {
    let m = a.size();
    for i in 0..m {
        for j in i..m {
            let mut s = C::ZERO;
            for k in 0..m {
                s += a.get(k, i).conj() * a.get(k, j);
            }
            g.put(i, j, s);
            g.put(j, i, s.conj());
        }
        let d = g.get(i, i);
        g.put(i, i, C::new(d.re, 0.0));
    }
}

/// The largest singular value σ̄ of `a` with its left and right singular vectors (u, v):
/// a v = σ̄ u, from the Hermitian eigenproblem of aᴴa by cyclic Jacobi rotations, which is
/// accurate also when the largest singular value is (nearly) multiple, as it is at the optimal
/// D-scaling of a μ bound.
pub fn sigma_max(a: &Cmat) -> (f64, Vec<C>, Vec<C>) {
    if a.m == 4 {
        return sigma_max_in(&Fixed::<4>::from_cmat(a));
    }
    sigma_max_in(a)
}

/// [`sigma_max`] of D A D⁻¹ (formed on the stack for a 4 × 4).
pub fn sigma_max_scaled(a: &Cmat, d: &[f64]) -> (f64, Vec<C>, Vec<C>) {
    if a.m == 4 {
        let mut s = Fixed::<4>::zeros();
        scale_into(a, d, &mut s);
        return sigma_max_in(&s);
    }
    sigma_max_in(&a.scaled(d))
}

/// [`sigma_max`]'s σ̄ alone, for the callers that read no singular vector: the rotations are
/// not accumulated (the eigenvalues never depend on them), so the value is bitwise
/// `sigma_max(a).0` at about two thirds of the work.
pub fn sigma_max_value(a: &Cmat) -> f64 {
    if a.m == 4 {
        return sigma_value_in(&Fixed::<4>::from_cmat(a));
    }
    sigma_value_in(a)
}

/// [`sigma_max_value`] of D A D⁻¹.
pub fn sigma_max_scaled_value(a: &Cmat, d: &[f64]) -> f64 {
    if a.m == 4 {
        let mut s = Fixed::<4>::zeros();
        scale_into(a, d, &mut s);
        return sigma_value_in(&s);
    }
    sigma_value_in(&a.scaled(d))
}

/// The index of the largest diagonal entry of the diagonalised `h` (the last of equal ones,
/// as `max_by` gives).
#[inline(always)]
fn top_index<S: Square>(h: &S) -> usize {
    (0..h.size())
        .max_by(|&x, &y| {
            h.get(x, x)
                .re
                .partial_cmp(&h.get(y, y).re)
                .unwrap_or(std::cmp::Ordering::Equal)
        })
        .unwrap_or(0)
}

#[inline(always)]
fn sigma_value_in<S: Square + Clone>(a: &S) -> f64 {
    let mut h = a.clone();
    zero(&mut h);
    gram(a, &mut h);
    let mut none = a.clone();
    jacobi::<S, false>(&mut h, &mut none);
    let top = top_index(&h);
    h.get(top, top).re.max(0.0).sqrt()
}

#[inline(always)]
fn sigma_max_in<S: Square + Clone>(a: &S) -> (f64, Vec<C>, Vec<C>) {
    let m = a.size();
    let mut h = a.clone();
    zero(&mut h);
    gram(a, &mut h);
    let mut vecs = h.clone();
    identity(&mut vecs);
    jacobi::<S, true>(&mut h, &mut vecs);
    let top = top_index(&h);
    let sigma = h.get(top, top).re.max(0.0).sqrt();
    let v: Vec<C> = (0..m).map(|i| vecs.get(i, top)).collect();
    // A v.
    let av: Vec<C> = (0..m)
        .map(|i| {
            let mut s = C::ZERO;
            for (j, vj) in v.iter().enumerate() {
                s += a.get(i, j) * *vj;
            }
            s
        })
        .collect();
    let u = if sigma > 0.0 {
        av.iter().map(|z| z.scale(1.0 / sigma)).collect()
    } else {
        v.clone()
    };
    (sigma, u, v)
}

#[inline(always)]
fn zero<S: Square>(a: &mut S) {
    for i in 0..a.size() {
        for j in 0..a.size() {
            a.put(i, j, C::ZERO);
        }
    }
}

#[inline(always)]
fn identity<S: Square>(a: &mut S) {
    for i in 0..a.size() {
        for j in 0..a.size() {
            a.put(i, j, if i == j { C::ONE } else { C::ZERO });
        }
    }
}

/// Eigenvalues and eigenvectors (columns) of a Hermitian matrix by cyclic Jacobi rotations.
pub fn hermitian_eigen(h: &Cmat) -> (Vec<f64>, Cmat) {
    let m = h.m;
    let mut a = h.clone();
    let mut v = Cmat::identity(m);
    jacobi::<Cmat, true>(&mut a, &mut v);
    ((0..m).map(|i| a.at(i, i).re).collect(), v)
}

/// The rotations of [`hermitian_eigen`] on `a` (diagonalised in place), accumulated into `v`
/// when `VECTORS` (`v` is not touched otherwise).
#[inline(always)]
fn jacobi<S: Square, const VECTORS: bool>(a: &mut S, v: &mut S) {
    let m = a.size();
    let scale: f64 = (0..m)
        .map(|i| a.get(i, i).re.abs())
        .sum::<f64>()
        .max(f64::MIN_POSITIVE);
    for _sweep in 0..30 {
        let mut rotated = false;
        for p in 0..m {
            for q in p + 1..m {
                let g = a.get(p, q);
                let r = g.abs();
                // Converged: the entry is below rounding of its diagonal (or of the matrix).
                let small = 1e-16 * (a.get(p, p).re.abs() * a.get(q, q).re.abs()).sqrt();
                if r <= small.max(1e-300 * scale) || r <= 1e-18 * scale {
                    continue;
                }
                rotated = true;
                // Phase e^{iφ} = g/r makes the (p, q) entry real; then a real rotation.
                let ph = g.scale(1.0 / r);
                let app = a.get(p, p).re;
                let aqq = a.get(q, q).re;
                let tau = (aqq - app) / (2.0 * r);
                let t = if tau >= 0.0 {
                    1.0 / (tau + (1.0 + tau * tau).sqrt())
                } else {
                    -1.0 / (-tau + (1.0 + tau * tau).sqrt())
                };
                let c = 1.0 / (1.0 + t * t).sqrt();
                let s = t * c;
                // U = D R with D = diag(1, e^{−iφ}) on (p, q) (making the entry real) and the
                // real rotation R = [[c, s], [−s, c]]: Uᴴ A U zeroes (p, q).
                let upp = C::new(c, 0.0);
                let upq = C::new(s, 0.0);
                let uqp = ph.conj().scale(-s);
                let uqq = ph.conj().scale(c);
                // A ← A U (columns p, q).
                for i in 0..m {
                    let aip = a.get(i, p);
                    let aiq = a.get(i, q);
                    a.put(i, p, aip * upp + aiq * uqp);
                    a.put(i, q, aip * upq + aiq * uqq);
                    if VECTORS {
                        let vip = v.get(i, p);
                        let viq = v.get(i, q);
                        v.put(i, p, vip * upp + viq * uqp);
                        v.put(i, q, vip * upq + viq * uqq);
                    }
                }
                // A ← Uᴴ A (rows p, q).
                for j in 0..m {
                    let apj = a.get(p, j);
                    let aqj = a.get(q, j);
                    a.put(p, j, upp.conj() * apj + uqp.conj() * aqj);
                    a.put(q, j, upq.conj() * apj + uqq.conj() * aqj);
                }
                a.put(p, q, C::ZERO);
                a.put(q, p, C::ZERO);
                let (pp, qq) = (a.get(p, p).re, a.get(q, q).re);
                a.put(p, p, C::new(pp, 0.0));
                a.put(q, q, C::new(qq, 0.0));
            }
        }
        if !rotated {
            break;
        }
    }
}

/// Osborne's balancing: the diagonal D (d₀ = 1) that makes the off-diagonal row and column
/// norms of D A D⁻¹ equal, which nearly minimises its Frobenius norm. σ̄(D A D⁻¹) is then a
/// cheap upper bound of μ(A) and the start of the optimised scaling.
pub fn osborne(a: &Cmat) -> Vec<f64> {
    osborne_sweeps(a, 8)
}

/// [`osborne`] with at most `sweeps` sweeps.
pub fn osborne_sweeps(a: &Cmat, sweeps: usize) -> Vec<f64> {
    with_norms(a, |norms, m| osborne_of(norms, m, sweeps))
}

/// ‖D A D⁻¹‖_F with D of [`osborne_sweeps`]`(a, sweeps)`: the cheapest bound of the sweep,
/// bitwise `a.scaled_frobenius(&osborne_sweeps(a, sweeps))`, from one table of |a_ij|².
pub fn balanced_frobenius(a: &Cmat, sweeps: usize) -> f64 {
    with_norms(a, |norms, m| {
        let d = osborne_of(norms, m, sweeps);
        scaled_frobenius_of(norms, m, &d)
    })
}

/// [`balanced_frobenius`] of every matrix of `ms` (all of one size), in order. The 4 × 4s
/// of the plant input go eight at a time through [`balanced_frobenius_lanes`], one matrix per
/// vector lane: a single matrix's balancing is a chain of dependent divisions and square
/// roots (each row's scale waits for the previous row's), which leaves the divider idle most
/// of the time; eight independent chains side by side fill it.
pub fn balanced_frobenius_all(ms: &[Cmat], sweeps: usize) -> Vec<f64> {
    const L: usize = LANES;
    if ms.is_empty() || ms.iter().any(|m| m.m != 4) {
        return ms.iter().map(|m| balanced_frobenius(m, sweeps)).collect();
    }
    let mut out = Vec::with_capacity(ms.len());
    for chunk in ms.chunks(L) {
        let mut norms = [[0.0f64; L]; 16];
        for l in 0..L {
            // A short last chunk repeats its last matrix in the spare lanes (discarded).
            let a = &chunk[l.min(chunk.len() - 1)];
            for (x, z) in a.v.iter().enumerate() {
                norms[x][l] = z.norm_sqr();
            }
        }
        #[cfg(target_arch = "x86_64")]
        let v = if crate::linalg::dense::simd::wide() {
            // SAFETY: `wide()` checked that the CPU has AVX-512F.
            unsafe { wide::balanced_frobenius_lanes(&norms, sweeps) }
        } else {
            balanced_frobenius_lanes(&norms, sweeps)
        };
        #[cfg(not(target_arch = "x86_64"))]
        let v = balanced_frobenius_lanes(&norms, sweeps);
        out.extend_from_slice(&v[..chunk.len()]);
    }
    out
}

/// Matrices per call of [`balanced_frobenius_lanes`]: one AVX-512 register of f64.
const LANES: usize = 8;

/// [`osborne_of`] and [`scaled_frobenius_of`] for m = 4 on `LANES` matrices at once (`norms`
/// entry by entry, lane by lane): every lane performs its matrix's operations in their
/// order, the data-dependent steps of the scalar code (a row not rescaled when a norm
/// vanishes, the sweeps ending when no scale moved by 1e-3, the fall-back to D = I when a
/// scale is not finite or not positive) becoming per-lane selections, so each lane's result is
/// bitwise the scalar one (tested).
#[inline(always)]
fn balanced_frobenius_lanes(norms: &[[f64; LANES]; 16], sweeps: usize) -> [f64; LANES] {
    const L: usize = LANES;
    const M: usize = 4;
    let mut d = [[1.0f64; L]; M];
    // Lanes whose scalar loop would still be sweeping.
    let mut active = [true; L];
    for _ in 0..sweeps {
        let mut changed = [false; L];
        for i in 0..M {
            let (mut r, mut c) = ([0.0f64; L], [0.0f64; L]);
            for j in 0..M {
                if j != i {
                    for l in 0..L {
                        r[l] += norms[i * M + j][l] * (d[i][l] / d[j][l]).powi(2);
                        c[l] += norms[j * M + i][l] * (d[j][l] / d[i][l]).powi(2);
                    }
                }
            }
            for l in 0..L {
                let f = (c[l] / r[l]).sqrt().sqrt();
                let apply = active[l] && r[l] > 0.0 && c[l] > 0.0;
                changed[l] |= apply && (f - 1.0).abs() > 1e-3;
                d[i][l] = if apply { d[i][l] * f } else { d[i][l] };
            }
        }
        for l in 0..L {
            active[l] &= changed[l];
        }
        if !active.iter().any(|a| *a) {
            break;
        }
    }
    let mut out = [0.0f64; L];
    for l in 0..L {
        let d0 = d[0][l];
        let mut dl = [0.0f64; M];
        for k in 0..M {
            dl[k] = d[k][l] / d0;
        }
        if !dl.iter().all(|x| x.is_finite() && *x > 0.0) {
            dl = [1.0; M];
        }
        let mut s = 0.0;
        for i in 0..M {
            for j in 0..M {
                let f = dl[i] / dl[j];
                s += norms[i * M + j][l] * f * f;
            }
        }
        out[l] = s.sqrt();
    }
    out
}

#[cfg(target_arch = "x86_64")]
mod wide {
    use super::*;

    /// [`super::inverse4`] compiled for AVX-512.
    ///
    /// # Safety
    /// The CPU must support AVX-512F.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn inverse4(v: &[C]) -> Option<[C; 16]> {
        super::inverse4(v)
    }

    /// [`super::balanced_frobenius_lanes`] compiled for AVX-512.
    ///
    /// # Safety
    /// The CPU must support AVX-512F.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn balanced_frobenius_lanes(
        norms: &[[f64; LANES]; 16],
        sweeps: usize,
    ) -> [f64; LANES] {
        super::balanced_frobenius_lanes(norms, sweeps)
    }
}

/// Runs `f` on the table of |a_ij|² (row-major) and the size: formed once, not once per
/// sweep and per row and column as before (the same values, so the same bits), on the stack
/// and with a constant size for the 4 × 4 of the plant input.
#[inline(always)]
fn with_norms<R>(a: &Cmat, f: impl Fn(&[f64], usize) -> R) -> R {
    if a.m == 4 {
        let mut norms = [0.0f64; 16];
        for (n, z) in norms.iter_mut().zip(&a.v) {
            *n = z.norm_sqr();
        }
        return f(&norms, 4);
    }
    let norms: Vec<f64> = a.v.iter().map(|z| z.norm_sqr()).collect();
    f(&norms, a.m)
}

/// [`Cmat::scaled_frobenius`] from the |a_ij|² of [`with_norms`] (the same products).
#[inline(always)]
fn scaled_frobenius_of(norms: &[f64], m: usize, d: &[f64]) -> f64 {
    let mut s = 0.0;
    for i in 0..m {
        for j in 0..m {
            let f = d[i] / d[j];
            s += norms[i * m + j] * f * f;
        }
    }
    s.sqrt()
}

/// [`osborne_sweeps`] from the |a_ij|² of [`with_norms`].
#[inline(always)]
fn osborne_of(norms: &[f64], m: usize, sweeps: usize) -> Vec<f64> {
    let mut d: Vec<f64> = vec![1.0; m];
    for _ in 0..sweeps {
        let mut changed = false;
        for i in 0..m {
            let (mut r, mut c) = (0.0, 0.0);
            for j in 0..m {
                if j != i {
                    r += norms[i * m + j] * (d[i] / d[j]).powi(2);
                    c += norms[j * m + i] * (d[j] / d[i]).powi(2);
                }
            }
            if r > 0.0 && c > 0.0 {
                let f = (c / r).sqrt().sqrt();
                if (f - 1.0).abs() > 1e-3 {
                    changed = true;
                }
                d[i] *= f;
            }
        }
        if !changed {
            break;
        }
    }
    let d0 = d[0];
    d.iter_mut().for_each(|x| *x /= d0);
    if d.iter().all(|x| x.is_finite() && *x > 0.0) {
        d
    } else {
        vec![1.0; m]
    }
}

/// The upper bound of μ(A) for a diagonal complex perturbation: min over positive diagonal D of
/// σ̄(D A D⁻¹), from the start `d0`, by BFGS on log D with the gradient
/// ∂σ̄/∂ log d_k = σ̄ (|u_k|² − |v_k|²) (u, v the singular vectors). The function is convex in
/// log D; any D gives an upper bound, so the result is never below μ. Returns the bound and
/// its scaling.
pub fn mu_upper(a: &Cmat, d0: &[f64]) -> (f64, Vec<f64>) {
    let m = a.m;
    if m == 1 {
        return (a.at(0, 0).abs(), vec![1.0]);
    }
    let eval = |x: &[f64]| -> (f64, Vec<f64>) {
        let d: Vec<f64> = x.iter().map(|v| crate::math::exp(*v)).collect();
        let (s, u, v) = sigma_max_scaled(a, &d);
        let g = (0..m)
            .map(|k| s * (u[k].norm_sqr() - v[k].norm_sqr()))
            .collect();
        (s, g)
    };
    let mut x: Vec<f64> = d0.iter().map(|v| crate::math::ln(*v)).collect();
    let (mut f, mut g) = eval(&x);
    // Inverse Hessian approximation, started at a step that moves σ̄ by about 1 %.
    let mut hinv: Vec<f64> = vec![0.0; m * m];
    let h0 = 1.0 / f.max(1e-300);
    for i in 0..m {
        hinv[i * m + i] = h0;
    }
    for _ in 0..60 {
        let gn: f64 = g.iter().map(|v| v * v).sum::<f64>().sqrt();
        if !(gn > 1e-10 * f) {
            break;
        }
        let p: Vec<f64> = (0..m)
            .map(|i| -(0..m).map(|j| hinv[i * m + j] * g[j]).sum::<f64>())
            .collect();
        let slope: f64 = p.iter().zip(&g).map(|(a, b)| a * b).sum();
        let (p, slope) = if slope < 0.0 {
            (p, slope)
        } else {
            // Not a descent direction: restart from the gradient.
            for i in 0..m {
                for j in 0..m {
                    hinv[i * m + j] = if i == j { h0 } else { 0.0 };
                }
            }
            let p: Vec<f64> = g.iter().map(|v| -h0 * v).collect();
            let s: f64 = p.iter().zip(&g).map(|(a, b)| a * b).sum();
            (p, s)
        };
        let mut t = 1.0;
        let mut accepted = None;
        for _ in 0..30 {
            let xn: Vec<f64> = x.iter().zip(&p).map(|(a, b)| a + t * b).collect();
            let (fn_, gn_) = eval(&xn);
            if fn_ <= f + 1e-4 * t * slope {
                accepted = Some((xn, fn_, gn_));
                break;
            }
            t *= 0.5;
        }
        let Some((xn, fn_, gn_)) = accepted else {
            break;
        };
        let s: Vec<f64> = xn.iter().zip(&x).map(|(a, b)| a - b).collect();
        let y: Vec<f64> = gn_.iter().zip(&g).map(|(a, b)| a - b).collect();
        let sy: f64 = s.iter().zip(&y).map(|(a, b)| a * b).sum();
        let improvement = f - fn_;
        x = xn;
        f = fn_;
        g = gn_;
        if sy > 1e-300 {
            // BFGS update of the inverse Hessian.
            let hy: Vec<f64> = (0..m)
                .map(|i| (0..m).map(|j| hinv[i * m + j] * y[j]).sum())
                .collect();
            let yhy: f64 = y.iter().zip(&hy).map(|(a, b)| a * b).sum();
            for i in 0..m {
                for j in 0..m {
                    hinv[i * m + j] +=
                        (sy + yhy) * s[i] * s[j] / (sy * sy) - (hy[i] * s[j] + s[i] * hy[j]) / sy;
                }
            }
        }
        if improvement <= 1e-9 * f {
            break;
        }
    }
    let d: Vec<f64> = x.iter().map(|v| crate::math::exp(*v)).collect();
    (f, d)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::test_rng::lcg;

    fn random(m: usize, seed: &mut u64) -> Cmat {
        Cmat {
            m,
            v: (0..m * m).map(|_| C::new(lcg(seed), lcg(seed))).collect(),
        }
    }

    /// The inverse as it was before the fixed-size copy and the skipped columns: every column
    /// of both halves updated, in a heap copy.
    fn inverse_reference(a0: &Cmat) -> Option<Cmat> {
        let m = a0.m;
        let mut a = a0.clone();
        let mut inv = Cmat::identity(m);
        for col in 0..m {
            let p = (col..m).max_by(|&x, &y| {
                a.at(x, col)
                    .norm_sqr()
                    .partial_cmp(&a.at(y, col).norm_sqr())
                    .unwrap_or(std::cmp::Ordering::Equal)
            })?;
            let piv = a.at(p, col);
            if !(piv.norm_sqr() > 0.0) || !piv.is_finite() {
                return None;
            }
            if p != col {
                for j in 0..m {
                    a.v.swap(p * m + j, col * m + j);
                    inv.v.swap(p * m + j, col * m + j);
                }
            }
            let pinv = piv.inv();
            for j in 0..m {
                a.v[col * m + j] = a.v[col * m + j] * pinv;
                inv.v[col * m + j] = inv.v[col * m + j] * pinv;
            }
            for r in 0..m {
                if r == col {
                    continue;
                }
                let f = a.at(r, col);
                if f == C::ZERO {
                    continue;
                }
                for j in 0..m {
                    a.v[r * m + j] = a.v[r * m + j] - f * a.v[col * m + j];
                    inv.v[r * m + j] = inv.v[r * m + j] - f * inv.v[col * m + j];
                }
            }
        }
        Some(inv)
    }

    /// σ̄ and its vectors as before: the Jacobi rotations on heap matrices, vectors always.
    fn sigma_reference(a: &Cmat) -> (f64, Vec<C>, Vec<C>) {
        let m = a.m;
        let mut g = Cmat::zeros(m);
        gram(a, &mut g);
        let (lam, vecs) = hermitian_eigen(&g);
        let top = (0..m)
            .max_by(|&x, &y| {
                lam[x]
                    .partial_cmp(&lam[y])
                    .unwrap_or(std::cmp::Ordering::Equal)
            })
            .unwrap_or(0);
        let sigma = lam[top].max(0.0).sqrt();
        let v: Vec<C> = (0..m).map(|i| vecs.at(i, top)).collect();
        let av: Vec<C> = (0..m)
            .map(|i| {
                let mut s = C::ZERO;
                for j in 0..m {
                    s += a.at(i, j) * v[j];
                }
                s
            })
            .collect();
        let u = if sigma > 0.0 {
            av.iter().map(|z| z.scale(1.0 / sigma)).collect()
        } else {
            v.clone()
        };
        (sigma, u, v)
    }

    /// Osborne's balancing as before (|a_ij|² formed at every use), and the Frobenius bound.
    fn balanced_reference(a: &Cmat, sweeps: usize) -> f64 {
        let m = a.m;
        let mut d: Vec<f64> = vec![1.0; m];
        for _ in 0..sweeps {
            let mut changed = false;
            for i in 0..m {
                let (mut r, mut c) = (0.0, 0.0);
                for j in 0..m {
                    if j != i {
                        r += a.at(i, j).norm_sqr() * (d[i] / d[j]).powi(2);
                        c += a.at(j, i).norm_sqr() * (d[j] / d[i]).powi(2);
                    }
                }
                if r > 0.0 && c > 0.0 {
                    let f = (c / r).sqrt().sqrt();
                    if (f - 1.0).abs() > 1e-3 {
                        changed = true;
                    }
                    d[i] *= f;
                }
            }
            if !changed {
                break;
            }
        }
        let d0 = d[0];
        d.iter_mut().for_each(|x| *x /= d0);
        if !d.iter().all(|x| x.is_finite() && *x > 0.0) {
            d = vec![1.0; m];
        }
        a.scaled_frobenius(&d)
    }

    /// Random matrices with the structure the margins meet and the kernels branch on: widely
    /// spread magnitudes, exact zeros (skipped eliminations, vanishing balancing norms), real
    /// entries, repeated rows (singular), diagonal and near-balanced ones.
    fn awkward(m: usize, seed: &mut u64, kind: usize) -> Cmat {
        let mut a = random(m, seed);
        for z in a.v.iter_mut() {
            let e = (lcg(seed) * 6.0).round();
            *z = z.scale(crate::math::pow(10.0, e));
        }
        match kind % 6 {
            1 => a.v.iter_mut().step_by(3).for_each(|z| *z = C::ZERO),
            2 => a.v.iter_mut().for_each(|z| z.im = 0.0),
            3 if m > 1 => {
                for j in 0..m {
                    a.v[m + j] = a.v[j];
                }
            }
            4 => {
                for i in 0..m {
                    for j in 0..m {
                        if i != j {
                            a.v[i * m + j] = C::ZERO;
                        }
                    }
                }
            }
            5 => a.v.iter_mut().for_each(|z| *z = z.scale(1e-3) + C::ONE),
            _ => {}
        }
        a
    }

    fn same(x: &[C], y: &[C]) -> bool {
        x.len() == y.len()
            && x.iter()
                .zip(y)
                .all(|(a, b)| a.re.to_bits() == b.re.to_bits() && a.im.to_bits() == b.im.to_bits())
    }

    /// The fixed-size and skipped-column inverse, σ̄ with and without vectors, and the batched
    /// balancing give bitwise the results of the code they replaced.
    #[test]
    fn kernels_are_bitwise_the_reference() {
        let mut seed = 11;
        for trial in 0..600 {
            let m = [4, 4, 4, 1, 2, 3, 5, 8][trial % 8];
            let a = awkward(m, &mut seed, trial / 8);
            let want = inverse_reference(&a);
            let got = a.inverse();
            assert_eq!(want.is_some(), got.is_some(), "trial {trial}");
            if let (Some(w), Some(g)) = (&want, &got) {
                assert!(same(&w.v, &g.v), "inverse, trial {trial}");
            }
            if m == 4 {
                let portable = inverse4(&a.v);
                assert_eq!(portable.is_some(), want.is_some());
                if let (Some(w), Some(g)) = (&want, &portable) {
                    assert!(same(&w.v, g), "portable inverse4, trial {trial}");
                }
            }
            // The heap path at m = 4 too.
            let mut h = a.clone();
            let mut inv = Cmat::identity(m);
            let ok = gauss_jordan(&mut h, &mut inv);
            assert_eq!(ok, want.is_some());
            if let Some(w) = &want {
                assert!(same(&w.v, &inv.v), "heap inverse, trial {trial}");
            }
            let (s0, u0, v0) = sigma_reference(&a);
            let (s1, u1, v1) = sigma_max(&a);
            assert_eq!(s0.to_bits(), s1.to_bits(), "σ, trial {trial}");
            assert!(same(&u0, &u1) && same(&v0, &v1), "vectors, trial {trial}");
            assert_eq!(sigma_max_value(&a).to_bits(), s0.to_bits());
            let d: Vec<f64> = (0..m).map(|_| 0.1 + lcg(&mut seed).abs() * 10.0).collect();
            let (s2, u2, v2) = sigma_reference(&a.scaled(&d));
            let (s3, u3, v3) = sigma_max_scaled(&a, &d);
            assert_eq!(s2.to_bits(), s3.to_bits());
            assert!(same(&u2, &u3) && same(&v2, &v3));
            assert_eq!(sigma_max_scaled_value(&a, &d).to_bits(), s2.to_bits());
        }
        // The batched balancing, chunks of every length, both copies.
        for count in [1, 7, 8, 9, 30] {
            for sweeps in [0, 1, 2, 8] {
                let ms: Vec<Cmat> = (0..count).map(|k| awkward(4, &mut seed, k)).collect();
                let got = balanced_frobenius_all(&ms, sweeps);
                for (k, a) in ms.iter().enumerate() {
                    let want = balanced_reference(a, sweeps);
                    assert_eq!(got[k].to_bits(), want.to_bits(), "{count} {sweeps} {k}");
                    assert_eq!(balanced_frobenius(a, sweeps).to_bits(), want.to_bits());
                }
                let mut norms = [[0.0f64; LANES]; 16];
                for l in 0..LANES {
                    for (x, z) in ms[l.min(count - 1)].v.iter().enumerate() {
                        norms[x][l] = z.norm_sqr();
                    }
                }
                let portable = balanced_frobenius_lanes(&norms, sweeps);
                for l in 0..LANES.min(count) {
                    assert_eq!(portable[l].to_bits(), got[l].to_bits());
                }
            }
        }
    }

    #[test]
    fn inverse_and_singular_values() {
        let mut seed = 7;
        for m in [1, 2, 4, 8] {
            let a = random(m, &mut seed);
            let inv = a.inverse().unwrap();
            for i in 0..m {
                for j in 0..m {
                    let mut s = C::ZERO;
                    for k in 0..m {
                        s += a.at(i, k) * inv.at(k, j);
                    }
                    let want = if i == j { 1.0 } else { 0.0 };
                    assert!((s.re - want).abs() < 1e-12 && s.im.abs() < 1e-12);
                }
            }
            // σ̄ equals the 2-norm: a v = σ u with unit vectors, and no unit vector does more
            // (checked against the Frobenius norm and the eigenvalues' sum).
            let (s, u, v) = sigma_max(&a);
            let nu: f64 = u.iter().map(|z| z.norm_sqr()).sum();
            let nv: f64 = v.iter().map(|z| z.norm_sqr()).sum();
            assert!((nu - 1.0).abs() < 1e-12 && (nv - 1.0).abs() < 1e-12);
            let mut g = Cmat::zeros(m);
            gram(&a, &mut g);
            let (lam, _) = hermitian_eigen(&g);
            let fro2: f64 = a.v.iter().map(|z| z.norm_sqr()).sum();
            assert!((lam.iter().sum::<f64>() - fro2).abs() < 1e-12 * fro2);
            assert!(lam.iter().all(|l| *l <= s * s * (1.0 + 1e-12)));
        }
    }

    /// μ of a rank-one matrix a bᴴ is Σ|a_i b_i| (a closed form), and the D-scaled bound is
    /// exact for it; for a diagonal matrix μ is its largest |entry|.
    #[test]
    fn mu_bound_closed_forms() {
        let a = [
            C::new(1.0, 0.5),
            C::new(-0.3, 2.0),
            C::new(0.1, 0.0),
            C::new(4.0, -1.0),
        ];
        let b = [
            C::new(0.2, 0.1),
            C::new(1.0, 1.0),
            C::new(-3.0, 0.0),
            C::new(0.05, 0.3),
        ];
        let mut r1 = Cmat::zeros(4);
        for i in 0..4 {
            for j in 0..4 {
                r1.set(i, j, a[i] * b[j].conj());
            }
        }
        let want: f64 = (0..4).map(|i| (a[i] * b[i].conj()).abs()).sum();
        let (mu, _) = mu_upper(&r1, &osborne(&r1));
        assert!(mu >= want * (1.0 - 1e-9), "{mu} below μ {want}");
        assert!(mu <= want * 1.001, "{mu} vs {want}");
        let mut dg = Cmat::zeros(4);
        for (i, z) in [
            C::new(0.3, 0.0),
            C::new(0.0, -2.0),
            C::new(1.0, 1.0),
            C::new(0.5, 0.0),
        ]
        .iter()
        .enumerate()
        {
            dg.set(i, i, *z);
        }
        let (mu, _) = mu_upper(&dg, &[1.0; 4]);
        assert!((mu - 2.0).abs() < 1e-12);
    }
}
