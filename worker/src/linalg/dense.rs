//! Small dense column-major matrices and the few kernels the Riccati solver needs (products,
//! norms), written as plain loops: for n ≈ 20 the generic faer calls cost more in allocation
//! and dispatch than in arithmetic. Every summation has a fixed order, so results do not
//! depend on the machine (no FMA contraction, no run-time dispatch).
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
        self.v.iter().all(|x| x.is_finite())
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
    for j in 0..b.c {
        let cj = &mut c.v[j * a.r..(j + 1) * a.r];
        for p in 0..a.c {
            axpy(b[(p, j)], &a.v[p * a.r..(p + 1) * a.r], cj);
        }
    }
    c
}

/// Aᵀ B.
pub fn mul_tn(a: &Cm, b: &Cm) -> Cm {
    assert_eq!(a.r, b.r, "mul_tn: inner dimensions");
    let k = a.r;
    Cm::from_fn(a.c, b.c, |i, j| {
        dot(&a.v[i * k..(i + 1) * k], &b.v[j * k..(j + 1) * k])
    })
}

/// A Bᵀ.
pub fn mul_nt(a: &Cm, b: &Cm) -> Cm {
    assert_eq!(a.c, b.c, "mul_nt: inner dimensions");
    let mut c = Cm::zeros(a.r, b.r);
    for j in 0..b.r {
        let cj = &mut c.v[j * a.r..(j + 1) * a.r];
        for p in 0..a.c {
            axpy(b[(j, p)], &a.v[p * a.r..(p + 1) * a.r], cj);
        }
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::linalg::test_rng::lcg;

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
