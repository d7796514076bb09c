//! The frequency response of a loop transfer L(s) = C (sI − A)⁻¹ B (or L(z), z = e^{jωT}),
//! in modal form when A's eigenvectors are well conditioned (O(n·m²) per point once the
//! residues are formed), else by a dense complex solve per point.

use super::cplx::{Cmat, C};
use faer::Mat;

/// The loop's state-space data: L = C (pI − A)⁻¹ B at p = jω (continuous, `dt` = 0) or
/// p = e^{jωT} (discrete, `dt` = T).
#[derive(Debug, Clone)]
pub struct LoopSystem {
    pub a: Mat<f64>,
    pub b: Mat<f64>,
    pub c: Mat<f64>,
    pub dt: f64,
}

/// A's eigendecomposition with B in modal coordinates: fixed for a plant, so a full-state
/// loop K (sI − A)⁻¹ B_u needs only K's modal rows per candidate.
#[derive(Debug, Clone)]
pub struct Modal {
    pub n: usize,
    pub lambda: Vec<C>,
    /// V (n × n, row-major).
    v: Vec<C>,
    /// V⁻¹ B (n × m, row-major).
    wb: Vec<C>,
    pub m: usize,
}

/// Largest condition number of the eigenvector matrix for which the modal form is used.
const MAX_COND: f64 = 1e8;

impl Modal {
    /// `None` when A is not diagonalisable in floating point with a well-conditioned
    /// eigenvector matrix (the caller then solves per point).
    pub fn new(a: &Mat<f64>, b: &Mat<f64>) -> Option<Modal> {
        let n = a.nrows();
        if n == 0 {
            return None;
        }
        let eig = a.eigen().ok()?;
        let u = eig.U();
        let s = eig.S();
        let lambda: Vec<C> = (0..n)
            .map(|i| {
                let z = s[i];
                C::new(z.re, z.im)
            })
            .collect();
        let vm = faer::Mat::<faer::c64>::from_fn(n, n, |i, j| u[(i, j)]);
        let lu = vm.partial_piv_lu();
        let id = faer::Mat::<faer::c64>::identity(n, n);
        let vinv = faer::linalg::solvers::Solve::solve(&lu, &id);
        let norm1 = |m: &faer::Mat<faer::c64>| {
            (0..n)
                .map(|j| (0..n).map(|i| m[(i, j)].norm()).sum::<f64>())
                .fold(0.0, f64::max)
        };
        let cond = norm1(&vm) * norm1(&vinv);
        if !(cond.is_finite() && cond < MAX_COND) {
            return None;
        }
        // A V = V Λ, checked.
        let anorm = (0..n)
            .map(|j| (0..n).map(|i| a[(i, j)].abs()).sum::<f64>())
            .fold(0.0, f64::max);
        let mut res: f64 = 0.0;
        for j in 0..n {
            for i in 0..n {
                let mut av = C::ZERO;
                for k in 0..n {
                    av += C::new(u[(k, j)].re, u[(k, j)].im).scale(a[(i, k)]);
                }
                let vl = C::new(u[(i, j)].re, u[(i, j)].im) * lambda[j];
                res = res.max((av - vl).abs());
            }
        }
        if !(res <= 1e-10 * anorm.max(1e-300) * norm1(&vm)) {
            return None;
        }
        let m = b.ncols();
        let mut wb = vec![C::ZERO; n * m];
        for i in 0..n {
            for j in 0..m {
                let mut s = C::ZERO;
                for k in 0..n {
                    s += C::new(vinv[(i, k)].re, vinv[(i, k)].im).scale(b[(k, j)]);
                }
                wb[i * m + j] = s;
            }
        }
        let v = (0..n * n)
            .map(|x| {
                let z = u[(x / n, x % n)];
                C::new(z.re, z.im)
            })
            .collect();
        if !lambda.iter().chain(&wb).all(|z| z.is_finite()) {
            return None;
        }
        Some(Modal {
            n,
            lambda,
            v,
            wb,
            m,
        })
    }

