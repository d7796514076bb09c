//! ISO 2631-1:1997 (Annex A) frequency weightings of whole-body vibration: W_k for vertical
//! acceleration, W_e for rotational acceleration, and the overall value a_v. People feel a 5 Hz
//! shake far more than a 0.5 Hz float; these weightings say by how much, as the standard's
//! analogue filters W = H_h H_l H_t H_s (band limits, acceleration–velocity transition, upward
//! step). Their magnitude weighs the PSD of an index in the stationary integral.

use crate::closed_loop::N_OUT_CL;
use crate::linalg::expm::expm;
use faer::Mat;
use rustfft::num_complex::Complex64;
use std::f64::consts::{FRAC_1_SQRT_2, PI};

/// The comfort indices, in report order.
pub const COMFORT_NAMES: [&str; 4] = ["zs_acc_wk", "roll_acc_we", "pitch_acc_we", "comfort_av"];
pub const COMFORT_UNITS: [&str; 4] = ["m/s²", "rad/s²", "rad/s²", "m/s²"];

/// Which closed-loop output each weighted index weighs: z̈_s (0) by W_k, φ̈ (9) and θ̈ (10)
/// by W_e.
pub const WEIGHTED: [(usize, Weighting); 3] =
    [(0, Weighting::Wk), (9, Weighting::We), (10, Weighting::We)];

/// ISO 2631-1 weighted RMS of the body at the centre of mass, and the overall value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Comfort {
    /// `COMFORT_NAMES` order: a_wz, a_w,roll, a_w,pitch, a_v.
    pub values: [f64; 4],
}

impl Comfort {
    /// From the three weighted RMS values.
    pub fn new(zs: f64, roll: f64, pitch: f64) -> Self {
        Comfort {
            values: [zs, roll, pitch, overall(zs, roll, pitch)],
        }
    }
}

/// |W(j2πf)|² for each closed-loop output: the weighting of the weighted indices, 0 for the
/// others (their weighted mean square is not used).
pub fn weights_squared(f: f64) -> [f64; N_OUT_CL] {
    let mut w = [0.0; N_OUT_CL];
    let (wk, we) = (
        Weighting::Wk.magnitude_squared(f),
        Weighting::We.magnitude_squared(f),
    );
    for (j, kind) in WEIGHTED {
        w[j] = match kind {
            Weighting::Wk => wk,
            Weighting::We => we,
        };
    }
    w
}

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
        self.magnitude_squared(f_hz).sqrt()
    }

    /// |W(j 2π f)|² in real arithmetic, section by section (|s² + a s + b|² at s = jω is
    /// (b − ω²)² + (a ω)²): the stationary integral evaluates it at every node.
    pub fn magnitude_squared(self, f_hz: f64) -> f64 {
        let p = self.params();
        let w = 2.0 * PI * f_hz;
        let w2 = w * w;
        let rad = |f: f64| 2.0 * PI * f;
        let q1 = FRAC_1_SQRT_2;
        let second = |wn: f64, q: f64| {
            let re = wn * wn - w2;
            let im = wn * w / q;
            re * re + im * im
        };
        let (w1, w2n, w3, w4) = (rad(p.f1), rad(p.f2), rad(p.f3), rad(p.f4));
        let h_h = w2 * w2 / second(w1, q1);
        let h_l = (w2n * w2n) * (w2n * w2n) / second(w2n, q1);
        let h_t = (w2 + w3 * w3) * (w4 * w4) * (w4 * w4) / (second(w4, p.q4) * (w3 * w3));
        let h_s = match p.step {
            Some((f5, q5, f6, q6)) => second(rad(f5), q5) / second(rad(f6), q6),
            None => 1.0,
        };
        h_h * h_l * h_t * h_s
    }
}

/// A weighting as a filter for sampled signals: the state-space cascade of its four sections,
/// discretised exactly for an input that is linear between samples (as the time domain holds
/// the road), x_{k+1} = Φ x_k + γ₀ u_k + γ₁ u_{k+1}, z_k = c x_k + d u_k.
#[derive(Debug, Clone)]
pub struct Filter {
    phi: Vec<f64>,
    g0: Vec<f64>,
    g1: Vec<f64>,
    c: Vec<f64>,
    d: f64,
}

