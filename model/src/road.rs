//! Road excitation (docs/model.md §7): the random road's spectrum and its exact realisation, and the bump.
//!
//! The random road is synthesised in the spatial domain as a sum of harmonics on the grid
//! n_k = k / L_p with Gaussian complex amplitudes of variance 2 G_d(n_k) Δn (so its PSD is G_d
//! exactly), the right track correlated with the left by the real coherency γ(n_k). Sampling at
//! x_j = v t_j is an inverse FFT; the rear wheels see the same continuous profile shifted by the
//! wheelbase, which is a phase factor on each harmonic, so the delay τ = (l_f + l_r)/v is exact
//! whether or not it is a whole number of time steps.

use crate::config::Config;
use crate::math as m;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rustfft::num_complex::Complex64;
use rustfft::FftPlanner;
use std::f64::consts::PI;

/// The random road's statistics for one speed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoadSpectrum {
    /// G_d(n_0), m³.
    pub g_d_n0: f64,
    pub n_0: f64,
    pub n_00: f64,
    /// Vehicle speed, m/s.
    pub v: f64,
    /// Track width d (T_w of Eq. 14), m.
    pub track: f64,
    /// d^a / n_c of Eq. 14, m (derived from `track`, `coh_a`, `coh_n_c` by `from_config`: the
    /// coherence is evaluated at every node of every stationary integral, and pow is slow).
    pub coh_scale: f64,
    /// Wheelbase l_f + l_r, m.
    pub wheelbase: f64,
    pub coh_a: f64,
    pub coh_w: f64,
    pub coh_p: f64,
    pub coh_n_c: f64,
}

impl RoadSpectrum {
    pub fn from_config(cfg: &Config, v: f64) -> Self {
        let c = &cfg.road.coherence;
        RoadSpectrum {
            g_d_n0: cfg.g_d_n0(),
            n_0: cfg.road.n_0,
            n_00: cfg.road.n_00,
            v,
            track: cfg.vehicle.d,
            wheelbase: cfg.vehicle.l_f + cfg.vehicle.l_r,
            coh_a: c.a,
            coh_w: c.w,
            coh_p: c.p,
            coh_n_c: c.n_c,
            coh_scale: m::pow(cfg.vehicle.d, c.a) / c.n_c,
        }
    }

    /// Spatial one-sided displacement PSD G_d(n) = G_d(n_0) n_0² / (n² + n_00²), m³.
    pub fn g_d(&self, n: f64) -> f64 {
        self.g_d_n0 * self.n_0 * self.n_0 / (n * n + self.n_00 * self.n_00)
    }

    /// Temporal one-sided PSD of one track at frequency f (Hz): G_d(f/v)/v, m²/Hz.
    pub fn g_q(&self, f: f64) -> f64 {
        self.g_d(f / self.v) / self.v
    }

    /// ∫_f^∞ G_q(f') df' in closed form, m².
    pub fn tail_variance(&self, f: f64) -> f64 {
        let f0 = self.n_00 * self.v;
        self.g_d_n0 * self.n_0 * self.n_0 * self.v / f0 * (0.5 * PI - m::atan(f / f0))
    }

    /// Variance of one track, m².
    pub fn variance(&self) -> f64 {
        self.tail_variance(0.0)
    }

    /// Real coherency of the left and right tracks at spatial frequency n (Eq. 14).
    pub fn coherence(&self, n: f64) -> f64 {
        let x = n * self.coh_scale;
        let xw = if self.coh_w == 2.0 {
            x * x
        } else {
            m::pow(x, self.coh_w)
        };
        inv_pow(1.0 + xw, self.coh_p)
    }

    /// Rear-axle delay τ = wheelbase / v, s.
    pub fn delay(&self) -> f64 {
        self.wheelbase / self.v
    }
}

/// b^−p for b ≥ 1; a half-integer p (the default 3.5) by multiplications and one square root.
fn inv_pow(b: f64, p: f64) -> f64 {
    let twice = 2.0 * p;
    if twice.fract() == 0.0 && (0.0..=32.0).contains(&twice) {
        let whole = b.powi((p.floor()) as i32);
        let v = if twice as i32 % 2 == 1 {
            whole * b.sqrt()
        } else {
            whole
        };
        1.0 / v
    } else {
        m::pow(b, -p)
    }
}

/// Road heights under the four wheels, sampled at t_k = k dt, k = 0..=steps.
#[derive(Debug, Clone, PartialEq)]
pub struct RoadSamples {
    pub dt: f64,
    /// q[k] = [q_1, q_2, q_3, q_4] at t_k.
    pub q: Vec<[f64; 4]>,
}