    /// The residues R_k = (C v_k)(w_k B) of L = Σ_k R_k / (p − λ_k) for the output map `c`
    /// (m × n real); the residues are stored k-major (n blocks of m × m).
    pub fn residues(&self, c: &Mat<f64>) -> Vec<C> {
        let (n, m) = (self.n, self.m);
        let mo = c.nrows();
        let mut cv = vec![C::ZERO; mo * n];
        for i in 0..mo {
            for k in 0..n {
                let mut s = C::ZERO;
                for l in 0..n {
                    s += self.v[l * n + k].scale(c[(i, l)]);
                }
                cv[i * n + k] = s;
            }
        }
        let mut r = vec![C::ZERO; n * mo * m];
        for k in 0..n {
            for i in 0..mo {
                for j in 0..m {
                    r[k * mo * m + i * m + j] = cv[i * n + k] * self.wb[k * m + j];
                }
            }
        }
        r
    }
}

/// How L is evaluated at a point.
#[derive(Debug, Clone)]
enum Route {
    Modal(ModalSum),
    Direct,
    /// L = −G₁ G₂ (an output-feedback loop: controller and plant, each in its own modal form,
    /// smaller and better conditioned than the loop's).
    Series(Box<Transfer>, Box<Transfer>),
}

/// A rectangular transfer C (pI − A)⁻¹ B + D (p × m), modal or by dense solves.
#[derive(Debug, Clone)]
pub struct Transfer {
    a: Mat<f64>,
    b: Mat<f64>,
    c: Mat<f64>,
    d: Mat<f64>,
    /// The poles and residues, ready to sum.
    modal: Option<ModalSum>,
}

impl Transfer {
    pub fn new(
        a: &Mat<f64>,
        b: &Mat<f64>,
        c: &Mat<f64>,
        d: &Mat<f64>,
        modal: Option<&Modal>,
    ) -> Transfer {
        let own;
        let md = match modal {
            Some(m) => Some(m),
            None => {
                own = Modal::new(a, b);
                own.as_ref()
            }
        };
        Transfer {
            a: a.clone(),
            b: b.clone(),
            c: c.clone(),
            d: d.clone(),
            modal: md.map(|m| {
                let size = c.nrows() * b.ncols();
                ModalSum::new(&m.lambda, &m.residues(c), size)
            }),
        }
    }

    fn poles(&self) -> Option<&[C]> {
        self.modal.as_ref().map(|s| s.lambda.as_slice())
    }

    /// The value at p, row-major p × m, written to `re` and `im` (p·m entries each).
    fn at_split(&self, p: C, re: &mut [f64], im: &mut [f64]) {
        let (mo, m) = (self.c.nrows(), self.b.ncols());
        for i in 0..mo {
            for j in 0..m {
                re[i * m + j] = self.d[(i, j)];
                im[i * m + j] = 0.0;
            }
        }
        match &self.modal {
            Some(sum) => add_modal(re, im, sum, p),
            None => {
                let x = solve(&self.a, &self.b, p);
                let n = self.a.nrows();
                for i in 0..mo {
                    for j in 0..m {
                        let mut s = C::ZERO;
                        for k in 0..n {
                            s += x[k * m + j].scale(self.c[(i, k)]);
                        }
                        re[i * m + j] += s.re;
                        im[i * m + j] += s.im;
                    }
                }
            }
        }
    }
}

impl Transfer {
    /// [`Self::at_split`] at every point of `ps`, point q in entries q·p·m.. of `re` and `im`.
    fn at_split_many(&self, ps: &[C], re: &mut [f64], im: &mut [f64]) {
        let size = self.c.nrows() * self.b.ncols();
        match &self.modal {
            Some(sum) => {
                let (mo, m) = (self.c.nrows(), self.b.ncols());
                for q in 0..ps.len() {
                    for i in 0..mo {
                        for j in 0..m {
                            re[q * size + i * m + j] = self.d[(i, j)];
                            im[q * size + i * m + j] = 0.0;
                        }
                    }
                }
                add_modal_many(re, im, size, sum, ps);
            }
            None => {
                for (q, p) in ps.iter().enumerate() {
                    let range = q * size..(q + 1) * size;
                    self.at_split(*p, &mut re[range.clone()], &mut im[range]);
                }
            }
        }
    }
}

/// A nearly real conjugate pair (|Im λ| below this times |Re λ|) stays two terms of the
/// [`ModalSum`]: there U p + V cancels (its error grows like |λ| / |Im λ|).
const PAIR_MIN_IM: f64 = 1e-3;

