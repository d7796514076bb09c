//! The residual of a candidate X in the original data, its rounding floor, and the
//! Newton–Kleinman line search.

#![allow(clippy::needless_range_loop)]

use super::*;

/// Res(X) = AᵀX + XA − (XB + N) K + Q (symmetrised) and the denominator of the relative
/// residual (docs/numerics.md §1), ‖Q‖ + 2‖AᵀX‖ + ‖(XB+N)K‖, from one evaluation of AᵀX and (XB+N)K.
pub(super) struct Residual {
    pub(super) res: Cm,
    pub(super) den: f64,
}

impl Residual {
    pub(super) fn new(a: &Cm, b: &Cm, q: &Cm, nc: &Cm, x: &Cm, k: &Cm) -> Residual {
        let n = a.r;
        let ax = mul_tn(a, x);
        let quad = mul(&mul(x, b).add(nc), k);
        let mut res = Cm::from_fn(n, n, |i, j| {
            ax[(i, j)] + ax[(j, i)] - quad[(i, j)] + q[(i, j)]
        });
        res.symmetrize();
        let den = (q.fro() + 2.0 * ax.fro() + quad.fro()).max(f64::MIN_POSITIVE);
        Residual { res, den }
    }

    /// ‖Res‖_F / denominator.
    pub(super) fn relative(&self) -> f64 {
        self.res.fro() / self.den
    }
}

/// The relative residual (docs/numerics.md §1) in the original data, for a given X and K.
pub fn original_residual(
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    q: MatRef<'_, f64>,
    nc: MatRef<'_, f64>,
    x: &Mat<f64>,
    k: &Mat<f64>,
) -> f64 {
    let (a, b, q, nc) = (
        Cm::from_ref(a),
        Cm::from_ref(b),
        Cm::from_ref(q),
        Cm::from_ref(nc),
    );
    let (x, k) = (Cm::from_ref(x.as_ref()), Cm::from_ref(k.as_ref()));
    Residual::new(&a, &b, &q, &nc, &x, &k).relative()
}

/// eps ‖2|Aᵀ||X| + 2|X||B||K| + |N||K| + |Q|‖_F / denominator.
pub(super) fn rounding_floor(a: &Cm, b: &Cm, q: &Cm, nc: &Cm, x: &Cm, k: &Cm, den: f64) -> f64 {
    let (aa, ab, an, aq) = (a.abs(), b.abs(), nc.abs(), q.abs());
    let (ax, ak) = (x.abs(), k.abs());
    let t1 = mul_tn(&aa, &ax);
    let t2 = mul(&mul(&ax, &ab), &ak);
    let t3 = mul(&an, &ak);
    let n = a.r;
    let m = Cm::from_fn(n, n, |i, j| {
        t1[(i, j)] * 2.0 + t2[(i, j)] * 2.0 + t3[(i, j)] + aq[(i, j)]
    });
    f64::EPSILON * m.fro() / den
}

/// Benner–Byers: t minimising ‖(1−t) F − t² V‖²_F on [0, 2].
pub(super) fn line_search(f: &Cm, v: &Cm) -> f64 {
    let (mut alpha, mut beta, mut gamma) = (0.0, 0.0, 0.0);
    for (fi, vi) in f.v.iter().zip(&v.v) {
        alpha += fi * fi;
        beta += fi * vi;
        gamma += vi * vi;
    }
    let obj =
        |t: f64| alpha * (1.0 - t).powi(2) - 2.0 * beta * (1.0 - t) * t * t + gamma * t.powi(4);
    let dobj = |t: f64| {
        -2.0 * alpha * (1.0 - t) - 2.0 * beta * (2.0 * t - 3.0 * t * t) + 4.0 * gamma * t.powi(3)
    };
    let d2obj = |t: f64| 2.0 * alpha - 2.0 * beta * (2.0 - 6.0 * t) + 12.0 * gamma * t * t;
    let mut best = (1.0, obj(1.0));
    for i in 0..=40 {
        let mut t = i as f64 * 0.05;
        for _ in 0..8 {
            let h = d2obj(t);
            if h <= 0.0 {
                break;
            }
            t = (t - dobj(t) / h).clamp(0.0, 2.0);
        }
        let o = obj(t);
        if o < best.1 {
            best = (t, o);
        }
    }
    best.0
}
