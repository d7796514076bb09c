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
    Modal {
        lambda: Vec<C>,
        residues: Vec<C>,
    },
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
    modal: Option<(Vec<C>, Vec<C>)>,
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
            modal: md.map(|m| (m.lambda.clone(), m.residues(c))),
        }
    }

    fn poles(&self) -> Option<&[C]> {
        self.modal.as_ref().map(|(l, _)| l.as_slice())
    }

    /// The value at p, row-major p × m.
    fn at(&self, p: C) -> Vec<C> {
        let (mo, m) = (self.c.nrows(), self.b.ncols());
        let mut out: Vec<C> = (0..mo * m)
            .map(|x| C::new(self.d[(x / m, x % m)], 0.0))
            .collect();
        match &self.modal {
            Some((lambda, res)) => add_modal(&mut out, lambda, res, p),
            None => {
                let x = solve(&self.a, &self.b, p);
                let n = self.a.nrows();
                for i in 0..mo {
                    for j in 0..m {
                        let mut s = C::ZERO;
                        for k in 0..n {
                            s += x[k * m + j].scale(self.c[(i, k)]);
                        }
                        out[i * m + j] += s;
                    }
                }
            }
        }
        out
    }
}

/// out += Σ_k R_k / (p − λ_k), the residues R_k stored k-major in blocks of out's size.
/// 1/(p − λ) as conj/|·|²: an undamped pole on the point gives a non-finite value, which the
/// sweep leaves out.
fn add_modal(out: &mut [C], lambda: &[C], residues: &[C], p: C) {
    let size = out.len();
    for (k, lk) in lambda.iter().enumerate() {
        let d = p - *lk;
        let g = d.conj().scale(1.0 / d.norm_sqr());
        let r = &residues[k * size..(k + 1) * size];
        for (x, rk) in out.iter_mut().zip(r) {
            x.re += rk.re * g.re - rk.im * g.im;
            x.im += rk.re * g.im + rk.im * g.re;
        }
    }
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
            Some(md) => Route::Modal {
                lambda: md.lambda.clone(),
                residues: md.residues(&sys.c),
            },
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
            Route::Modal { lambda, .. } => Some(lambda.clone()),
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
            Route::Modal { lambda, residues } => {
                let mut l = Cmat::zeros(self.m);
                add_modal(&mut l.v, lambda, residues, p);
                l
            }
            Route::Direct => self.direct(p),
            Route::Series(g1, g2) => {
                let (a, b) = (g1.at(p), g2.at(p));
                let (m, inner) = (self.m, g1.b.ncols());
                let mut l = Cmat::zeros(m);
                for i in 0..m {
                    for j in 0..m {
                        let mut s = C::ZERO;
                        for k in 0..inner {
                            s += a[i * inner + k] * b[k * m + j];
                        }
                        l.set(i, j, -s);
                    }
                }
                l
            }
        }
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