/// L(p) = Σ_k R_k / (p − λ_k) ready to be summed. A conjugate pair of poles λ, λ̄ (residues R,
/// R̄ of a real system) is one term (U p + V) / ((p − λ)(p − λ̄)) with U = 2 Re R and
/// V = −2 (Re R Re λ + Im R Im λ): one complex factor per pair and point instead of two, and
/// half the entry updates, which are the inner loop of every margin evaluation (a full-state
/// loop's 16 entries per pole, an output-feedback loop's two 32-entry factors per pole of
/// each). The pair's residues are averaged (R and R̄ agree to rounding). The denominator is
/// the product of the two factors, accurate to rounding also on a resonance.
#[derive(Debug, Clone)]
struct ModalSum {
    /// Every pole, for the grid.
    lambda: Vec<C>,
    terms: Vec<Term>,
    /// Per term, two blocks of `size` entries: a pole's Re R then Im R; a pair's U then V.
    blocks: Vec<f64>,
}

#[derive(Debug, Clone, Copy)]
enum Term {
    Pole(C),
    /// One pole of the pair (the term is symmetric in λ and λ̄).
    Pair(C),
}

impl Term {
    /// The coefficients c of an entry's update at p: re += X c₀ + Y c₁, im += X c₂ + Y c₃,
    /// with X, Y the term's two blocks. For a pole that is R g, g = 1/(p − λ) as conj/|·|²
    /// (a − b as a + (−b): the bits of the complex product); an undamped pole on the point
    /// gives a non-finite value, which the sweep leaves out.
    #[inline(always)]
    fn coefficients(self, p: C) -> [f64; 4] {
        match self {
            Term::Pole(l) => {
                let d = p - l;
                let g = d.conj().scale(1.0 / d.norm_sqr());
                [g.re, -g.im, g.im, g.re]
            }
            Term::Pair(l) => {
                let den = (p - l) * (p - l.conj());
                let d = den.conj().scale(1.0 / den.norm_sqr());
                let e = p * d;
                [e.re, d.re, e.im, d.im]
            }
        }
    }
}

impl ModalSum {
    /// From the poles and their residues (k-major, blocks of `size` entries).
    fn new(lambda: &[C], residues: &[C], size: usize) -> ModalSum {
        assert_eq!(residues.len(), lambda.len() * size);
        let mut terms = Vec::with_capacity(lambda.len());
        let mut blocks = Vec::with_capacity(2 * residues.len());
        let mut k = 0;
        while k < lambda.len() {
            let l = lambda[k];
            let r1 = &residues[k * size..(k + 1) * size];
            let r2 = residues.get((k + 1) * size..(k + 2) * size).unwrap_or(&[]);
            let paired = k + 1 < lambda.len()
                && l.im != 0.0
                && lambda[k + 1].re == l.re
                && lambda[k + 1].im == -l.im
                && l.im.abs() >= PAIR_MIN_IM * l.re.abs()
                && conjugate(r1, r2);
            if paired {
                // R = (r1 + conj r2)/2: U = 2 Re R, V = −2 (Re R Re λ + Im R Im λ).
                let u = r1.iter().zip(r2).map(|(a, b)| a.re + b.re);
                blocks.extend(u);
                let v = r1
                    .iter()
                    .zip(r2)
                    .map(|(a, b)| -((a.re + b.re) * l.re + (a.im - b.im) * l.im));
                blocks.extend(v);
                terms.push(Term::Pair(l));
                k += 2;
            } else {
                blocks.extend(r1.iter().map(|z| z.re));
                blocks.extend(r1.iter().map(|z| z.im));
                terms.push(Term::Pole(l));
                k += 1;
            }
        }
        ModalSum {
            lambda: lambda.to_vec(),
            terms,
            blocks,
        }
    }
}

/// Whether the residues `b` are those of `a` conjugated, to 1e-8 of their largest entry: a
/// real system's pair is (rounding apart); anything else is summed pole by pole, since the pair
/// form keeps only (a + conj b)/2.
fn conjugate(a: &[C], b: &[C]) -> bool {
    let scale = a.iter().map(|z| z.abs()).fold(0.0, f64::max);
    a.len() == b.len()
        && a.iter()
            .zip(b)
            .all(|(x, y)| (*x - y.conj()).abs() <= 1e-8 * scale)
}

