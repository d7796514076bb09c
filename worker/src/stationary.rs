//! Stationary (infinite-horizon) RMS on the random road from the closed loop's frequency
//! response (SPEC §5.2): RMS_j² = ∫ [H(f) S(f) H(f)ᴴ]_jj df with the exact coherence and delay.
//!
//! The left and right tracks drive the front wheels directly and the rear wheels delayed by τ,
//! so each track enters through b_L(ω) = b_1 + b_3 e^{−jωτ} (and likewise right), and
//! S = G_q(f) [[1, γ], [γ, 1]] on (left, right). A_cl is reduced once to Hessenberg form, so
//! each frequency costs one O(n²) Hessenberg solve. The integral is Gauss–Legendre on panels
//! in ln f: logarithmic panels plus panels scaled to the half-width of every lightly damped
//! pole; the tyre-load feedthrough beyond f_max is added in closed form.

use crate::closed_loop::{ClosedLoop, Rms, N_OUT_CL};
use crate::linalg::schur::{hessenberg, real_schur};
use crate::linalg::{from_colmajor, to_colmajor, LinalgError};
use crate::model::N_X;
use crate::road::RoadSpectrum;
use rustfft::num_complex::Complex64 as C64;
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

    /// Poles of a closed loop (for its quadrature panels).
    pub fn poles(cl: &ClosedLoop) -> Result<Vec<(f64, f64)>, LinalgError> {
        Ok(real_schur(&to_colmajor(cl.a.as_ref()), N_X)?.eigenvalues())
    }

    /// Stationary RMS of the 11 indices and 4 forces. `poles` are those of `cl` if known.
    pub fn rms(&self, cl: &ClosedLoop, poles: Option<&[(f64, f64)]>) -> Result<Rms, LinalgError> {
        let owned;
        let poles = match poles {
            Some(p) => p,
            None => {
                owned = Self::poles(cl)?;
                &owned
            }
        };
        let (nodes, weights) = self.quadrature(poles);
        let resp = Response::new(cl, self.spectrum.delay());
        let mut buf = Workspace::new();
        let mut ms = [0.0f64; N_OUT_CL];
        // Below f_min the PSD is flat (road) or vanishing (accelerations): a rectangle.
        let head = resp.output_psd(self.f_min, &self.spectrum, &mut buf);
        for j in 0..N_OUT_CL {
            ms[j] += head[j] * self.f_min;
        }
        for (f, w) in nodes.iter().zip(&weights) {
            let p = resp.output_psd(*f, &self.spectrum, &mut buf);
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

/// The closed loop in Hessenberg coordinates: A = Q H Qᵀ, with Qᵀ b and C Q precomputed.
struct Response {
    h: Vec<f64>,
    qb: [[f64; N_X]; 4],
    cq: Vec<[f64; N_X]>,
    d: Vec<[f64; 4]>,
    tau: f64,
}

struct Workspace {
    m: Vec<C64>,
}

impl Workspace {
    fn new() -> Self {
        Workspace {
            m: vec![C64::new(0.0, 0.0); N_X * N_X],
        }
    }
}

impl Response {
    fn new(cl: &ClosedLoop, tau: f64) -> Self {
        let (h, q) = hessenberg(&to_colmajor(cl.a.as_ref()), N_X);
        let qm = from_colmajor(&q, N_X, N_X);
        let qb_m = qm.transpose() * &cl.b;
        let cq_m = &cl.c * &qm;
        let qb = std::array::from_fn(|i| std::array::from_fn(|r| qb_m[(r, i)]));
        let cq = (0..N_OUT_CL)
            .map(|j| std::array::from_fn(|c| cq_m[(j, c)]))
            .collect();
        let d = (0..N_OUT_CL)
            .map(|j| std::array::from_fn(|i| cl.d[(j, i)]))
            .collect();
        Response { h, qb, cq, d, tau }
    }

    /// One-sided PSD of every output at frequency f.
    fn output_psd(&self, f: f64, spec: &RoadSpectrum, ws: &mut Workspace) -> [f64; N_OUT_CL] {
        let n = N_X;
        let w = 2.0 * PI * f;
        let s = C64::new(0.0, w);
        let delay = C64::from_polar(1.0, -w * self.tau);
        // Right-hand sides: left track (q1 + q3 delayed), right track (q2 + q4 delayed).
        let mut rl = [C64::new(0.0, 0.0); N_X];
        let mut rr = [C64::new(0.0, 0.0); N_X];
        for r in 0..n {
            rl[r] = self.qb[0][r] + delay * self.qb[2][r];
            rr[r] = self.qb[1][r] + delay * self.qb[3][r];
        }
        // M = sI − H (upper Hessenberg), row-major copy into the workspace.
        let m = &mut ws.m;
        for i in 0..n {
            let j0 = i.saturating_sub(1);
            for j in 0..j0 {
                m[i * n + j] = C64::new(0.0, 0.0);
            }
            for j in j0..n {
                m[i * n + j] = C64::new(-self.h[i + j * n], 0.0);
            }
            m[i * n + i] += s;
        }
        // Gaussian elimination with adjacent-row partial pivoting.
        for k in 0..n - 1 {
            let below = m[(k + 1) * n + k];
            if below.norm_sqr() > m[k * n + k].norm_sqr() {
                for j in k..n {
                    m.swap(k * n + j, (k + 1) * n + j);
                }
                rl.swap(k, k + 1);
                rr.swap(k, k + 1);
            }
            let piv = m[k * n + k];
            let l = m[(k + 1) * n + k] / piv;
            if l != C64::new(0.0, 0.0) {
                for j in k..n {
                    let v = m[k * n + j];
                    m[(k + 1) * n + j] -= l * v;
                }
                rl[k + 1] -= l * rl[k];
                rr[k + 1] -= l * rr[k];
            }
        }
        for k in (0..n).rev() {
            let (mut sl, mut sr) = (rl[k], rr[k]);
            for j in k + 1..n {
                sl -= m[k * n + j] * rl[j];
                sr -= m[k * n + j] * rr[j];
            }
            let inv = m[k * n + k].inv();
            rl[k] = sl * inv;
            rr[k] = sr * inv;
        }
        let g = spec.g_q(f);
        let coh = spec.coherence(f / spec.v);
        let mut out = [0.0; N_OUT_CL];
        for (j, o) in out.iter_mut().enumerate() {
            let c = &self.cq[j];
            let d = &self.d[j];
            let mut hl = C64::new(d[0], 0.0) + delay * d[2];
            let mut hr = C64::new(d[1], 0.0) + delay * d[3];
            for r in 0..n {
                hl += rl[r] * c[r];
                hr += rr[r] * c[r];
            }
            *o = g * (hl.norm_sqr() + hr.norm_sqr() + 2.0 * coh * (hl * hr.conj()).re);
        }
        out
    }
}
