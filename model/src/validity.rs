//! Where a result leaves the model's validity (docs/model.md §6): the model is linear, with the
//! unbalanced magnetic force linearised in e/g₀ (k_e) and the tyre always on the road. A design
//! or a scenario that drives the eccentricity to a sizeable share of the magnetic gap, or the
//! tyre load's RMS beyond the static load (the wheel lifts off), gets numbers that the linear
//! model cannot vouch for; every report says so.

use crate::config::{Config, EvaluatorKind, ScenarioKind, N_OUT};

/// The eccentricity RMS, as a share of the magnetic gap g₀, beyond which a result is flagged:
/// at 3σ the rotor then comes within 30 % of g₀ of its rest position, where the UMF's
/// linearisation is no longer small against its value.
pub const E_RMS_SHARE: f64 = 0.1;

/// Whether results of `scenario` evaluated by `kind` are stationary Gaussian RMS values, so that
/// a flag can give the share of time beyond a level (a transient such as the bump has none).
pub fn gaussian(scenario: ScenarioKind, kind: EvaluatorKind) -> bool {
    scenario == ScenarioKind::Random && kind == EvaluatorKind::Stationary
}

/// 1 − Φ(x) for the standard normal distribution (Abramowitz and Stegun 7.1.26, within 1.5e-7):
/// the share of time a Gaussian signal spends beyond x of its σ.
fn upper_tail(x: f64) -> f64 {
    let z = x / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.327_591_1 * z.abs());
    let poly = t
        * (0.254_829_592
            + t * (-0.284_496_736
                + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    let erfc = poly * (-z * z).exp();
    let erfc = if z >= 0.0 { erfc } else { 2.0 - erfc };
    0.5 * erfc
}

/// The static tyre load of each corner, N, with `payload` kg on board (at the centre of mass,
/// as the operating conditions put it).
pub fn static_tyre_loads(cfg: &Config, payload: f64) -> [f64; 4] {
    let v = &cfg.vehicle;
    let wb = v.l_f + v.l_r;
    let body = (v.m_s + payload) * v.g;
    let wheel = (v.m_ms + v.m_t) * v.g;
    let front = body * v.l_r / (2.0 * wb) + wheel;
    let rear = body * v.l_f / (2.0 * wb) + wheel;
    [front, front, rear, rear]
}

/// The flags of the 11 RMS values `rms` (docs/model.md §6 order) of one design in one condition
/// with `payload` kg on board; empty when the result is inside the model's validity. `gaussian`:
/// the RMS are of the stationary random road, so the share of time the wheel is off the road
/// follows from the normal tail (a transient such as the bump has no such share).
pub fn flags(cfg: &Config, payload: f64, rms: &[f64; N_OUT], gaussian: bool) -> Vec<String> {
    let mut out = Vec::new();
    let g0 = cfg.motor.g_0;
    for i in 0..4 {
        let e = rms[1 + i];
        if e > E_RMS_SHARE * g0 {
            out.push(format!(
                "eccentricity e{}: RMS {:.3} mm is {:.0} % of the magnetic gap g_0 = {} mm \
                 (3σ {:.3} mm): beyond {:.0} % the linearised magnetic force (k_e) and the \
                 motor's clearance no longer hold",
                i + 1,
                1e3 * e,
                100.0 * e / g0,
                1e3 * g0,
                3e3 * e,
                100.0 * E_RMS_SHARE
            ));
        }
    }
    // The tyre pulls the wheel down in the linear model; a real one cannot. When the load's
    // RMS swing exceeds the static load the wheel is off the road for a sixth of the time or more.
    let loads = static_tyre_loads(cfg, payload);
    for i in 0..4 {
        let sd = rms[5 + i];
        if sd > loads[i] {
            let how_often = if gaussian {
                format!(
                    "lifts off about {:.0} % of the time",
                    100.0 * upper_tail(loads[i] / sd)
                )
            } else {
                "lifts off".to_string()
            };
            out.push(format!(
                "tyre load fd{}: RMS {:.0} N exceeds the static load {:.0} N: the wheel \
                 {how_often}, which the linear tyre (always on the road) does not see",
                i + 1,
                sd,
                loads[i],
            ));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_normal_tail_and_the_static_loads() {
        assert!((upper_tail(0.0) - 0.5).abs() < 1e-7);
        assert!((upper_tail(1.0) - 0.158_655_25).abs() < 2e-7);
        assert!((upper_tail(3.0) - 0.001_349_9).abs() < 2e-7);
        let cfg = Config::default();
        let l = static_tyre_loads(&cfg, 0.0);
        let v = &cfg.vehicle;
        let total = (v.m_s + 4.0 * (v.m_ms + v.m_t)) * v.g;
        assert!((l.iter().sum::<f64>() - total).abs() < 1e-9 * total);
        assert!(l[0] > l[2], "the front carries more (l_r > l_f)");
    }

    #[test]
    fn results_beyond_the_model_are_flagged() {
        let cfg = Config::default();
        let mut rms = [0.0; N_OUT];
        assert!(flags(&cfg, 0.0, &rms, true).is_empty());
        rms[3] = 0.081; // e3: 81 mm against a 6 mm gap
        rms[6] = 5000.0; // fd2 far beyond the static load
        let f = flags(&cfg, 0.0, &rms, true);
        assert_eq!(f.len(), 2, "{f:?}");
        assert!(f[0].starts_with("eccentricity e3") && f[1].starts_with("tyre load fd2"));
        // A payload raises the static load: the same swing may then keep the wheel down.
        rms[6] = 3000.0; // above 2551 N empty, below 3361 N with 300 kg
        assert!(flags(&cfg, 0.0, &rms, true)
            .iter()
            .any(|s| s.contains("fd2")));
        assert!(!flags(&cfg, 300.0, &rms, true)
            .iter()
            .any(|s| s.contains("fd2")));
    }
}
