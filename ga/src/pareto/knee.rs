//! The knee of a front (SPEC §12): in objectives normalised to [0, 1] over the front, the
//! design farthest from the hyperplane through the extreme designs, on the side of the ideal
//! point; if the extremes do not span a hyperplane (or no design lies on the ideal side), the
//! design nearest the ideal point.

/// Index of the knee among `front` (objective vectors of equal length), `None` if empty.
pub fn knee(front: &[Vec<f64>]) -> Option<usize> {
    let n = front.len();
    let m = front.first()?.len();
    let (lo, hi): (Vec<f64>, Vec<f64>) = (0..m)
        .map(|k| {
            front
                .iter()
                .map(|p| p[k])
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
                    (a.min(x), b.max(x))
                })
        })
        .unzip();
    let norm: Vec<Vec<f64>> = front
        .iter()
        .map(|p| {
            (0..m)
                .map(|k| {
                    let span = hi[k] - lo[k];
                    if span > 0.0 {
                        (p[k] - lo[k]) / span
                    } else {
                        0.0
                    }
                })
                .collect()
        })
        .collect();
    let nearest_ideal = || {
        (0..n).min_by(|&a, &b| {
            let d = |i: usize| norm[i].iter().map(|x| x * x).sum::<f64>();
            d(a).total_cmp(&d(b)).then(a.cmp(&b))
        })
    };
    // Extreme k: the best design in objective k (ties: the smaller sum of the others).
    let extremes: Vec<usize> = (0..m)
        .map(|k| {
            (0..n)
                .min_by(|&a, &b| {
                    let rest = |i: usize| norm[i].iter().sum::<f64>() - norm[i][k];
                    norm[a][k]
                        .total_cmp(&norm[b][k])
                        .then(rest(a).total_cmp(&rest(b)))
                        .then(a.cmp(&b))
                })
                .expect("non-empty")
        })
        .collect();
    // The plane w·x = 1 through the extremes.
    let rows: Vec<Vec<f64>> = extremes.iter().map(|&e| norm[e].clone()).collect();
    let Some(w) = solve(rows, vec![1.0; m]) else {
        return nearest_ideal();
    };
    let len = w.iter().map(|x| x * x).sum::<f64>().sqrt();
    let dist = |i: usize| (1.0 - w.iter().zip(&norm[i]).map(|(a, b)| a * b).sum::<f64>()) / len;
    let best = (0..n).max_by(|&a, &b| dist(a).total_cmp(&dist(b)).then(b.cmp(&a)))?;
    if dist(best) > 1e-12 {
        Some(best)
    } else {
        nearest_ideal()
    }
}

/// Gaussian elimination with partial pivoting; `None` when the matrix is (nearly) singular.
fn solve(mut a: Vec<Vec<f64>>, mut b: Vec<f64>) -> Option<Vec<f64>> {
    let m = b.len();
    for c in 0..m {
        let p = (c..m).max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))?;
        if a[p][c].abs() < 1e-10 {
            return None;
        }
        a.swap(c, p);
        b.swap(c, p);
        let (top, rest) = a.split_at_mut(c + 1);
        let pivot = &top[c];
        for (k, row) in rest.iter_mut().enumerate() {
            let f = row[c] / pivot[c];
            for (x, p) in row[c..].iter_mut().zip(&pivot[c..]) {
                *x -= f * p;
            }
            b[c + 1 + k] -= f * b[c];
        }
    }
    let mut x = vec![0.0; m];
    for c in (0..m).rev() {
        let s: f64 = (c + 1..m).map(|k| a[c][k] * x[k]).sum();
        x[c] = (b[c] - s) / a[c][c];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bulge_of_a_convex_front_is_the_knee() {
        // Extremes (0,1) and (1,0): the line x + y = 1; (0.2,0.2) lies farthest inside.
        let f = vec![
            vec![0.0, 1.0],
            vec![0.5, 0.45],
            vec![0.2, 0.2],
            vec![1.0, 0.0],
            vec![0.45, 0.5],
        ];
        assert_eq!(knee(&f), Some(2));
        // A front whose designs all lie on the line: the one nearest the ideal point.
        let line = vec![vec![0.0, 1.0], vec![0.4, 0.6], vec![1.0, 0.0]];
        assert_eq!(knee(&line), Some(1));
        // One design is its own knee; three objectives with repeated extremes fall back.
        assert_eq!(knee(&[vec![1.0, 2.0, 3.0]]), Some(0));
        assert_eq!(knee(&[]), None);
        let f3 = vec![
            vec![0.0, 1.0, 1.0],
            vec![1.0, 0.0, 1.0],
            vec![1.0, 1.0, 0.0],
            vec![0.3, 0.3, 0.3],
        ];
        assert_eq!(knee(&f3), Some(3));
    }
}
