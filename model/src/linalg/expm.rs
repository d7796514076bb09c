//! Matrix exponential by scaling and squaring with the degree-13 Padé approximant
//! (Higham 2005, the algorithm behind MATLAB's and SciPy's `expm`): accurate to rounding for
//! the stiff closed loops of this model, where the stator/rotor mode makes ‖A h‖ large.

use faer::linalg::solvers::Solve;
use faer::{Mat, MatRef};

const B13: [f64; 14] = [
    64764752532480000.0,
    32382376266240000.0,
    7771770303897600.0,
    1187353796428800.0,
    129060195264000.0,
    10559470521600.0,
    670442572800.0,
    33522128640.0,
    1323241920.0,
    40840800.0,
    960960.0,
    16380.0,
    182.0,
    1.0,
];
const THETA13: f64 = 5.371920351148152;

fn norm1(m: MatRef<'_, f64>) -> f64 {
    (0..m.ncols())
        .map(|j| (0..m.nrows()).map(|i| m[(i, j)].abs()).sum::<f64>())
        .fold(0.0, f64::max)
}

/// e^A for a square matrix with finite entries.
pub fn expm(a: MatRef<'_, f64>) -> Mat<f64> {
    let n = a.nrows();
    let nrm = norm1(a);
    let s = if nrm > THETA13 {
        crate::math::log2(nrm / THETA13).ceil() as i32
    } else {
        0
    };
    let scale = 2f64.powi(-s);
    let a1 = Mat::from_fn(n, n, |i, j| a[(i, j)] * scale);
    let id = Mat::<f64>::identity(n, n);
    let a2 = &a1 * &a1;
    let a4 = &a2 * &a2;
    let a6 = &a4 * &a2;
    let b = &B13;
    let u_inner = &a6 * (&a6 * b[13] + &a4 * b[11] + &a2 * b[9]);
    let u_sum = u_inner + &a6 * b[7] + &a4 * b[5] + &a2 * b[3] + &id * b[1];
    let u = &a1 * u_sum;
    let v_inner = &a6 * (&a6 * b[12] + &a4 * b[10] + &a2 * b[8]);
    let v = v_inner + &a6 * b[6] + &a4 * b[4] + &a2 * b[2] + &id * b[0];
    let p = &v + &u;
    let q = &v - &u;
    let mut r = q.partial_piv_lu().solve(&p);
    for _ in 0..s {
        r = &r * &r;
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_of_rotation_and_diagonal() {
        let w = 3.0;
        let a = Mat::from_fn(2, 2, |i, j| match (i, j) {
            (0, 1) => w,
            (1, 0) => -w,
            _ => 0.0,
        });
        let e = expm(a.as_ref());
        assert!((e[(0, 0)] - w.cos()).abs() < 1e-14);
        assert!((e[(0, 1)] - w.sin()).abs() < 1e-14);
        let d = Mat::from_fn(3, 3, |i, j| {
            if i == j {
                -(100.0 * (i + 1) as f64)
            } else {
                0.0
            }
        });
        let e = expm(d.as_ref());
        for i in 0..3 {
            let want = (-(100.0 * (i + 1) as f64)).exp();
            assert!(
                (e[(i, i)] - want).abs() <= 1e-13 * want,
                "{} {}",
                e[(i, i)],
                want
            );
        }
    }

    #[test]
    fn exp_of_jordan_block() {
        // exp([[l, 1], [0, l]]) = e^l [[1, 1], [0, 1]]
        let l = -2.5;
        let a = Mat::from_fn(2, 2, |i, j| {
            if i == j {
                l
            } else if j == i + 1 {
                1.0
            } else {
                0.0
            }
        });
        let e = expm(a.as_ref());
        assert!((e[(0, 1)] - l.exp()).abs() < 1e-14);
        assert!((e[(1, 0)]).abs() < 1e-16);
    }
}
