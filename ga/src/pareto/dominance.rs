//! Who beats whom among designs with several objectives and constraints: Deb's constrained
//! domination, the fast non-dominated sort and the crowding distance of NSGA-II (Deb et al.
//! 2002). Ties are broken by index everywhere, so a sort is a pure function of its input.

use std::cmp::Ordering;

/// What dominance needs of a design: its objectives (minimised) and its constraint violation
/// (0 for a feasible design; +∞ for a failed evaluation).
#[derive(Debug, Clone, Copy)]
pub struct Point<'a> {
    pub objectives: &'a [f64],
    pub violation: f64,
}

impl Point<'_> {
    pub fn feasible(&self) -> bool {
        self.violation == 0.0
    }
}

/// Plain Pareto dominance of objective vectors: no worse in every objective, better in one.
pub fn dominates(a: &[f64], b: &[f64]) -> bool {
    let mut better = false;
    for (x, y) in a.iter().zip(b) {
        if x > y {
            return false;
        }
        better |= x < y;
    }
    better
}

/// Deb's constrained domination: a feasible design dominates an infeasible one, two infeasible
/// ones compare by violation, two feasible ones by Pareto dominance.
pub fn constrained_dominates(a: &Point, b: &Point) -> bool {
    match (a.feasible(), b.feasible()) {
        (true, false) => true,
        (false, true) => false,
        (false, false) => a.violation.total_cmp(&b.violation) == Ordering::Less,
        (true, true) => dominates(a.objectives, b.objectives),
    }
}

/// The fronts of the fast non-dominated sort under constrained domination: `fronts[0]` holds
/// the designs no other dominates, `fronts[1]` those dominated only by the first front, and so
/// on. Each front lists its indices in increasing order.
pub fn non_dominated_sort(points: &[Point]) -> Vec<Vec<usize>> {
    let n = points.len();
    let mut dominated_by_count = vec![0usize; n];
    let mut dominates_list: Vec<Vec<usize>> = vec![Vec::new(); n];
    for i in 0..n {
        for j in i + 1..n {
            if constrained_dominates(&points[i], &points[j]) {
                dominates_list[i].push(j);
                dominated_by_count[j] += 1;
            } else if constrained_dominates(&points[j], &points[i]) {
                dominates_list[j].push(i);
                dominated_by_count[i] += 1;
            }
        }
    }
    let mut fronts = Vec::new();
    let mut current: Vec<usize> = (0..n).filter(|&i| dominated_by_count[i] == 0).collect();
    while !current.is_empty() {
        let mut next = Vec::new();
        for &i in &current {
            for &j in &dominates_list[i] {
                dominated_by_count[j] -= 1;
                if dominated_by_count[j] == 0 {
                    next.push(j);
                }
            }
        }
        next.sort_unstable();
        fronts.push(current);
        current = next;
    }
    fronts
}

/// The crowding distance of each member of one front (in the front's order): the sum over
/// objectives of the normalised gap between its two neighbours; the extremes of every
/// objective get +∞ so that they survive. Infeasible members are ranked by violation alone, so
/// their distance is 0 (it never decides between them).
pub fn crowding_distance(points: &[Point], front: &[usize]) -> Vec<f64> {
    let n = front.len();
    let mut d = vec![0.0; n];
    if n == 0 || !points[front[0]].feasible() {
        return d;
    }
    if n <= 2 {
        return vec![f64::INFINITY; n];
    }
    let m = points[front[0]].objectives.len();
    for k in 0..m {
        let mut order: Vec<usize> = (0..n).collect();
        let obj = |i: usize| points[front[i]].objectives[k];
        order.sort_by(|&a, &b| obj(a).total_cmp(&obj(b)).then(a.cmp(&b)));
        let (lo, hi) = (obj(order[0]), obj(order[n - 1]));
        d[order[0]] = f64::INFINITY;
        d[order[n - 1]] = f64::INFINITY;
        let span = hi - lo;
        if span <= 0.0 || !span.is_finite() {
            continue;
        }
        for w in 1..n - 1 {
            let i = order[w];
            if d[i].is_finite() {
                d[i] += (obj(order[w + 1]) - obj(order[w - 1])) / span;
            }
        }
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pts(v: &[(Vec<f64>, f64)]) -> Vec<Point<'_>> {
        v.iter()
            .map(|(o, c)| Point {
                objectives: o,
                violation: *c,
            })
            .collect()
    }

    /// Fronts checked by hand: (1,4) (2,2) (4,1) are mutually non-dominated; (3,3) is
    /// dominated by (2,2) only; (4,4) by all three of the first front and by (3,3); (5,5)
    /// likewise one level further; the infeasible ones follow in order of violation, the
    /// failed (∞) one last.
    #[test]
    fn fronts_of_a_hand_checked_set() {
        let data = vec![
            (vec![3.0, 3.0], 0.0),                     // 0
            (vec![1.0, 4.0], 0.0),                     // 1
            (vec![0.5, 0.5], 0.3),                     // 2 infeasible
            (vec![4.0, 4.0], 0.0),                     // 3
            (vec![2.0, 2.0], 0.0),                     // 4
            (vec![4.0, 1.0], 0.0),                     // 5
            (vec![0.1, 0.1], 0.1),                     // 6 infeasible, less violated
            (vec![f64::NAN, f64::NAN], f64::INFINITY), // 7 failed
            (vec![4.0, 4.0], 0.0),                     // 8 equal to 3: neither dominates
        ];
        let p = pts(&data);
        let fronts = non_dominated_sort(&p);
        assert_eq!(
            fronts,
            vec![
                vec![1, 4, 5],
                vec![0],
                vec![3, 8],
                vec![6],
                vec![2],
                vec![7]
            ]
        );
        assert!(constrained_dominates(&p[3], &p[6]));
        assert!(!constrained_dominates(&p[3], &p[8]));
    }

    /// Front (1,5) (2,3) (3,2) (5,1) on a span of 4 in both objectives: the inner two get
    /// (3−1)/4 + (2−1)/4... computed by hand below; the extremes are infinite.
    #[test]
    fn crowding_of_a_hand_checked_front() {
        let data = vec![
            (vec![2.0, 3.0], 0.0),
            (vec![5.0, 1.0], 0.0),
            (vec![1.0, 5.0], 0.0),
            (vec![3.0, 2.0], 0.0),
        ];
        let p = pts(&data);
        let d = crowding_distance(&p, &[0, 1, 2, 3]);
        // (2,3): neighbours in f1 are 1 and 3 → 2/4; in f2 are 2 and 5 → 3/4.
        assert_eq!(d[0], 0.5 + 0.75);
        // (3,2): neighbours in f1 are 2 and 5 → 3/4; in f2 are 1 and 3 → 2/4.
        assert_eq!(d[3], 0.75 + 0.5);
        assert!(d[1].is_infinite() && d[2].is_infinite());
        assert_eq!(crowding_distance(&p, &[0, 3]), vec![f64::INFINITY; 2]);
    }
}