/// A single-input single-output continuous system (A row-major).
#[derive(Debug, Clone)]
pub struct StateSpace {
    pub n: usize,
    pub a: Vec<f64>,
    pub b: Vec<f64>,
    pub c: Vec<f64>,
    pub d: f64,
}

/// One section b(s)/a(s) with deg b ≤ deg a = 2 (coefficients of s², s, 1).
type Section = ([f64; 3], [f64; 3]);

impl Weighting {
    /// The four sections of W = H_h H_l H_t H_s.
    fn sections(self) -> Vec<Section> {
        let p = self.params();
        let w = |f: f64| 2.0 * PI * f;
        let q1 = FRAC_1_SQRT_2;
        let den = |wn: f64, q: f64| [1.0, wn / q, wn * wn];
        let (w1, w2, w3, w4) = (w(p.f1), w(p.f2), w(p.f3), w(p.f4));
        let mut out = vec![
            ([1.0, 0.0, 0.0], den(w1, q1)),
            ([0.0, 0.0, w2 * w2], den(w2, q1)),
            ([0.0, w4 * w4 / w3, w4 * w4], den(w4, p.q4)),
        ];
        if let Some((f5, q5, f6, q6)) = p.step {
            out.push((den(w(f5), q5), den(w(f6), q6)));
        }
        out
    }

    /// The weighting as a continuous state-space system x' = A x + B u, z = C x + D u: the
    /// controllable canonical forms of its sections, cascaded (A row-major, n × n).
    pub fn state_space(self) -> StateSpace {
        let secs = self.sections();
        let n = 2 * secs.len();
        let mut a = vec![0.0; n * n];
        let mut b = vec![0.0; n];
        let mut c = vec![0.0; n];
        let mut d = 1.0;
        for (k, (num, den)) in secs.iter().enumerate() {
            // b(s)/a(s) = num[0] + (r1 s + r0)/(s² + a1 s + a0).
            let (a1, a0) = (den[1], den[2]);
            let d_k = num[0];
            let (r1, r0) = (num[1] - d_k * a1, num[2] - d_k * a0);
            let i = 2 * k;
            // States (s_1, s_2): s_1' = s_2, s_2' = −a0 s_1 − a1 s_2 + v, out = r0 s_1 + r1 s_2 + d_k v,
            // where v (this section's input) = previous output = c x + d u.
            a[i * n + i + 1] = 1.0;
            a[(i + 1) * n + i] = -a0;
            a[(i + 1) * n + i + 1] = -a1;
            for j in 0..n {
                a[(i + 1) * n + j] += c[j];
            }
            b[i + 1] += d;
            let mut c_new: Vec<f64> = c.iter().map(|x| d_k * x).collect();
            c_new[i] += r0;
            c_new[i + 1] += r1;
            c = c_new;
            d *= d_k;
        }
        StateSpace { n, a, b, c, d }
    }

    /// The weighting as a filter for samples `dt` apart.
    pub fn filter(self, dt: f64) -> Filter {
        let StateSpace { n, a, b, c, d } = self.state_space();
        // exp of [[A h, B h, 0], [0, 0, 1], [0, 0, 0]]: Φ, then γ₀ + γ₁ and γ₁ from its blocks.
        let m = n + 2;
        let big = Mat::from_fn(m, m, |i, j| {
            if i < n && j < n {
                a[i * n + j] * dt
            } else if i < n && j == n {
                b[i] * dt
            } else if i == n && j == n + 1 {
                1.0
            } else {
                0.0
            }
        });
        let e = expm(big.as_ref());
        let phi = (0..n * n).map(|k| e[(k / n, k % n)]).collect();
        let g1: Vec<f64> = (0..n).map(|i| e[(i, n + 1)]).collect();
        let g0 = (0..n).map(|i| e[(i, n)] - g1[i]).collect();
        Filter { phi, g0, g1, c, d }
    }
}

impl Filter {
    /// RMS of the filtered samples, the filter starting at rest.
    pub fn rms(&self, u: impl Iterator<Item = f64>) -> f64 {
        let mut f = self.start();
        for v in u {
            f.push(v);
        }
        f.rms()
    }