/// The spatial harmonics of one random road realisation (kept for exact evaluation anywhere).
#[derive(Debug, Clone)]
pub struct RandomRoad {
    pub spectrum: RoadSpectrum,
    /// Spatial period L_p of the synthesis, m.
    pub period: f64,
    /// Complex amplitudes of harmonic k = 1..N/2−1 (index k−1), left and right track.
    pub left: Vec<Complex64>,
    pub right: Vec<Complex64>,
    /// FFT size and spatial step.
    pub n_fft: usize,
    pub h: f64,
}

impl RandomRoad {
    /// Draws the harmonics for a run of `steps + 1` samples with time step `dt`.
    /// The realisation depends only on (spectrum, dt, steps, seed).
    pub fn generate(spectrum: RoadSpectrum, dt: f64, steps: usize, seed: u64) -> Self {
        let h = spectrum.v * dt;
        let n_fft = (2 * (steps + 1)).next_power_of_two().max(16);
        let period = n_fft as f64 * h;
        let dn = 1.0 / period;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let half = n_fft / 2;
        let mut left = Vec::with_capacity(half - 1);
        let mut right = Vec::with_capacity(half - 1);
        for k in 1..half {
            let n = k as f64 * dn;
            let sd = (spectrum.g_d(n) * dn).sqrt();
            let a: [f64; 4] = std::array::from_fn(|_| StandardNormal.sample(&mut rng));
            let cl = Complex64::new(a[0], a[1]) * sd;
            let ci = Complex64::new(a[2], a[3]) * sd;
            let g = spectrum.coherence(n);
            left.push(cl);
            right.push(cl * g + ci * (1.0 - g * g).max(0.0).sqrt());
        }
        RandomRoad {
            spectrum,
            period,
            left,
            right,
            n_fft,
            h,
        }
    }

    /// Samples q_1..q_4 at t_k = k dt for k = 0..=steps (one inverse FFT per wheel).
    pub fn samples(&self, steps: usize) -> RoadSamples {
        let mut planner = FftPlanner::<f64>::new();
        let fft = planner.plan_fft_inverse(self.n_fft);
        let wb = self.spectrum.wheelbase;
        let track = |amp: &[Complex64], shift: f64| -> Vec<f64> {
            let mut buf = vec![Complex64::new(0.0, 0.0); self.n_fft];
            for (i, c) in amp.iter().enumerate() {
                let k = (i + 1) as f64;
                let ph = -2.0 * PI * k * shift / self.period;
                buf[i + 1] = c * Complex64::from_polar(1.0, ph);
            }
            fft.process(&mut buf);
            buf.iter().take(steps + 1).map(|z| z.re).collect()
        };
        let q1 = track(&self.left, 0.0);
        let q2 = track(&self.right, 0.0);
        let q3 = track(&self.left, wb);
        let q4 = track(&self.right, wb);
        let dt = self.h / self.spectrum.v;
        let q = (0..=steps).map(|k| [q1[k], q2[k], q3[k], q4[k]]).collect();
        RoadSamples { dt, q }
    }

    /// The left (`right = false`) or right track's height at distance x (m), by direct
    /// summation. Slow; for checks.
    pub fn profile_at(&self, x: f64, right: bool) -> f64 {
        let amp = if right { &self.right } else { &self.left };
        amp.iter()
            .enumerate()
            .map(|(i, c)| {
                (c * Complex64::from_polar(1.0, 2.0 * PI * (i + 1) as f64 * x / self.period)).re
            })
            .sum()
    }
}

/// The cosine bump of Eq. 23: front wheels at t_0, rear at t_0 + τ, both sides alike.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bump {
    pub h_b: f64,
    pub l_b: f64,
    pub v: f64,
    pub t_0: f64,
    pub delay: f64,
}

impl Bump {
    pub fn from_config(cfg: &Config) -> Self {
        let b = &cfg.scenario.bump;
        let v = b.v_kmh / 3.6;
        Bump {
            h_b: b.h_b,
            l_b: b.l_b,
            v,
            t_0: b.t_0,
            delay: (cfg.vehicle.l_f + cfg.vehicle.l_r) / v,
        }
    }

    /// Height of a wheel that reaches the bump at t_start.
    pub fn height(&self, t: f64, t_start: f64) -> f64 {
        let len = self.l_b / self.v;
        if t < t_start || t > t_start + len {
            0.0
        } else {
            0.5 * self.h_b * (1.0 - m::cos(2.0 * PI * self.v / self.l_b * (t - t_start)))
        }
    }

