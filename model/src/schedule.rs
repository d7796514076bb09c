//! A gain schedule K(v) over speed (SPEC §9.3): one gain per speed breakpoint, interpolated
//! linearly element by element between them and held at the nearest end outside, and the checks
//! that say what the schedule buys over one robust gain and what interpolation costs.

use crate::config::{Condition, Config};
use crate::evaluator::{EvalError, Evaluator, Status};
use faer::Mat;

/// Breakpoint speeds (km/h, increasing) and their gains.
#[derive(Debug, Clone)]
pub struct Schedule {
    pub speeds: Vec<f64>,
    pub gains: Vec<Mat<f64>>,
}

impl Schedule {
    /// Refuses speeds that are not finite, positive and strictly increasing, and gains of
    /// different shapes.
    pub fn new(speeds: Vec<f64>, gains: Vec<Mat<f64>>) -> Result<Self, String> {
        if speeds.is_empty() || speeds.len() != gains.len() {
            return Err(format!("{} speeds for {} gains", speeds.len(), gains.len()));
        }
        if !speeds.iter().all(|v| v.is_finite() && *v > 0.0)
            || speeds.windows(2).any(|w| w[1] <= w[0])
        {
            return Err(format!(
                "the speeds {speeds:?} must be positive and strictly increasing"
            ));
        }
        let shape = (gains[0].nrows(), gains[0].ncols());
        if gains.iter().any(|k| (k.nrows(), k.ncols()) != shape) {
            return Err("the breakpoint gains differ in shape".into());
        }
        Ok(Schedule { speeds, gains })
    }

    /// The breakpoints at or below and at or above `v` (the same one at a breakpoint and
    /// outside the range).
    pub fn bracket(&self, v: f64) -> (usize, usize) {
        let n = self.speeds.len();
        match self.speeds.iter().position(|s| *s >= v) {
            None => (n - 1, n - 1),
            Some(0) => (0, 0),
            Some(i) if self.speeds[i] == v => (i, i),
            Some(i) => (i - 1, i),
        }
    }

    /// K(v) = K_i + (v − v_i)/(v_{i+1} − v_i) (K_{i+1} − K_i), held outside the range.
    pub fn gain(&self, v: f64) -> Mat<f64> {
        let (lo, hi) = self.bracket(v);
        if lo == hi {
            return self.gains[lo].clone();
        }
        let t = (v - self.speeds[lo]) / (self.speeds[hi] - self.speeds[lo]);
        let (a, b) = (&self.gains[lo], &self.gains[hi]);
        Mat::from_fn(a.nrows(), a.ncols(), |i, j| {
            a[(i, j)] + t * (b[(i, j)] - a[(i, j)])
        })
    }
}

/// What one check point says (SPEC §9.3): H of the interpolated schedule, of the single robust
/// gain and of the lower and upper breakpoints' gains at (v, payload); `None` where that gain
/// does not stabilise the plant. `stable`: the schedule stabilises the plant at v and, at a
/// midpoint, at 9 evenly spaced speeds inside its interval.
#[derive(Debug, Clone, PartialEq)]
pub struct Check {
    pub v_kmh: f64,
    pub payload: f64,
    pub stable: bool,
    pub h_schedule: Option<f64>,
    pub h_robust: Option<f64>,
    pub h_lower: Option<f64>,
    pub h_upper: Option<f64>,
    /// H of every breakpoint's gain at this point (for the figure).
    pub h_breakpoints: Vec<Option<f64>>,
}

/// The check points: every breakpoint and every midpoint, increasing.
pub fn check_speeds(speeds: &[f64]) -> Vec<f64> {
    let mut v = speeds.to_vec();
    v.extend(speeds.windows(2).map(|w| 0.5 * (w[0] + w[1])));
    v.sort_by(f64::total_cmp);
    v
}

/// The checks of `schedule` against the robust gain at every check point and payload, on the
/// road roughness of `road` (the first condition's).
pub fn checks(
    cfg: &Config,
    schedule: &Schedule,
    robust: &Mat<f64>,
    payloads: &[f64],
    road: &Condition,
) -> Result<Vec<Check>, EvalError> {
    let mut out = Vec::new();
    for v in check_speeds(&schedule.speeds) {
        for &m in payloads {
            let point = Condition {
                v_kmh: v,
                payload: m,
                weight: 1.0,
                ..*road
            };
            let ev = Evaluator::from_config(&cfg.with_conditions(&[point]))?;
            let h = |k: &Mat<f64>| {
                let o = ev.score_gain(k).0;
                (o.status == Status::Ok).then_some(o.h)
            };
            let (lo, hi) = schedule.bracket(v);
            let plant = &ev.nominal().plant;
            // By the config's law (an LQG check point has its filter at that speed).
            let stabilises = |k: &Mat<f64>| {
                ev.closed_loop(plant, k)
                    .poles()
                    .is_ok_and(|p| p.iter().all(|z| z.0 < 0.0))
            };
            let mut stable = stabilises(&schedule.gain(v));
            if lo != hi {
                let (a, b) = (schedule.speeds[lo], schedule.speeds[hi]);
                stable &=
                    (1..=9).all(|i| stabilises(&schedule.gain(a + (b - a) * i as f64 / 10.0)));
            }
            out.push(Check {
                v_kmh: v,
                payload: m,
                stable,
                h_schedule: h(&schedule.gain(v)),
                h_robust: h(robust),
                h_lower: h(&schedule.gains[lo]),
                h_upper: h(&schedule.gains[hi]),
                h_breakpoints: schedule.gains.iter().map(&h).collect(),
            });
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolation_is_linear_and_held_outside() {
        let k = |x: f64| Mat::from_fn(2, 3, |i, j| x + (i * 3 + j) as f64);
        let s = Schedule::new(vec![30.0, 60.0, 120.0], vec![k(0.0), k(10.0), k(40.0)]).unwrap();
        assert_eq!(s.gain(30.0), k(0.0));
        assert_eq!(s.gain(20.0), k(0.0));
        assert_eq!(s.gain(200.0), k(40.0));
        assert_eq!(s.gain(45.0), k(5.0));
        assert_eq!(s.gain(90.0), k(25.0));
        assert_eq!(s.bracket(60.0), (1, 1));
        assert_eq!(s.bracket(61.0), (1, 2));
        assert_eq!(check_speeds(&s.speeds), vec![30.0, 45.0, 60.0, 90.0, 120.0]);
        assert!(Schedule::new(vec![60.0, 30.0], vec![k(0.0), k(1.0)]).is_err());
        assert!(Schedule::new(vec![30.0], vec![k(0.0), k(1.0)]).is_err());
    }
}
