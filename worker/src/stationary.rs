//! Stationary (infinite-horizon) RMS on the random road from the closed loop's frequency
//! response (SPEC §5.2): RMS_j² = ∫ [H(f) S(f) H(f)ᴴ]_jj df with the exact coherence and delay.
//!
//! The left and right tracks drive the front wheels directly and the rear wheels delayed by τ,
//! so each track enters through b_L(ω) = b_1 + b_3 e^{−jωτ} (and likewise right), and
//! S = G_q(f) [[1, γ], [γ, 1]] on (left, right). A_cl is reduced once to real Schur form, so
//! each frequency costs one O(n²) quasi-triangular back substitution. The integral is Gauss–Legendre on panels
//! in ln f: logarithmic panels plus panels scaled to the half-width of every lightly damped
//! pole; the tyre-load feedthrough beyond f_max is added in closed form.

use crate::closed_loop::{ClosedLoop, Rms, N_OUT_CL};
use crate::linalg::schur::{real_schur, RealSchur};
use crate::linalg::{from_colmajor, to_colmajor, LinalgError};
use crate::model::N_X;
use crate::road::RoadSpectrum;
use std::f64::consts::PI;

#[derive(Debug, Clone)]
pub struct Stationary {
    pub spectrum: RoadSpectrum,
    pub f_min: f64,
    pub f_max: f64,
    pub points_per_decade: usize,
}

impl Stationary {
    /// Panel breakpoints for a closed loop with the given poles: a logarithmic set, plus
    /// f_d + σ·{0, ±1, ±3, ±8} around each lightly damped pole (σ = |Re λ|/2π is the
    /// half-width of its resonance), poles at nearly the same place sharing one set.
    pub fn breakpoints(&self, poles: &[(f64, f64)]) -> Vec<f64> {
        let decades = (self.f_max / self.f_min).log10();
        let panels = ((decades * self.points_per_decade as f64) / GAUSS_ORDER as f64)
            .ceil()
            .max(1.0) as usize;
        let mut f: Vec<f64> = (0..=panels)
            .map(|i| self.f_min * 10f64.powf(decades * i as f64 / panels as f64))
            .collect();
        let mut res: Vec<(f64, f64)> = poles
            .iter()
            .filter(|p| p.1 > 0.0)
            .map(|&(re, im)| (im / (2.0 * PI), re.abs() / (2.0 * PI)))
            .filter(|&(fd, sigma)| sigma <= 0.3 * fd)
            .collect();
        res.sort_by(|a, b| a.0.partial_cmp(&b.0).expect("finite poles"));
        // Poles at nearly the same frequency and of nearly the same width share breakpoints
        // (the four corners' stator modes); a sharp and a broad one at one frequency do not.
        let mut groups: Vec<(f64, f64)> = Vec::new();
        for (fd, sigma) in res {
            let near = groups.iter_mut().find(|g| {
                (fd - g.0).abs() < 0.25 * g.1.min(sigma) && g.1.max(sigma) < 1.5 * g.1.min(sigma)
            });
            match near {
                Some(g) => g.1 = g.1.min(sigma),
                None => groups.push((fd, sigma)),
            }
        }
        for (fd, sigma) in groups {
            for c in [-8.0, -3.0, -1.0, 0.0, 1.0, 3.0, 8.0] {
                let x = fd + c * sigma;
                if x > self.f_min && x < self.f_max {
                    f.push(x);
                }
            }
        }
        f.sort_by(|a, b| a.partial_cmp(b).expect("finite grid"));
        f.dedup_by(|a, b| (*a - *b).abs() <= 1e-9 * b.abs());
        f
    }

