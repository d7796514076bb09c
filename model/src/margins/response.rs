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
        debug_assert_eq!(mo, m, "a loop transfer is square");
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
    Modal { lambda: Vec<C>, residues: Vec<C> },
    Direct,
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

    /// The poles of L (A's eigenvalues), when known from the modal form.
    pub fn poles(&self) -> Option<&[C]> {
        match &self.route {
            Route::Modal { lambda, .. } => Some(lambda),
            Route::Direct => None,
        }
    }

    pub fn is_modal(&self) -> bool {
        matches!(self.route, Route::Modal { .. })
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
                let m = self.m;
                let mut l = Cmat::zeros(m);
                for (k, lk) in lambda.iter().enumerate() {
                    // 1/(p − λ) as conj/|·|²: p − λ is far from under- or overflow here (a pole on
                    // the evaluated point would be a closed-loop one, excluded by stability).
                    let d = p - *lk;
                    let g = d.conj().scale(1.0 / d.norm_sqr());
                    let r = &residues[k * m * m..(k + 1) * m * m];
                    for (x, rk) in l.v.iter_mut().zip(r) {
                        x.re += rk.re * g.re - rk.im * g.im;
                        x.im += rk.re * g.im + rk.im * g.re;
                    }
                }
                l
            }
            Route::Direct => self.direct(p),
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