/// (re, im) += L(p) for the terms of `sum`, in blocks of re's length, term after term.
fn add_modal(re: &mut [f64], im: &mut [f64], sum: &ModalSum, p: C) {
    #[cfg(target_arch = "x86_64")]
    if crate::linalg::dense::simd::wide() {
        // SAFETY: `wide()` checked that the CPU has AVX-512F.
        return unsafe { wide::add_modal(re, im, sum, p) };
    }
    add_modal_body(re, im, sum, p)
}

/// The body of [`add_modal`], inlined into a portable and an AVX-512 copy (Rust never fuses
/// a multiply and an add, so both give the same bits).
#[inline(always)]
fn add_modal_body(re: &mut [f64], im: &mut [f64], sum: &ModalSum, p: C) {
    let size = re.len();
    assert!(im.len() == size && sum.blocks.len() == 2 * size * sum.terms.len());
    if size == 0 {
        return;
    }
    for (term, block) in sum.terms.iter().zip(sum.blocks.chunks_exact(2 * size)) {
        let c = term.coefficients(p);
        let (bx, by) = block.split_at(size);
        for (((xr, xi), x), y) in re.iter_mut().zip(im.iter_mut()).zip(bx).zip(by) {
            *xr += x * c[0] + y * c[1];
            *xi += x * c[2] + y * c[3];
        }
    }
}

/// [`add_modal`] at the points `ps` at once, point q's `size` entries at q·size of `re` and
/// `im`. Term after term as there, each point's entries receiving the same operations in the
/// same order (the same bits); what changes is that the points' sums are independent, so
/// their additions overlap instead of each waiting for the one before (a single point's sum
/// over the poles is a chain of dependent additions).
fn add_modal_many(re: &mut [f64], im: &mut [f64], size: usize, sum: &ModalSum, ps: &[C]) {
    #[cfg(target_arch = "x86_64")]
    if crate::linalg::dense::simd::wide() {
        // SAFETY: `wide()` checked that the CPU has AVX-512F.
        return unsafe { wide::add_modal_many(re, im, size, sum, ps) };
    }
    add_modal_many_body(re, im, size, sum, ps)
}

/// The body of [`add_modal_many`] (portable and AVX-512 copies).
#[inline(always)]
fn add_modal_many_body(re: &mut [f64], im: &mut [f64], size: usize, sum: &ModalSum, ps: &[C]) {
    let np = ps.len();
    assert!(re.len() == np * size && im.len() == np * size);
    assert!(sum.blocks.len() == 2 * size * sum.terms.len());
    if size == 0 {
        return;
    }
    for (term, block) in sum.terms.iter().zip(sum.blocks.chunks_exact(2 * size)) {
        let (bx, by) = block.split_at(size);
        for ((p, xr), xi) in ps
            .iter()
            .zip(re.chunks_exact_mut(size))
            .zip(im.chunks_exact_mut(size))
        {
            let c = term.coefficients(*p);
            for (((xr, xi), x), y) in xr.iter_mut().zip(xi.iter_mut()).zip(bx).zip(by) {
                *xr += x * c[0] + y * c[1];
                *xi += x * c[2] + y * c[3];
            }
        }
    }
}

/// Points per call of [`add_modal_many`] in [`Response::at_many`].
const GROUP: usize = 4;

#[cfg(target_arch = "x86_64")]
mod wide {
    use super::*;

    /// [`super::add_modal_many_body`] compiled for AVX-512.
    ///
    /// # Safety
    /// The CPU must support AVX-512F.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn add_modal_many(
        re: &mut [f64],
        im: &mut [f64],
        size: usize,
        sum: &ModalSum,
        ps: &[C],
    ) {
        add_modal_many_body(re, im, size, sum, ps)
    }

    /// [`super::add_modal_body`] compiled for AVX-512.
    ///
    /// # Safety
    /// The CPU must support AVX-512F.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn add_modal(re: &mut [f64], im: &mut [f64], sum: &ModalSum, p: C) {
        add_modal_body(re, im, sum, p)
    }
}