    /// Quadrature nodes and weights in f for ∫ P(f) df: Gauss–Legendre on each panel in u = ln f.
    pub fn quadrature(&self, poles: &[(f64, f64)]) -> (Vec<f64>, Vec<f64>) {
        let bp = self.breakpoints(poles);
        let mut nodes = Vec::with_capacity(bp.len() * GAUSS_ORDER);
        let mut weights = Vec::with_capacity(bp.len() * GAUSS_ORDER);
        for w in bp.windows(2) {
            let (ua, ub) = (w[0].ln(), w[1].ln());
            let (mid, half) = (0.5 * (ua + ub), 0.5 * (ub - ua));
            for (x, wt) in GAUSS_X.iter().zip(GAUSS_W.iter()) {
                let f = (mid + half * x).exp();
                nodes.push(f);
                weights.push(wt * half * f);
            }
        }
        (nodes, weights)
    }

    /// Stationary RMS of the 11 indices and 4 forces; an unstable closed loop has none.
    pub fn rms(&self, cl: &ClosedLoop) -> Result<Rms, LinalgError> {
        let sch = real_schur(&to_colmajor(cl.a.as_ref()), N_X)?;
        let poles = sch.eigenvalues();
        let max_re = poles.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max);
        if !(max_re < 0.0) {
            return Err(LinalgError::Unstable(max_re));
        }
        let (nodes, weights) = self.quadrature(&poles);
        let resp = Response::new(cl, &sch, self.spectrum.delay());
        let mut ms = [0.0f64; N_OUT_CL];
        // Below f_min the PSD is flat (road) or vanishing (accelerations): a rectangle.
        let head = resp.output_psd(self.f_min, &self.spectrum);
        for j in 0..N_OUT_CL {
            ms[j] += head[j] * self.f_min;
        }
        for (f, w) in nodes.iter().zip(&weights) {
            let p = resp.output_psd(*f, &self.spectrum);
            for j in 0..N_OUT_CL {
                ms[j] += w * p[j];
            }
        }
        // Tail beyond f_max: only direct feedthrough of the road survives (|H| → |D|); the
        // coherence has vanished there, and the front/rear cross terms oscillate away.
        let tail = self.spectrum.tail_variance(self.f_max);
        for j in 0..N_OUT_CL {
            let d2: f64 = (0..4).map(|i| cl.d[(j, i)] * cl.d[(j, i)]).sum();
            ms[j] += d2 * tail;
        }
        let rms = Rms::from_mean_squares(&ms);
        if !rms.is_finite() {
            return Err(LinalgError::NotFinite);
        }
        Ok(rms)
    }
}

/// Gauss–Legendre order of every panel.
const GAUSS_ORDER: usize = 8;
const GAUSS_X: [f64; GAUSS_ORDER] = [
    -0.960_289_856_497_536_2,
    -0.796_666_477_413_626_7,
    -0.525_532_409_916_329,
    -0.183_434_642_495_649_8,
    0.183_434_642_495_649_8,
    0.525_532_409_916_329,
    0.796_666_477_413_626_7,
    0.960_289_856_497_536_2,
];
const GAUSS_W: [f64; GAUSS_ORDER] = [
    0.101_228_536_290_376_26,
    0.222_381_034_453_374_47,
    0.313_706_645_877_887_3,
    0.362_683_783_378_362,
    0.362_683_783_378_362,
    0.313_706_645_877_887_3,
    0.222_381_034_453_374_47,
    0.101_228_536_290_376_26,
];

/// The closed loop in real Schur coordinates: A = Z T Zᵀ with T quasi-upper-triangular, Zᵀ b and
/// C Z precomputed. (sI − T) needs no elimination, only a back substitution with real
/// coefficients; the two tracks' real and imaginary parts travel together as the four lanes of
/// one `[f64; 4]` (left re, left im, right re, right im), which the compiler vectorises.
struct Response {
    /// T, column-major.
    t: Vec<f64>,
    /// Diagonal blocks (first row, size 1 or 2), bottom to top.
    blocks: Vec<(usize, usize)>,
    /// Zᵀ b_i of the four wheel inputs.
    zb: [[f64; N_X]; 4],
    /// C Z by state: `cz[r][j]` is output j's coefficient on Schur coordinate r.
    cz: Vec<[f64; N_OUT_CL]>,
    d: Vec<[f64; 4]>,
    tau: f64,
}

