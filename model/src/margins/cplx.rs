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
        let m = self.m;
        let mut a = self.clone();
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

    /// d_i a_ij / d_j: the diagonal similarity D A D⁻¹.
    pub fn scaled(&self, d: &[f64]) -> Cmat {
        let m = self.m;
        let mut out = self.clone();
        for i in 0..m {
            for j in 0..m {
                out.v[i * m + j] = self.v[i * m + j].scale(d[i] / d[j]);
            }
        }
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

    /// Aᴴ A (Hermitian, positive semi-definite).
    fn gram(&self) -> Cmat {
        let m = self.m;
        let mut g = Cmat::zeros(m);
        for i in 0..m {
            for j in i..m {
                let mut s = C::ZERO;
                for k in 0..m {
                    s += self.at(k, i).conj() * self.at(k, j);
                }
                g.v[i * m + j] = s;
                g.v[j * m + i] = s.conj();
            }
            g.v[i * m + i].im = 0.0;
        }
        g
    }

    /// A v.
    fn apply(&self, v: &[C]) -> Vec<C> {
        (0..self.m)
            .map(|i| {
                let mut s = C::ZERO;
                for j in 0..self.m {
                    s += self.at(i, j) * v[j];
                }
                s
            })
            .collect()
    }
}

/// The largest singular value σ̄ of `a` with its left and right singular vectors (u, v):
/// a v = σ̄ u, from the Hermitian eigenproblem of aᴴa by cyclic Jacobi rotations, which is
/// accurate also when the largest singular value is (nearly) multiple, as it is at the optimal
/// D-scaling of a μ bound.
pub fn sigma_max(a: &Cmat) -> (f64, Vec<C>, Vec<C>) {
    let m = a.m;
    let (lam, vecs) = hermitian_eigen(&a.gram());
    let top = (0..m)
        .max_by(|&x, &y| {
            lam[x]
                .partial_cmp(&lam[y])
                .unwrap_or(std::cmp::Ordering::Equal)
        })
        .unwrap_or(0);
    let sigma = lam[top].max(0.0).sqrt();
    let v: Vec<C> = (0..m).map(|i| vecs.at(i, top)).collect();
    let av = a.apply(&v);
    let u = if sigma > 0.0 {
        av.iter().map(|z| z.scale(1.0 / sigma)).collect()
    } else {
        v.clone()
    };
    (sigma, u, v)
}

/// Eigenvalues and eigenvectors (columns) of a Hermitian matrix by cyclic Jacobi rotations.
pub fn hermitian_eigen(h: &Cmat) -> (Vec<f64>, Cmat) {
    let m = h.m;
    let mut a = h.clone();
    let mut v = Cmat::identity(m);
    let scale: f64 = (0..m)
        .map(|i| a.at(i, i).re.abs())
        .sum::<f64>()
        .max(f64::MIN_POSITIVE);
    for _sweep in 0..30 {
        let mut rotated = false;
        for p in 0..m {
            for q in p + 1..m {
                let g = a.at(p, q);
                let r = g.abs();
                // Converged: the entry is below rounding of its diagonal (or of the matrix).
                let small = 1e-16 * (a.at(p, p).re.abs() * a.at(q, q).re.abs()).sqrt();
                if r <= small.max(1e-300 * scale) || r <= 1e-18 * scale {
                    continue;
                }
                rotated = true;
                // Phase e^{iφ} = g/r makes the (p, q) entry real; then a real rotation.
                let ph = g.scale(1.0 / r);
                let app = a.at(p, p).re;
                let aqq = a.at(q, q).re;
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
                    let aip = a.at(i, p);
                    let aiq = a.at(i, q);
                    a.set(i, p, aip * upp + aiq * uqp);
                    a.set(i, q, aip * upq + aiq * uqq);
                    let vip = v.at(i, p);
                    let viq = v.at(i, q);
                    v.set(i, p, vip * upp + viq * uqp);
                    v.set(i, q, vip * upq + viq * uqq);
                }
                // A ← Uᴴ A (rows p, q).
                for j in 0..m {
                    let apj = a.at(p, j);
                    let aqj = a.at(q, j);
                    a.set(p, j, upp.conj() * apj + uqp.conj() * aqj);
                    a.set(q, j, upq.conj() * apj + uqq.conj() * aqj);
                }
                a.set(p, q, C::ZERO);
                a.set(q, p, C::ZERO);
                let (pp, qq) = (a.at(p, p).re, a.at(q, q).re);
                a.set(p, p, C::new(pp, 0.0));
                a.set(q, q, C::new(qq, 0.0));
            }
        }
        if !rotated {
            break;
        }
    }
    ((0..m).map(|i| a.at(i, i).re).collect(), v)
}

/// Osborne's balancing: the diagonal D (d₀ = 1) that makes the off-diagonal row and column
/// norms of D A D⁻¹ equal, which nearly minimises its Frobenius norm. σ̄(D A D⁻¹) is then a
/// cheap upper bound of μ(A) and the start of the optimised scaling.
pub fn osborne(a: &Cmat) -> Vec<f64> {
    osborne_sweeps(a, 8)
}

/// [`osborne`] with at most `sweeps` sweeps.
pub fn osborne_sweeps(a: &Cmat, sweeps: usize) -> Vec<f64> {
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
        let (s, u, v) = sigma_max(&a.scaled(&d));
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
            let (lam, _) = hermitian_eigen(&a.gram());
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