/// L = −G₁ G₂ from the parts of G₁ (m × inner) and G₂ (inner × m), row-major: `C`'s product
/// and sum, term by term from zero.
fn series_product(m: usize, inner: usize, ar: &[f64], ai: &[f64], br: &[f64], bi: &[f64]) -> Cmat {
    let mut l = Cmat::zeros(m);
    for i in 0..m {
        let (ar, ai) = (&ar[i * inner..][..inner], &ai[i * inner..][..inner]);
        for j in 0..m {
            let (mut sr, mut si) = (0.0, 0.0);
            for k in 0..inner {
                let (br, bi) = (br[k * m + j], bi[k * m + j]);
                sr += ar[k] * br - ai[k] * bi;
                si += ar[k] * bi + ai[k] * br;
            }
            l.set(i, j, C::new(-sr, -si));
        }
    }
    l
}

/// Scratch for the real and imaginary parts of a small response: on the stack up to
/// [`SMALL`] entries (every loop of hmas, [`GROUP`] points at a time), else on the heap.
const SMALL: usize = 128;

/// Runs `f` on zeroed (re, im) slices of `size` entries each.
#[inline(always)]
fn with_scratch<R>(size: usize, f: impl FnOnce(&mut [f64], &mut [f64]) -> R) -> R {
    let mut stack = [0.0f64; 2 * SMALL];
    let mut heap = Vec::new();
    let buf: &mut [f64] = if size <= SMALL {
        &mut stack[..2 * size]
    } else {
        heap.resize(2 * size, 0.0);
        &mut heap
    };
    let (re, im) = buf.split_at_mut(size);
    f(re, im)
}

/// (pI − A)⁻¹ B by a dense complex LU, row-major n × m.
fn solve(a: &Mat<f64>, b: &Mat<f64>, p: C) -> Vec<C> {
    let n = a.nrows();
    let m = b.ncols();
    let lhs = faer::Mat::<faer::c64>::from_fn(n, n, |i, j| {
        let d = if i == j { p } else { C::ZERO };
        faer::c64::new(d.re - a[(i, j)], d.im)
    });
    let rhs = faer::Mat::<faer::c64>::from_fn(n, m, |i, j| faer::c64::new(b[(i, j)], 0.0));
    let x = faer::linalg::solvers::Solve::solve(&lhs.partial_piv_lu(), &rhs);
    (0..n * m)
        .map(|q| {
            let z = x[(q / m, q % m)];
            C::new(z.re, z.im)
        })
        .collect()
}

/// L(p) of one loop, ready to be evaluated at many points.
#[derive(Debug, Clone)]
pub struct Response {
    pub sys: LoopSystem,
    pub m: usize,
    route: Route,
}

impl Response {
    /// The response of `sys`, in modal form through `modal` (A's decomposition, when the caller
    /// has it) or computed here; a dense solve per point when A has no well-conditioned one.
    pub fn new(sys: LoopSystem, modal: Option<&Modal>) -> Response {
        let m = sys.c.nrows();
        let own;
        let modal = match modal {
            Some(md) => Some(md),
            None => {
                own = Modal::new(&sys.a, &sys.b);
                own.as_ref()
            }
        };
        let route = match modal {
            Some(md) => Route::Modal(ModalSum::new(
                &md.lambda,
                &md.residues(&sys.c),
                m * sys.b.ncols(),
            )),
            None => Route::Direct,
        };
        Response { sys, m, route }
    }

    /// The response of an output-feedback loop −G₁(p) G₂(p) whose state-space form is `sys`
    /// (kept for the closed loop's poles and the dense check).
    pub fn series(sys: LoopSystem, g1: Transfer, g2: Transfer) -> Response {
        let m = sys.c.nrows();
        Response {
            sys,
            m,
            route: Route::Series(Box::new(g1), Box::new(g2)),
        }
    }

    /// The poles of L (A's eigenvalues), when known from the modal forms.
    pub fn poles(&self) -> Option<Vec<C>> {
        match &self.route {
            Route::Modal(sum) => Some(sum.lambda.clone()),
            Route::Direct => None,
            Route::Series(g1, g2) => match (g1.poles(), g2.poles()) {
                (Some(a), Some(b)) => Some(a.iter().chain(b).copied().collect()),
                _ => None,
            },
        }
    }

    /// Whether the response is not the dense solve of `sys` itself (then it is checked
    /// against one).
    pub fn is_modal(&self) -> bool {
        !matches!(self.route, Route::Direct)
    }