impl Response {
    fn new(cl: &ClosedLoop, sch: &RealSchur, tau: f64) -> Self {
        let n = N_X;
        let z = from_colmajor(&sch.z, n, n);
        let zb_m = z.transpose() * &cl.b;
        let cz_m = &cl.c * &z;
        let zb = std::array::from_fn(|i| std::array::from_fn(|r| zb_m[(r, i)]));
        let cz = (0..n)
            .map(|r| std::array::from_fn(|j| cz_m[(j, r)]))
            .collect();
        let d = (0..N_OUT_CL)
            .map(|j| std::array::from_fn(|i| cl.d[(j, i)]))
            .collect();
        let t = sch.t.clone();
        let mut blocks = Vec::new();
        let mut k = 0;
        while k < n {
            let size = if k + 1 < n && t[k + 1 + k * n] != 0.0 {
                2
            } else {
                1
            };
            blocks.push((k, size));
            k += size;
        }
        blocks.reverse();
        Response {
            t,
            blocks,
            zb,
            cz,
            d,
            tau,
        }
    }

    /// One-sided PSD of every output at frequency f.
    fn output_psd(&self, f: f64, spec: &RoadSpectrum) -> [f64; N_OUT_CL] {
        let n = N_X;
        let w = 2.0 * PI * f;
        // e^{−jωτ} = dc + j ds.
        let (sin, dc) = (w * self.tau).sin_cos();
        let ds = -sin;
        // Right-hand sides: left track (q1 + q3 delayed), right track (q2 + q4 delayed).
        let mut x = [[0.0f64; 4]; N_X];
        for (r, xr) in x.iter_mut().enumerate() {
            let (b1, b2, b3, b4) = (self.zb[0][r], self.zb[1][r], self.zb[2][r], self.zb[3][r]);
            *xr = [b1 + dc * b3, ds * b3, b2 + dc * b4, ds * b4];
        }
        // (jωI − T) x = r, bottom block first; a solved block moves T[0..k, block] x_block
        // to the right-hand sides above it.
        let t = &self.t;
        for &(k, size) in &self.blocks {
            if size == 1 {
                // x_k = r_k / (jω − t) = r_k (−t − jω) / (t² + ω²).
                let tk = t[k + k * n];
                let den = 1.0 / (tk * tk + w * w);
                let (pr, pi) = (-tk * den, -w * den);
                let r = x[k];
                x[k] = [
                    r[0] * pr - r[1] * pi,
                    r[0] * pi + r[1] * pr,
                    r[2] * pr - r[3] * pi,
                    r[2] * pi + r[3] * pr,
                ];
            } else {
                // [[s − a, −b], [−c, s − d]] [x_k; x_k1] = [r_k; r_k1] by Cramer's rule.
                let (a, c) = (t[k + k * n], t[k + 1 + k * n]);
                let (b, d) = (t[k + (k + 1) * n], t[k + 1 + (k + 1) * n]);
                // det = (s − a)(s − d) − bc = (ad − bc − ω²) − jω(a + d); 1/det = (p, q).
                let (dr, di) = (a * d - b * c - w * w, -w * (a + d));
                let m = 1.0 / (dr * dr + di * di);
                let (p, q) = (dr * m, -di * m);
                let (r0, r1) = (x[k], x[k + 1]);
                for lane in [0, 2] {
                    let (u0, v0, u1, v1) = (r0[lane], r0[lane + 1], r1[lane], r1[lane + 1]);
                    // n0 = (s − d) r0 + b r1, n1 = c r0 + (s − a) r1, with s = jω.
                    let (n0r, n0i) = (-d * u0 - w * v0 + b * u1, w * u0 - d * v0 + b * v1);
                    let (n1r, n1i) = (c * u0 - a * u1 - w * v1, c * v0 + w * u1 - a * v1);
                    x[k][lane] = n0r * p - n0i * q;
                    x[k][lane + 1] = n0r * q + n0i * p;
                    x[k + 1][lane] = n1r * p - n1i * q;
                    x[k + 1][lane + 1] = n1r * q + n1i * p;
                }
            }
            for col in k..k + size {
                let xc = x[col];
                let tc = &t[col * n..col * n + k];
                for (xi, &tik) in x[..k].iter_mut().zip(tc) {
                    for l in 0..4 {
                        xi[l] += tik * xc[l];
                    }
                }
            }
        }
        // y_j = Σ_r cz[r][j] x_r + D_j (q1 + q3 delayed, q2 + q4 delayed).
        let mut y = [[0.0f64; 4]; N_OUT_CL];
        for (yj, d) in y.iter_mut().zip(&self.d) {
            *yj = [d[0] + dc * d[2], ds * d[2], d[1] + dc * d[3], ds * d[3]];
        }
        for (cr, xr) in self.cz.iter().zip(&x) {
            for (yj, &c) in y.iter_mut().zip(cr) {
                for l in 0..4 {
                    yj[l] += c * xr[l];
                }
            }
        }
        let g = spec.g_q(f);
        let coh = spec.coherence(f / spec.v);
        std::array::from_fn(|j| {
            let [lr, li, rr, ri] = y[j];
            g * (lr * lr + li * li + rr * rr + ri * ri + 2.0 * coh * (lr * rr + li * ri))
        })
    }
}

