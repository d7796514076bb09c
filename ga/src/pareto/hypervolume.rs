//! The exact hypervolume of a set of points (minimisation) against a reference point: the
//! volume of the union of the boxes [p, r]. Points that are not strictly better than r in
//! every objective add nothing and are dropped.
//!
//! Dimension sweep (slicing, "HSO"): sort by the last objective, and integrate the
//! (d−1)-dimensional hypervolume of the points seen so far over each slab. In two dimensions
//! the area is one sweep of a list kept sorted by the first objective, so three objectives cost
//! O(n²) and four O(n³): milliseconds for the fronts of an hmas run (hundreds of designs).

/// The hypervolume of `points` (each of `reference.len()` objectives) against `reference`.
pub fn hypervolume(points: &[Vec<f64>], reference: &[f64]) -> f64 {
    let d = reference.len();
    let inside: Vec<&[f64]> = points
        .iter()
        .map(|p| p.as_slice())
        .filter(|p| p.len() == d && p.iter().zip(reference).all(|(x, r)| x < r))
        .collect();
    if inside.is_empty() || d == 0 {
        return 0.0;
    }
    slab(&inside, reference, d)
}

/// The hypervolume that `p` adds to `set`: the volume of [p, r] that no point of `set`
/// dominates, i.e. HV(set ∪ {p}) − HV(set). It is the box of p less the hypervolume of the
/// points of `set` raised to p (q ∨ p, componentwise max), of which only the non-dominated
/// ones matter; near a front that set is far smaller than `set`, which makes adding designs
/// one by one cheap where recomputing the whole front is not (four objectives and more).
pub fn contribution<'a>(
    p: &[f64],
    set: impl IntoIterator<Item = &'a [f64]>,
    reference: &[f64],
) -> f64 {
    let d = reference.len();
    if p.len() != d || !p.iter().zip(reference).all(|(x, r)| x < r) {
        return 0.0;
    }
    let boxed: f64 = p.iter().zip(reference).map(|(x, r)| r - x).product();
    let mut raised: Vec<Vec<f64>> = set
        .into_iter()
        .filter(|q| q.len() == d)
        .map(|q| {
            q.iter()
                .zip(p)
                .map(|(a, b)| a.max(*b))
                .collect::<Vec<f64>>()
        })
        .filter(|q| q.iter().zip(reference).all(|(x, r)| x < r))
        .collect();
    if raised.iter().any(|q| q.as_slice() == p) {
        return 0.0;
    }
    // Non-dominated filter: in lexicographic order a point can only be dominated by one
    // before it.
    raised.sort_by(|a, b| {
        a.iter()
            .zip(b)
            .map(|(x, y)| x.total_cmp(y))
            .find(|o| o.is_ne())
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    let mut kept: Vec<Vec<f64>> = Vec::new();
    for q in raised {
        if !kept.iter().any(|k| k.iter().zip(&q).all(|(a, b)| a <= b)) {
            kept.push(q);
        }
    }
    (boxed - hypervolume(&kept, reference)).max(0.0)
}

/// Hypervolume in the first `d` coordinates.
fn slab(points: &[&[f64]], r: &[f64], d: usize) -> f64 {
    match d {
        1 => r[0] - points.iter().map(|p| p[0]).fold(f64::INFINITY, f64::min),
        2 => {
            let mut sorted: Vec<(f64, f64)> = points.iter().map(|p| (p[0], p[1])).collect();
            sorted.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
            area(&sorted, r)
        }
        3 => {
            // The slabs of z share one list sorted by x: each point is inserted once.
            let mut order: Vec<&[f64]> = points.to_vec();
            order.sort_by(|a, b| a[2].total_cmp(&b[2]));
            let mut xy: Vec<(f64, f64)> = Vec::with_capacity(order.len());
            let mut v = 0.0;
            for (i, p) in order.iter().enumerate() {
                let at = xy.partition_point(|q| (q.0, q.1) < (p[0], p[1]));
                xy.insert(at, (p[0], p[1]));
                let next = order.get(i + 1).map_or(r[2], |q| q[2]);
                if next > p[2] {
                    v += area(&xy, r) * (next - p[2]);
                }
            }
            v
        }
        _ => {
            let mut order: Vec<&[f64]> = points.to_vec();
            order.sort_by(|a, b| a[d - 1].total_cmp(&b[d - 1]));
            let mut v = 0.0;
            for i in 0..order.len() {
                let next = order.get(i + 1).map_or(r[d - 1], |q| q[d - 1]);
                if next > order[i][d - 1] {
                    v += slab(&order[..=i], r, d - 1) * (next - order[i][d - 1]);
                }
            }
            v
        }
    }
}

/// The area dominated by 2-D points sorted by x (then y), up to (r_0, r_1).
fn area(sorted: &[(f64, f64)], r: &[f64]) -> f64 {
    let mut a = 0.0;
    let mut best_y = r[1];
    for (i, &(x, y)) in sorted.iter().enumerate() {
        best_y = best_y.min(y);
        let next = sorted.get(i + 1).map_or(r[0], |q| q.0);
        a += (next - x) * (r[1] - best_y);
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    /// Brute force: the grid of every point's coordinates; a cell counts when a point weakly
    /// dominates its lower corner.
    fn brute(points: &[Vec<f64>], r: &[f64]) -> f64 {
        let d = r.len();
        let inside: Vec<&Vec<f64>> = points
            .iter()
            .filter(|p| p.iter().zip(r).all(|(x, y)| x < y))
            .collect();
        let axes: Vec<Vec<f64>> = (0..d)
            .map(|k| {
                let mut v: Vec<f64> = inside.iter().map(|p| p[k]).chain([r[k]]).collect();
                v.sort_by(f64::total_cmp);
                v.dedup();
                v
            })
            .collect();
        let mut total = 0.0;
        let mut idx = vec![0usize; d];
        'cells: loop {
            if (0..d).all(|k| idx[k] + 1 < axes[k].len()) {
                let lo: Vec<f64> = (0..d).map(|k| axes[k][idx[k]]).collect();
                if inside
                    .iter()
                    .any(|p| p.iter().zip(&lo).all(|(x, l)| x <= l))
                {
                    total += (0..d)
                        .map(|k| axes[k][idx[k] + 1] - axes[k][idx[k]])
                        .product::<f64>();
                }
            }
            for k in 0..d {
                idx[k] += 1;
                if idx[k] < axes[k].len() {
                    continue 'cells;
                }
                idx[k] = 0;
            }
            break;
        }
        total
    }

    #[test]
    fn contributions_add_up_to_the_hypervolume() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for d in 2..=5 {
            let r = vec![1.2; d];
            let pts: Vec<Vec<f64>> = (0..40)
                .map(|_| (0..d).map(|_| rng.random::<f64>() * 1.3).collect())
                .collect();
            let mut sum = 0.0;
            for k in 0..pts.len() {
                sum += contribution(&pts[k], pts[..k].iter().map(|q| q.as_slice()), &r);
            }
            let whole = hypervolume(&pts, &r);
            assert!(
                (sum - whole).abs() <= 1e-12 * whole,
                "d {d}: {sum} vs {whole}"
            );
            // A point already present, or dominated, adds nothing.
            assert_eq!(
                contribution(&pts[3], pts.iter().map(|q| q.as_slice()), &r),
                0.0
            );
        }
    }

    #[test]
    fn simple_cases_by_hand() {
        assert_eq!(hypervolume(&[vec![0.5, 0.5]], &[1.0, 1.0]), 0.25);
        // Two overlapping boxes: 0.5·0.8 + 0.8·0.5 − 0.5·0.5.
        let v = hypervolume(&[vec![0.5, 0.2], vec![0.2, 0.5]], &[1.0, 1.0]);
        assert!((v - 0.55).abs() < 1e-15, "{v}");
        // A point beyond the reference in one objective adds nothing.
        assert_eq!(hypervolume(&[vec![0.5, 1.5]], &[1.0, 1.0]), 0.0);
        assert_eq!(hypervolume(&[vec![0.0, 0.0, 0.0]], &[1.0, 2.0, 3.0]), 6.0);
    }

    #[test]
    fn equals_brute_force_on_random_sets() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for d in 2..=4 {
            for n in [1usize, 2, 5, 9, 14] {
                let pts: Vec<Vec<f64>> = (0..n)
                    .map(|_| (0..d).map(|_| rng.random::<f64>() * 1.3).collect())
                    .collect();
                let r = vec![1.2; d];
                let (a, b) = (hypervolume(&pts, &r), brute(&pts, &r));
                assert!(
                    (a - b).abs() <= 1e-12 * b.max(1.0),
                    "d {d} n {n}: {a} vs {b}"
                );
            }
        }
    }
}