    /// The point p of frequency ω (rad/s): jω, or e^{jωT}.
    pub fn point(&self, w: f64) -> C {
        if self.sys.dt > 0.0 {
            C::cis(w * self.sys.dt)
        } else {
            C::new(0.0, w)
        }
    }

    /// L at frequency ω.
    pub fn at(&self, w: f64) -> Cmat {
        let p = self.point(w);
        match &self.route {
            Route::Modal(sum) => with_scratch(self.m * self.m, |re, im| {
                add_modal(re, im, sum, p);
                Cmat {
                    m: self.m,
                    v: re
                        .iter()
                        .zip(im.iter())
                        .map(|(r, i)| C::new(*r, *i))
                        .collect(),
                }
            }),
            Route::Direct => self.direct(p),
            Route::Series(g1, g2) => {
                let (m, inner) = (self.m, g1.b.ncols());
                with_scratch(m * inner, |ar, ai| {
                    with_scratch(inner * m, |br, bi| {
                        g1.at_split(p, ar, ai);
                        g2.at_split(p, br, bi);
                        series_product(m, inner, ar, ai, br, bi)
                    })
                })
            }
        }
    }

    /// [`Self::at`] at every frequency of `ws`, in order: bitwise the same matrices, the modal
    /// sums formed [`GROUP`] frequencies at a time ([`add_modal_many`]).
    pub fn at_many(&self, ws: &[f64]) -> Vec<Cmat> {
        let m = self.m;
        let mut out = Vec::with_capacity(ws.len());
        for chunk in ws.chunks(GROUP) {
            let ps: Vec<C> = chunk.iter().map(|w| self.point(*w)).collect();
            let np = ps.len();
            match &self.route {
                Route::Modal(sum) => {
                    with_scratch(GROUP * m * m, |re, im| {
                        let (re, im) = (&mut re[..np * m * m], &mut im[..np * m * m]);
                        add_modal_many(re, im, m * m, sum, &ps);
                        for (br, bi) in re.chunks_exact(m * m).zip(im.chunks_exact(m * m)) {
                            out.push(Cmat {
                                m,
                                v: br.iter().zip(bi).map(|(r, i)| C::new(*r, *i)).collect(),
                            });
                        }
                    });
                }
                Route::Direct => out.extend(ps.iter().map(|p| self.direct(*p))),
                Route::Series(g1, g2) => {
                    let inner = g1.b.ncols();
                    let size = m * inner;
                    with_scratch(GROUP * size, |ar, ai| {
                        with_scratch(GROUP * size, |br, bi| {
                            let (ar, ai) = (&mut ar[..np * size], &mut ai[..np * size]);
                            let (br, bi) = (&mut br[..np * size], &mut bi[..np * size]);
                            g1.at_split_many(&ps, ar, ai);
                            g2.at_split_many(&ps, br, bi);
                            for q in 0..np {
                                let r = q * size..(q + 1) * size;
                                out.push(series_product(
                                    m,
                                    inner,
                                    &ar[r.clone()],
                                    &ai[r.clone()],
                                    &br[r.clone()],
                                    &bi[r],
                                ));
                            }
                        })
                    });
                }
            }
        }
        out
    }

    /// L at frequency ω by a dense complex solve of (pI − A) X = B: the reference route,
    /// and the check of the modal one.
    pub fn direct_at(&self, w: f64) -> Cmat {
        self.direct(self.point(w))
    }

