//! ISO 2631-1:1997 (Annex A) frequency weightings of whole-body vibration: W_k for vertical
//! acceleration, W_e for rotational acceleration, and the overall value a_v. People feel a 5 Hz
//! shake far more than a 0.5 Hz float; these weightings say by how much, as the standard's
//! analogue filters W = H_h H_l H_t H_s (band limits, acceleration–velocity transition, upward
//! step). Their magnitude weighs the PSD of an index in the stationary integral.

use rustfft::num_complex::Complex64;
use std::f64::consts::{FRAC_1_SQRT_2, PI};

/// Multiplying factors of ISO 2631-1 for the rotational axes at the seat (m/rad).
pub const ROLL_FACTOR: f64 = 0.63;
pub const PITCH_FACTOR: f64 = 0.4;

/// The weightings hmas uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Weighting {
    /// Vertical (z) acceleration.
    Wk,
    /// Rotational (roll, pitch) acceleration.
    We,
}

struct Params {
    f1: f64,
    f2: f64,
    f3: f64,
    f4: f64,
    q4: f64,
    /// (f_5, Q_5, f_6, Q_6) of the upward step, if any.
    step: Option<(f64, f64, f64, f64)>,
}

impl Weighting {
    fn params(self) -> Params {
        match self {
            Weighting::Wk => Params {
                f1: 0.4,
                f2: 100.0,
                f3: 12.5,
                f4: 12.5,
                q4: 0.63,
                step: Some((2.37, 0.91, 3.35, 0.91)),
            },
            Weighting::We => Params {
                f1: 0.4,
                f2: 100.0,
                f3: 1.0,
                f4: 1.0,
                q4: 0.63,
                step: None,
            },
        }
    }

    /// W(j 2π f).
    pub fn response(self, f_hz: f64) -> Complex64 {
        let p = self.params();
        let s = Complex64::new(0.0, 2.0 * PI * f_hz);
        let w = |f: f64| 2.0 * PI * f;
        let q1 = FRAC_1_SQRT_2;
        let second = |wn: f64, q: f64| s * s + s * (wn / q) + wn * wn;
        let h_h = s * s / second(w(p.f1), q1);
        let h_l = Complex64::from(w(p.f2) * w(p.f2)) / second(w(p.f2), q1);
        let h_t = (s + w(p.f3)) * (w(p.f4) * w(p.f4)) / (second(w(p.f4), p.q4) * w(p.f3));
        let h_s = match p.step {
            Some((f5, q5, f6, q6)) => second(w(f5), q5) / second(w(f6), q6),
            None => Complex64::from(1.0),
        };
        h_h * h_l * h_t * h_s
    }

    /// |W(j 2π f)|.
    pub fn magnitude(self, f_hz: f64) -> f64 {
        self.response(f_hz).norm()
    }
}

/// The overall value a_v = √(a_wz² + (0.63 a_w,roll)² + (0.4 a_w,pitch)²).
pub fn overall(a_wz: f64, a_w_roll: f64, a_w_pitch: f64) -> f64 {
    (a_wz * a_wz + (ROLL_FACTOR * a_w_roll).powi(2) + (PITCH_FACTOR * a_w_pitch).powi(2)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// |W_k| against the factors ISO 2631-1 tabulates at nominal frequencies (three decimals),
    /// and |W_e| against the values its formula gives there.
    #[test]
    fn magnitudes_match_the_standards_tables() {
        for (f, want) in [
            (0.5, 0.418),
            (1.0, 0.482),
            (4.0, 0.967),
            (8.0, 1.036),
            (16.0, 0.768),
            (31.5, 0.405),
        ] {
            let got = Weighting::Wk.magnitude(f);
            // The table has three significant digits.
            assert!(
                (got / want - 1.0).abs() < 1e-3,
                "W_k({f} Hz) = {got}, table {want}"
            );
        }
        for (f, want) in [(1.0, 0.880), (2.0, 0.512), (4.0, 0.253)] {
            let got = Weighting::We.magnitude(f);
            assert!(
                (got / want - 1.0).abs() < 1e-3,
                "W_e({f} Hz) = {got}, expected {want}"
            );
        }
        // Band limits: nothing passes at DC, little far above 100 Hz.
        assert!(Weighting::Wk.magnitude(1e-4) < 1e-6);
        assert!(Weighting::We.magnitude(1e4) < 1e-3);
    }

    #[test]
    fn the_overall_value_combines_the_axes() {
        assert_eq!(overall(0.3, 0.0, 0.0), 0.3);
        assert!((overall(0.0, 1.0, 1.0) - (0.63f64.powi(2) + 0.16).sqrt()).abs() < 1e-15);
    }
}