#[cfg(test)]
mod tests {
    use crate::closed_loop::ClosedLoop;
    use crate::config::{Config, EvaluatorKind, ScenarioKind};
    use crate::control::skyhook_gain;
    use crate::evaluator::{Evaluator, Status};
    use crate::linalg::LinalgError;

    /// Positive velocity feedback (a "negative skyhook") destabilises the body: the stationary
    /// response refuses it instead of integrating a frequency response that has no meaning.
    #[test]
    fn an_unstable_closed_loop_has_no_stationary_rms() {
        let cfg = Config::default();
        let ev = Evaluator::new(&cfg, EvaluatorKind::Stationary, ScenarioKind::Random).unwrap();
        let k = skyhook_gain(&ev.plant, -2.0e4);
        let cl = ClosedLoop::new(&ev.plant, &k);
        let max_re = cl
            .poles()
            .unwrap()
            .iter()
            .map(|p| p.0)
            .fold(f64::MIN, f64::max);
        assert!(max_re > 0.0, "the test gain must destabilise: {max_re}");
        match ev.rms_for_gain(&k) {
            Err(LinalgError::Unstable(re)) => assert!((re - max_re).abs() <= 1e-9 * max_re.abs()),
            other => panic!("expected Unstable, got {other:?}"),
        }
    }

    /// The fitness call skips the Riccati solver's pole check (the stationary response does it)
    /// and must give exactly what the fully checked path gives.
    #[test]
    fn evaluate_equals_the_checked_path() {
        let cfg = Config::default();
        let ev = Evaluator::new(&cfg, EvaluatorKind::Stationary, ScenarioKind::Random).unwrap();
        let mut w = crate::compare::bryson_for(&cfg).unwrap();
        for scale in [1.0, 1e3, 1e-2] {
            w[0] *= scale;
            let o = ev.evaluate(&w);
            assert_eq!(o.status, Status::Ok);
            let sol = ev.lqr(&w).unwrap();
            assert!(sol.closed_loop_poles.iter().all(|p| p.0 < 0.0));
            let checked = ev.score(&ev.rms_for_gain(&sol.k).unwrap());
            assert_eq!(o.h.to_bits(), checked.h.to_bits());
            assert_eq!(o.fitness.to_bits(), checked.fitness.to_bits());
        }
    }
}