    fn direct(&self, p: C) -> Cmat {
        let LoopSystem { a, b, c, .. } = &self.sys;
        let n = a.nrows();
        let m = self.m;
        let lhs = faer::Mat::<faer::c64>::from_fn(n, n, |i, j| {
            let d = if i == j { p } else { C::ZERO };
            faer::c64::new(d.re - a[(i, j)], d.im)
        });
        let rhs =
            faer::Mat::<faer::c64>::from_fn(n, b.ncols(), |i, j| faer::c64::new(b[(i, j)], 0.0));
        let x = faer::linalg::solvers::Solve::solve(&lhs.partial_piv_lu(), &rhs);
        let mut l = Cmat::zeros(m);
        for i in 0..m {
            for j in 0..m {
                let mut s = C::ZERO;
                for k in 0..n {
                    s += C::new(x[(k, j)].re, x[(k, j)].im).scale(c[(i, k)]);
                }
                l.set(i, j, s);
            }
        }
        l
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    /// The accumulation into interleaved complex entries that the split layout replaced.
    fn reference(size: usize, lambda: &[C], residues: &[C], p: C) -> Vec<C> {
        let mut out = vec![C::new(0.25, -0.5); size];
        for (k, lk) in lambda.iter().enumerate() {
            let d = p - *lk;
            let g = d.conj().scale(1.0 / d.norm_sqr());
            for (x, rk) in out.iter_mut().zip(&residues[k * size..(k + 1) * size]) {
                x.re += rk.re * g.re - rk.im * g.im;
                x.im += rk.re * g.im + rk.im * g.re;
            }
        }
        out
    }

    /// Without conjugate pairs the accumulation, one point or many, portable or AVX-512, gives
    /// bitwise the interleaved reference: the margins of every design do not depend on the
    /// copy.
    #[test]
    fn modal_accumulation_is_bitwise_the_reference() {
        let mut seed = 5;
        for (size, poles) in [(16, 22), (32, 48), (1, 3), (4, 7)] {
            let lambda: Vec<C> = (0..poles)
                .map(|_| C::new(-10.0 * lcg(&mut seed).abs(), 100.0 * lcg(&mut seed)))
                .collect();
            let residues: Vec<C> = (0..poles * size)
                .map(|_| C::new(lcg(&mut seed) * 1e3, lcg(&mut seed) * 1e-3))
                .collect();
            let sum = ModalSum::new(&lambda, &residues, size);
            assert!(sum.terms.iter().all(|t| matches!(t, Term::Pole(_))));
            let ps: Vec<C> = (0..9)
                .map(|_| C::new(0.0, 200.0 * lcg(&mut seed)))
                .collect();
            let (mut mr, mut mi) = (vec![0.25; ps.len() * size], vec![-0.5; ps.len() * size]);
            add_modal_many(&mut mr, &mut mi, size, &sum, &ps);
            let (mut pr, mut pi) = (mr.clone(), mi.clone());
            pr.fill(0.25);
            pi.fill(-0.5);
            add_modal_many_body(&mut pr, &mut pi, size, &sum, &ps);
            for (q, p) in ps.iter().enumerate() {
                let want = reference(size, &lambda, &residues, *p);
                let (mut re, mut im) = (vec![0.25; size], vec![-0.5; size]);
                add_modal(&mut re, &mut im, &sum, *p);
                let (mut br, mut bi) = (vec![0.25; size], vec![-0.5; size]);
                add_modal_body(&mut br, &mut bi, &sum, *p);
                for (x, w) in want.iter().enumerate() {
                    let at = q * size + x;
                    for got in [
                        (re[x], im[x]),
                        (br[x], bi[x]),
                        (mr[at], mi[at]),
                        (pr[at], pi[at]),
                    ] {
                        assert_eq!(got.0.to_bits(), w.re.to_bits(), "size {size} point {q}");
                        assert_eq!(got.1.to_bits(), w.im.to_bits(), "size {size} point {q}");
                    }
                }
            }
        }
    }

    /// Conjugate pairs summed as one term agree with the two poles summed apart (in exact
    /// arithmetic they are equal): lightly damped pairs (ζ down to 1e-6) at points on and
    /// around their resonances, well damped ones, and nearly real pairs, which stay two terms.
    /// Every copy gives the same bits.
    #[test]
    fn conjugate_pairs_sum_as_one_term() {
        let mut seed = 17;
        let size = 16;
        let mut lambda = Vec::new();
        for zeta in [1e-6, 1e-4, 0.01, 0.3, 0.9, 0.999_999_9] {
            let wn = 10f64.powf(3.0 * lcg(&mut seed));
            let l = C::new(-zeta * wn, wn * (1.0 - zeta * zeta).sqrt());
            lambda.push(l);
            lambda.push(l.conj());
        }
        lambda.push(C::new(-3.0, 0.0));
        // Residues of a real system: conjugate for a pair, up to rounding-level differences.
        let mut residues = Vec::new();
        let mut k = 0;
        while k < lambda.len() {
            let r: Vec<C> = (0..size)
                .map(|_| C::new(lcg(&mut seed) * 1e3, lcg(&mut seed) * 1e2))
                .collect();
            if lambda[k].im != 0.0 {
                residues.extend(r.iter().copied());
                // R̄ as a modal basis gives it: conjugate up to a few ulps.
                let ulps = 1.0 + 4.0 * f64::EPSILON;
                residues.extend(r.iter().map(|z| C::new(z.re * ulps, -z.im / ulps)));
                k += 2;
            } else {
                residues.extend(r.iter().map(|z| C::new(z.re, 0.0)));
                k += 1;
            }
        }
        // Continuous (p = jω) and sampled at 5 kHz (λ ↦ e^{λT}, p = e^{jωT}, where the pair
        // form's error grows like 1/arg λ and the nearly real test bounds it).
        let t = 2e-4;
        for discrete in [false, true] {
            let map = |z: C| {
                if discrete {
                    C::cis(z.im * t).scale(crate::math::exp(z.re * t))
                } else {
                    z
                }
            };
            let lam: Vec<C> = lambda.iter().map(|l| map(*l)).collect();
            let sum = ModalSum::new(&lam, &residues, size);
            let pairs = sum
                .terms
                .iter()
                .filter(|t| matches!(t, Term::Pair(_)))
                .count();
            if !discrete {
                assert_eq!(
                    pairs, 5,
                    "the nearly real pair (ζ = 1 − 1e-7) must stay two poles"
                );
            }
            let mut ps = Vec::new();
            for l in lambda.iter().filter(|l| l.im > 0.0) {
                for f in [0.0, 0.5, 1.0 - 1e-6, 1.0, 1.0 + 1e-6, 2.0, 30.0] {
                    ps.push(map(C::new(0.0, f * l.im)));
                }
            }
            let (mut mr, mut mi) = (vec![0.0; ps.len() * size], vec![0.0; ps.len() * size]);
            add_modal_many(&mut mr, &mut mi, size, &sum, &ps);
            let (mut pr, mut pi) = (mr.clone(), mi.clone());
            pr.fill(0.0);
            pi.fill(0.0);
            add_modal_many_body(&mut pr, &mut pi, size, &sum, &ps);
            for (q, p) in ps.iter().enumerate() {
                let want = reference(size, &lam, &residues, *p);
                // The scale of the sum: its terms' magnitudes, pole by pole.
                let scale: f64 = lam
                    .iter()
                    .enumerate()
                    .map(|(k, l)| {
                        let g = 1.0 / (*p - *l).abs();
                        (0..size)
                            .map(|x| residues[k * size + x].abs() * g)
                            .fold(0.0, f64::max)
                    })
                    .sum();
                let (mut re, mut im) = (vec![0.0; size], vec![0.0; size]);
                add_modal(&mut re, &mut im, &sum, *p);
                let (mut br, mut bi) = (vec![0.0; size], vec![0.0; size]);
                add_modal_body(&mut br, &mut bi, &sum, *p);
                for x in 0..size {
                    let at = q * size + x;
                    // The reference starts from (0.25, −0.5).
                    let (wr, wi) = (want[x].re - 0.25, want[x].im + 0.5);
                    let err = (re[x] - wr).abs().max((im[x] - wi).abs());
                    assert!(
                        err <= 1e-12 * scale,
                        "discrete {discrete} point {q} entry {x}: {err:e} of {scale:e}"
                    );
                    for got in [(br[x], bi[x]), (mr[at], mi[at]), (pr[at], pi[at])] {
                        assert_eq!(got.0.to_bits(), re[x].to_bits(), "point {q}");
                        assert_eq!(got.1.to_bits(), im[x].to_bits(), "point {q}");
                    }
                }
            }
        }
        // Residues that are not a conjugate pair are summed pole by pole, exactly as apart.
        let mut skew = residues[..2 * size].to_vec();
        skew[size].im += 1.0;
        let sum = ModalSum::new(&lambda[..2], &skew, size);
        assert!(sum.terms.iter().all(|t| matches!(t, Term::Pole(_))));
        let p = C::new(0.0, lambda[0].im);
        let want = reference(size, &lambda[..2], &skew, p);
        let (mut re, mut im) = (vec![0.25; size], vec![-0.5; size]);
        add_modal(&mut re, &mut im, &sum, p);
        for x in 0..size {
            assert_eq!(re[x].to_bits(), want[x].re.to_bits(), "entry {x}");
            assert_eq!(im[x].to_bits(), want[x].im.to_bits(), "entry {x}");
        }
    }
}