    /// A running filter at rest, fed one sample at a time.
    pub fn start(&self) -> Running<'_> {
        let n = self.c.len();
        Running {
            f: self,
            x: vec![0.0; n],
            next: vec![0.0; n],
            prev: None,
            sum: 0.0,
            count: 0,
        }
    }
}

/// A [`Filter`] in the middle of a record: its state and the running mean square.
#[derive(Debug, Clone)]
pub struct Running<'a> {
    f: &'a Filter,
    x: Vec<f64>,
    next: Vec<f64>,
    prev: Option<f64>,
    sum: f64,
    count: usize,
}

impl Running<'_> {
    pub fn push(&mut self, v: f64) {
        let (f, n) = (self.f, self.x.len());
        if let Some(p) = self.prev {
            for i in 0..n {
                let mut s = f.g0[i] * p + f.g1[i] * v;
                for j in 0..n {
                    s += f.phi[i * n + j] * self.x[j];
                }
                self.next[i] = s;
            }
            std::mem::swap(&mut self.x, &mut self.next);
        }
        let z: f64 = f.c.iter().zip(&self.x).map(|(c, x)| c * x).sum::<f64>() + f.d * v;
        self.sum += z * z;
        self.count += 1;
        self.prev = Some(v);
    }

    /// RMS of the filtered samples so far.
    pub fn rms(&self) -> f64 {
        (self.sum / self.count.max(1) as f64).sqrt()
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
    /// |W_e| against the values its formula gives there and ISO 8041's reference value.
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
        // ISO 8041's reference value of W_e at its reference frequency 100 rad/s (15.915 Hz).
        let we = Weighting::We.magnitude(100.0 / (2.0 * PI));
        assert!((we / 0.06287 - 1.0).abs() < 1e-3, "W_e(100 rad/s) = {we}");
        // Band limits: nothing passes at DC, little far above 100 Hz.
        assert!(Weighting::Wk.magnitude(1e-4) < 1e-6);
        assert!(Weighting::We.magnitude(1e4) < 1e-3);
    }

    /// The filter's steady-state response to a sampled sine has the gain |W| at that
    /// frequency (after its transient, over whole periods).
    #[test]
    fn the_sampled_filter_has_the_weightings_gain() {
        let dt = 1e-3;
        for kind in [Weighting::Wk, Weighting::We] {
            let filt = kind.filter(dt);
            for f in [0.5, 2.0, 5.0, 20.0] {
                let n = (60.0 / dt) as usize;
                let skip = (30.0 / dt) as usize;
                let sig = (0..n).map(|k| (2.0 * PI * f * k as f64 * dt).sin());
                // RMS over the last 30 s minus the first 30 s, via two runs.
                let all = filt.rms(sig.clone());
                let head = filt.rms(sig.take(skip));
                let tail_ms =
                    (all * all * n as f64 - head * head * skip as f64) / (n - skip) as f64;
                let gain = (2.0 * tail_ms).sqrt();
                let want = kind.magnitude(f);
                assert!(
                    (gain / want - 1.0).abs() < 2e-3,
                    "{kind:?} {f} Hz: {gain} vs {want}"
                );
            }
        }
    }

    /// The real-arithmetic |W|² is the squared modulus of the complex response.
    #[test]
    fn the_squared_magnitude_is_that_of_the_response() {
        for kind in [Weighting::Wk, Weighting::We] {
            for k in 0..200 {
                let f = 1e-3 * 10f64.powf(k as f64 * 6.0 / 200.0);
                let (a, b) = (kind.magnitude_squared(f), kind.response(f).norm_sqr());
                assert!((a / b - 1.0).abs() < 1e-12, "{kind:?} {f} Hz: {a} vs {b}");
            }
        }
    }

    #[test]
    fn the_overall_value_combines_the_axes() {
        assert_eq!(overall(0.3, 0.0, 0.0), 0.3);
        assert!((overall(0.0, 1.0, 1.0) - (0.63f64.powi(2) + 0.16).sqrt()).abs() < 1e-15);
    }
}