    pub fn samples(&self, dt: f64, steps: usize) -> RoadSamples {
        let q = (0..=steps)
            .map(|k| {
                let t = k as f64 * dt;
                let f = self.height(t, self.t_0);
                let r = self.height(t, self.t_0 + self.delay);
                [f, f, r, r]
            })
            .collect();
        RoadSamples { dt, q }
    }
}

/// Number of steps of a run of `duration` seconds at step `dt`.
pub fn steps_for(duration: f64, dt: f64) -> usize {
    (duration / dt).round() as usize
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spectral::{band_average, cross_spectrum, welch};

    fn spectrum() -> RoadSpectrum {
        RoadSpectrum::from_config(&Config::default(), 20.0)
    }

    /// The fast coherence (cached d^a/n_c, x² for W = 2, half-integer p without pow) is Eq. 14.
    #[test]
    fn coherence_is_eq_14() {
        let mut spec = spectrum();
        for (w, p) in [(2.0, 3.5), (2.0, 3.0), (1.7, 3.5), (2.0, 0.5), (2.5, 2.2)] {
            spec.coh_w = w;
            spec.coh_p = p;
            for i in 0..200 {
                let n = 1e-3 * 10f64.powf(i as f64 / 40.0);
                let x = n * spec.track.powf(spec.coh_a) / spec.coh_n_c;
                let want = (1.0 + x.powf(w)).powf(-p);
                let got = spec.coherence(n);
                assert!(
                    (got - want).abs() <= 1e-14 * want,
                    "W={w} p={p} n={n}: {got} vs {want}"
                );
            }
        }
    }

    /// Welch estimates of PSD and coherency, averaged over thirty 400 s realisations (a single
    /// record scatters by ~10 % in a 1/3-decade band at 0.5 Hz: 0.3 Hz × 400 s ≈ 100 dof).
    #[test]
    fn psd_and_coherence_match_the_model() {
        let spec = spectrum();
        let dt = 0.001;
        let steps = steps_for(400.0, dt);
        let seg = 16384;
        let seeds = 30;
        let mut p11 = Vec::new();
        let mut p22 = Vec::new();
        let mut c12 = Vec::new();
        let mut f = Vec::new();
        for seed in 0..seeds {
            let s = RandomRoad::generate(spec, dt, steps, 100 + seed).samples(steps);
            let q1: Vec<f64> = s.q.iter().map(|q| q[0]).collect();
            let q2: Vec<f64> = s.q.iter().map(|q| q[1]).collect();
            let (ff, a) = welch(&q1, dt, seg);
            let (_, b) = welch(&q2, dt, seg);
            let (_, c) = cross_spectrum(&q1, &q2, dt, seg);
            if p11.is_empty() {
                f = ff;
                p11 = vec![0.0; a.len()];
                p22 = vec![0.0; a.len()];
                c12 = vec![0.0; a.len()];
            }
            for i in 0..a.len() {
                p11[i] += a[i] / seeds as f64;
                p22[i] += b[i] / seeds as f64;
                c12[i] += c[i].re / seeds as f64;
            }
        }
        let model_psd: Vec<f64> = f.iter().map(|&x| spec.g_q(x)).collect();
        let model_cross: Vec<f64> = f
            .iter()
            .map(|&x| spec.coherence(x / spec.v) * spec.g_q(x))
            .collect();
        let mut lo = 0.5f64;
        while lo < 50.0 {
            let hi = (lo * 10f64.powf(1.0 / 3.0)).min(50.0);
            let model = band_average(&f, &model_psd, lo, hi);
            for (name, p) in [("q1", &p11), ("q2", &p22)] {
                let got = band_average(&f, p, lo, hi);
                assert!(
                    (got / model - 1.0).abs() < 0.04,
                    "PSD {name} in [{lo:.2},{hi:.2}] Hz: {got} vs {model}"
                );
            }
            // Coherency Re S12 / S11 against γ(n) (absolute: γ is tiny at high n).
            let g_model = band_average(&f, &model_cross, lo, hi) / model;
            let g_got = band_average(&f, &c12, lo, hi) / band_average(&f, &p11, lo, hi);
            assert!(
                (g_got - g_model).abs() < 0.02,
                "coherency [{lo:.2},{hi:.2}]: {g_got} vs {g_model}"
            );
            lo = hi;
        }
        // Where the tracks are coherent (0.1–0.5 Hz, γ from 0.9 to 0.5) the coherency matches too.
        let mut lo = 0.1f64;
        while lo < 0.5 {
            let hi = lo * 10f64.powf(1.0 / 3.0);
            let gm = band_average(&f, &model_cross, lo, hi) / band_average(&f, &model_psd, lo, hi);
            let gg = band_average(&f, &c12, lo, hi) / band_average(&f, &p11, lo, hi);
            assert!(
                gm > 0.3 && (gg - gm).abs() < 0.05,
                "[{lo:.2},{hi:.2}]: {gg} vs {gm}"
            );
            lo = hi;
        }
    }

    #[test]
    fn variance_matches_closed_form() {
        let spec = spectrum();
        let dt = 0.001;
        let steps = steps_for(400.0, dt);
        let mut acc = 0.0;
        let seeds = 4;
        for seed in 0..seeds {
            let s = RandomRoad::generate(spec, dt, steps, seed).samples(steps);
            acc += s.q.iter().map(|q| q[0] * q[0]).sum::<f64>() / s.q.len() as f64;
        }
        let var = acc / seeds as f64;
        // The synthesis resolves n ≥ 1/L_p and ≤ 1/(2h); the low cut-off n_00 keeps the
        // missing low band small, but 400 m records of a 90 m correlation length scatter.
        let want = spec.variance();
        assert!((var / want - 1.0).abs() < 0.1, "{var} vs {want}");
    }

    #[test]
    fn rear_delay_is_exact() {
        let spec = spectrum();
        // τ = 1.77 / 20 = 88.5 ms: not a whole number of 1 ms steps.
        let dt = 0.001;
        let steps = 4000;
        let road = RandomRoad::generate(spec, dt, steps, 3);
        let s = road.samples(steps);
        let rms = (spec.variance()).sqrt();
        for k in [0usize, 17, 500, 2999, 4000] {
            let t = k as f64 * dt;
            let x = spec.v * t;
            let q3 = road.profile_at(x - spec.wheelbase, false);
            let q4 = road.profile_at(x - spec.wheelbase, true);
            assert!((s.q[k][2] - q3).abs() < 1e-9 * rms, "q3 at k={k}");
            assert!((s.q[k][3] - q4).abs() < 1e-9 * rms, "q4 at k={k}");
            assert!((s.q[k][0] - road.profile_at(x, false)).abs() < 1e-9 * rms);
        }
        // With dt = 0.5 ms the delay is 177 steps: q_3[k] = q_1[k − 177].
        let dt = 0.0005;
        let road = RandomRoad::generate(spec, dt, 8000, 3);
        let s = road.samples(8000);
        for k in 177..8000 {
            assert!((s.q[k][2] - s.q[k - 177][0]).abs() < 1e-12 * rms);
            assert!((s.q[k][3] - s.q[k - 177][1]).abs() < 1e-12 * rms);
        }
    }

    #[test]
    fn same_seed_same_road_bit_for_bit() {
        let spec = spectrum();
        let a = RandomRoad::generate(spec, 0.001, 20000, 1).samples(20000);
        let b = RandomRoad::generate(spec, 0.001, 20000, 1).samples(20000);
        assert_eq!(a, b);
        let c = RandomRoad::generate(spec, 0.001, 20000, 2).samples(20000);
        assert_ne!(a, c);
    }

    #[test]
    fn bump_shape() {
        let cfg = Config::default();
        let b = Bump::from_config(&cfg);
        let dt = 0.001;
        let s = b.samples(dt, steps_for(5.0, dt));
        let len = b.l_b / b.v; // 0.108 s
        let tau = b.delay;
        let peak_front = s.q.iter().map(|q| q[0]).fold(0.0, f64::max);
        assert!((peak_front - 0.03).abs() < 1e-6);
        // Zero before t_0 and after the bump, peak at its middle, left = right, rear delayed.
        for (k, q) in s.q.iter().enumerate() {
            let t = k as f64 * dt;
            assert_eq!(q[0], q[1]);
            assert_eq!(q[2], q[3]);
            if t < 2.0 || t > 2.0 + len {
                assert_eq!(q[0], 0.0);
            }
            if t < 2.0 + tau || t > 2.0 + tau + len {
                assert_eq!(q[2], 0.0);
            }
        }
        let mid = 2.0 + len / 2.0;
        assert!((b.height(mid, 2.0) - 0.03).abs() < 1e-12);
        assert!((b.height(2.0 + len / 4.0, 2.0) - 0.015).abs() < 1e-12);
        assert!((b.height(mid + tau, 2.0 + tau) - 0.03).abs() < 1e-12);
    }
}
