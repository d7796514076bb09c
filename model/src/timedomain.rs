//! Time-domain evaluation (docs/model.md §9): the closed loop discretised exactly with the road input
//! held first-order (piecewise linear between samples):
//!
//!   x_{k+1} = Φ x_k + Γ₀ w_k + Γ₁ w_{k+1},
//!
//! from one exponential of the block matrix [[A h, B h, 0], [0, 0, I], [0, 0, 0]]. A zero-order
//! hold would bias the tyre load by about +1 % at 1 ms. The optional high-fidelity mode adds
//! the harmonic UMF residual F_h(t) from the full air-gap integral, held over each step (it
//! depends on the state, so only its value at t_k is known when stepping to t_{k+1}).

use crate::closed_loop::{ClosedLoop, Rms, N_OUT_CL};
use crate::linalg::expm::expm;
use crate::linalg::LinalgError;
use crate::model::{dof_ms, dof_t};
use crate::road::RoadSamples;
use crate::umf::Umf;
use faer::linalg::solvers::Solve;
use faer::Mat;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// How the run starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Start {
    /// Static equilibrium on the initial road heights, x(0) = −A_cl⁻¹ B q(0).
    Equilibrium,
    /// At rest, x(0) = 0.
    Rest,
}

/// A time-domain scenario: sampled road, start, and optionally the UMF harmonics and
/// actuator saturation.
#[derive(Debug, Clone)]
pub struct TimeDomain {
    pub road: RoadSamples,
    pub start: Start,
    /// The motor model and the vehicle speed (m/s) for the harmonic UMF residual.
    pub umf: Option<(Umf, f64)>,
    /// Actuator saturation f_sat (N): the applied command is clip(−K x, ±f_sat). The excess
    /// s = clip(u) − u depends on the state, so, like F_h, it is held over each step.
    pub saturation: Option<f64>,
    /// Seed of the sampled sensor noise of an LQG loop (its own ChaCha8 stream, 1, beside
    /// the road's 0), each sample N(0, V/dt) held over its step.
    pub noise_seed: u64,
    /// The road after the run's last sample (the same realisation), which a preview reads
    /// ahead; empty without preview.
    pub beyond: Vec<[f64; 4]>,
}

/// Exact FOH discretisation of one closed loop.
struct Discrete {
    m: usize,
    phi: Vec<f64>, // row-major n × n
    g0: Vec<f64>,  // row-major n × m
    g1: Vec<f64>,
    c: Vec<f64>, // row-major N_OUT_CL × n
    d: Vec<f64>, // row-major N_OUT_CL × m
}

/// Sampled outputs of a run (for plots): y[k][j] for the 11 indices then 4 forces.
#[derive(Debug, Clone)]
pub struct Trajectory {
    pub dt: f64,
    pub y: Vec<[f64; N_OUT_CL]>,
}

/// Where each group of inputs sits in the input vector
/// w = [q (4); F_h (4)?; noise?; u_ff (4)?; s (4)?].
#[derive(Debug, Clone, Copy)]
struct Inputs {
    umf: Option<usize>,
    /// Where the sensor noise starts, and how many sensors.
    noise: Option<(usize, usize)>,
    /// The preview feedforward, held first-order like the road it comes from.
    ff: Option<usize>,
    sat: Option<usize>,
    m: usize,
}

impl TimeDomain {
    fn inputs(&self, cl: &ClosedLoop) -> Inputs {
        let mut m = 4;
        let umf = self.umf.as_ref().map(|_| {
            m += 4;
            m - 4
        });
        let noise = cl.noise.as_ref().map(|v| {
            let p = v.v.len();
            m += p;
            (m - p, p)
        });
        let ff = cl.preview.as_ref().map(|_| {
            m += 4;
            m - 4
        });
        let sat = self.saturation.map(|_| {
            m += 4;
            m - 4
        });
        Inputs {
            umf,
            noise,
            ff,
            sat,
            m,
        }
    }

    /// Column `j` of the input map and of the output feedthrough for input `j`.
    fn input_column(&self, cl: &ClosedLoop, inp: Inputs, j: usize) -> (Vec<f64>, Vec<f64>) {
        let n = cl.n_x();
        if let (Some((o, p)), Some(noise)) = (inp.noise, cl.noise.as_ref()) {
            if j >= o && j < o + p {
                // No output sees the noise directly.
                return (
                    (0..n).map(|i| noise.b_v[(i, j - o)]).collect(),
                    vec![0.0; N_OUT_CL],
                );
            }
        }
        let (b, d, col) = match (inp.umf, inp.ff, inp.sat) {
            (Some(u), _, _) if j >= u && j < u + 4 => (&cl.b, &cl.d, 4 + j - u),
            (_, Some(f), _) if j >= f && j < f + 4 => (&cl.b_s, &cl.d_s, j - f),
            (_, _, Some(s)) if j >= s => (&cl.b_s, &cl.d_s, j - s),
            _ => (&cl.b, &cl.d, j),
        };
        (
            (0..n).map(|i| b[(i, col)]).collect(),
            (0..N_OUT_CL).map(|i| d[(i, col)]).collect(),
        )
    }

    fn discretise(&self, cl: &ClosedLoop) -> Result<Discrete, LinalgError> {
        let n = cl.n_x();
        let inp = self.inputs(cl);
        let m = inp.m;
        let cols: Vec<_> = (0..m).map(|j| self.input_column(cl, inp, j)).collect();
        let mut phi = vec![0.0; n * n];
        let mut g0 = vec![0.0; n * m];
        let mut g1 = vec![0.0; n * m];
        // The saturation columns get an exponential of their own, so that a limit the run
        // never reaches leaves every bit of the unsaturated run unchanged.
        let split = inp.sat.unwrap_or(m);
        for (range, first) in [(0..split, true), (split..m, false)] {
            if range.is_empty() {
                continue;
            }
            let r = range.len();
            let h = self.road.dt;
            let big = n + 2 * r;
            let mut blk = Mat::<f64>::zeros(big, big);
            for i in 0..n {
                for j in 0..n {
                    blk[(i, j)] = cl.a[(i, j)] * h;
                }
                for (jj, j) in range.clone().enumerate() {
                    blk[(i, n + jj)] = cols[j].0[i] * h;
                }
            }
            for jj in 0..r {
                blk[(n + jj, n + r + jj)] = 1.0;
            }
            let e = expm(blk.as_ref());
            for i in 0..n {
                if first {
                    for j in 0..n {
                        phi[i * n + j] = e[(i, j)];
                    }
                }
                for (jj, j) in range.clone().enumerate() {
                    let ga = e[(i, n + jj)]; // ∫₀ʰ e^{Aτ} dτ B
                    let gb = e[(i, n + r + jj)]; // ∫₀ʰ e^{Aτ} (h−τ)/h dτ B
                    g0[i * m + j] = ga - gb;
                    g1[i * m + j] = gb;
                }
            }
        }
        if !phi.iter().chain(&g0).chain(&g1).all(|v| v.is_finite()) {
            return Err(LinalgError::NotFinite);
        }
        let mut c = vec![0.0; N_OUT_CL * n];
        let mut d = vec![0.0; N_OUT_CL * m];
        for i in 0..N_OUT_CL {
            for j in 0..n {
                c[i * n + j] = cl.c[(i, j)];
            }
            for j in 0..m {
                d[i * m + j] = cols[j].1[i];
            }
        }
        Ok(Discrete {
            m,
            phi,
            g0,
            g1,
            c,
            d,
        })
    }

    fn initial_state(&self, cl: &ClosedLoop, u_ff0: [f64; 4]) -> Vec<f64> {
        let n = cl.n_x();
        match self.start {
            Start::Rest => vec![0.0; n],
            Start::Equilibrium => {
                let q0 = self.road.q[0];
                let bq = Mat::from_fn(n, 1, |i, _| {
                    (0..4)
                        .map(|j| cl.b[(i, j)] * q0[j] + cl.b_s[(i, j)] * u_ff0[j])
                        .sum::<f64>()
                });
                let x = cl.a.partial_piv_lu().solve(&bq);
                (0..n).map(|i| -x[(i, 0)]).collect()
            }
        }
    }

    /// The preview feedforward at every sample (empty without preview), from the road ahead,
    /// or from the filter's estimate of the front road (`cl.preview_estimate`).
    fn feedforward(&self, cl: &ClosedLoop, steps: usize) -> Result<Vec<[f64; 4]>, LinalgError> {
        let Some(ff) = &cl.preview else {
            return Ok(Vec::new());
        };
        let taps = ff.taps(self.road.dt)?;
        if let Some(rows) = &cl.preview_estimate {
            let q = self.estimated_road(cl, rows, steps, taps.horizon())?;
            return Ok((0..steps).map(|k| taps.at(&q, k)).collect());
        }
        let need = steps + taps.horizon();
        let mut q = self.road.q.clone();
        q.extend_from_slice(&self.beyond);
        if q.len() < need {
            return Err(LinalgError::RoadTooShort(need - q.len()));
        }
        Ok((0..steps).map(|k| taps.at(&q, k)).collect())
    }

    /// The road as an estimated preview knows it, in the layout of the road samples: the
    /// filter's front estimates (q̂₁, q̂₂) at every sample, and for the rear their delay line,
    /// q̂(t − τ) interpolated linearly between samples (before the start, the first estimate).
    /// The estimate does not depend on the feedforward (the filter runs on its design plant
    /// and is fed the applied command: docs/model.md §11g), so a run of the same loop, noise
    /// and road without it gives exactly the estimate of the run with it.
    fn estimated_road(
        &self,
        cl: &ClosedLoop,
        rows: &Mat<f64>,
        steps: usize,
        horizon: usize,
    ) -> Result<Vec<[f64; 4]>, LinalgError> {
        // The UMF residual and a plant other than the filter's would make the estimate depend
        // on the feedforward (the evaluator refuses both).
        if self.umf.is_some() {
            return Err(LinalgError::EstimateSeesCommand(
                "no UMF harmonics in the time domain",
            ));
        }
        if cl.noise.as_ref().is_none_or(|v| v.fixed_block.is_none()) {
            return Err(LinalgError::EstimateSeesCommand(
                "the filter's own design plant in the loop",
            ));
        }
        let n = cl.n_x();
        // The loop with the estimates as its first two outputs, without the feedforward.
        let probe = ClosedLoop {
            c: Mat::from_fn(N_OUT_CL, n, |i, j| if i < 2 { rows[(i, j)] } else { 0.0 }),
            d: Mat::zeros(N_OUT_CL, cl.d.ncols()),
            d_s: Mat::zeros(N_OUT_CL, cl.d_s.ncols()),
            preview: None,
            preview_estimate: None,
            ..cl.clone()
        };
        let mut front: Vec<[f64; 2]> = Vec::with_capacity(steps + 1);
        // The saturation excess enters the estimate not at all on the design plant: the run
        // without it gives the same estimate.
        let plain = TimeDomain {
            saturation: None,
            ..self.clone()
        };
        plain.run(&probe, |y| front.push([y[0], y[1]]))?;
        let last = *front.last().unwrap_or(&[0.0; 2]);
        front.push(last);
        let lag = cl.preview.as_ref().map_or(0.0, |f| f.road.tau) / self.road.dt;
        let at = |t: f64| -> [f64; 2] {
            if t <= 0.0 {
                return front[0];
            }
            let i = t.floor() as usize;
            let s = t - i as f64;
            let (a, b) = (front[i.min(steps)], front[(i + 1).min(steps)]);
            [a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1])]
        };
        // The kernel reads the rear columns up to its horizon beyond k; those samples lie at
        // most one step after k on the estimate (the hold between two samples of it).
        Ok((0..steps + horizon)
            .map(|k| {
                let f = front[k.min(steps)];
                let r = at(k as f64 - lag);
                [f[0], f[1], r[0], r[1]]
            })
            .collect())
    }

    /// RMS over the whole run of the 11 indices and the 4 forces.
    pub fn rms(&self, cl: &ClosedLoop) -> Result<Rms, LinalgError> {
        let mut ms = [0.0f64; N_OUT_CL];
        let count = self.run(cl, |y| {
            for j in 0..N_OUT_CL {
                ms[j] += y[j] * y[j];
            }
        })?;
        for v in ms.iter_mut() {
            *v /= count as f64;
        }
        let rms = Rms::from_mean_squares(&ms);
        if !rms.is_finite() {
            return Err(LinalgError::NotFinite);
        }
        Ok(rms)
    }

    /// The sampled outputs of the run.
    pub fn trajectory(&self, cl: &ClosedLoop) -> Result<Trajectory, LinalgError> {
        let mut y = Vec::with_capacity(self.road.q.len());
        self.run(cl, |v| y.push(*v))?;
        Ok(Trajectory {
            dt: self.road.dt,
            y,
        })
    }

    /// Steps the closed loop through the road, calling `sink` with the outputs at every
    /// sample; returns the number of samples.
    pub fn run(
        &self,
        cl: &ClosedLoop,
        sink: impl FnMut(&[f64; N_OUT_CL]),
    ) -> Result<usize, LinalgError> {
        match cl.n_x() {
            n if n <= 24 => self.run_padded::<24>(cl, sink),
            n if n <= 32 => self.run_padded::<32>(cl, sink),
            n if n <= 64 => self.run_padded::<64>(cl, sink),
            n => Err(LinalgError::TooManyStates(n)),
        }
    }

    /// [`Self::run`] with the state columns padded to `XP` (a multiple of the SIMD width).
    fn run_padded<const XP: usize>(
        &self,
        cl: &ClosedLoop,
        mut sink: impl FnMut(&[f64; N_OUT_CL]),
    ) -> Result<usize, LinalgError> {
        let dsc = self.discretise(cl)?;
        let n = cl.n_x();
        let m = dsc.m;
        let inp = self.inputs(cl);
        if m > MAX_INPUTS {
            return Err(LinalgError::TooManyStates(m));
        }
        // The sensor noise: white with intensity V, so its samples held over dt have
        // variance V/dt.
        let mut rng = ChaCha8Rng::seed_from_u64(self.noise_seed);
        rng.set_stream(1);
        let noise_sd: Vec<f64> = cl
            .noise
            .as_ref()
            .map(|v| v.v.iter().map(|vk| (vk / self.road.dt).sqrt()).collect())
            .unwrap_or_default();
        let mut sample_noise = |out: &mut [f64; MAX_INPUTS]| {
            if let Some((o, _)) = inp.noise {
                for (i, sd) in noise_sd.iter().enumerate() {
                    let z: f64 = StandardNormal.sample(&mut rng);
                    out[o + i] = sd * z;
                }
            }
        };
        let steps = self.road.q.len();
        let u_ff = self.feedforward(cl, steps)?;
        let ff_at = |k: usize| u_ff.get(k).copied().unwrap_or([0.0; 4]);
        let mut x = self.initial_state(cl, ff_at(0));
        let mut w = [0.0f64; MAX_INPUTS];
        let mut w_next = [0.0f64; MAX_INPUTS];
        // The state-dependent inputs at sample k: F_h from the air-gap integral, and the
        // saturation excess of the command −K x.
        let held = |x: &[f64], k: usize, out: &mut [f64; MAX_INPUTS]| {
            if let (Some((umf, v)), Some(o)) = (&self.umf, inp.umf) {
                let t = k as f64 * self.road.dt;
                let beta = umf.rotor_angle(*v, t);
                let field = umf.field(beta);
                for i in 0..4 {
                    let e = x[dof_ms(i)] - x[dof_t(i)];
                    out[o + i] = umf.residual(&field, e, beta);
                }
            }
            if let Some(o) = inp.ff {
                out[o..o + 4].copy_from_slice(&ff_at(k));
            }
            if let (Some(f_sat), Some(o)) = (self.saturation, inp.sat) {
                let ff = ff_at(k);
                for i in 0..4 {
                    let u: f64 = ff[i] - (0..n).map(|j| cl.k[(i, j)] * x[j]).sum::<f64>();
                    out[o + i] = u.clamp(-f_sat, f_sat) - u;
                }
            }
        };
        w[..4].copy_from_slice(&self.road.q[0]);
        held(&x, 0, &mut w);
        sample_noise(&mut w);
        // Column-major, padded copies so that each update is a sum of fixed-length axpys, which
        // the compiler vectorises (a row-wise dot product is a sequential FP reduction).
        let sc: Vec<[f64; XP]> = (0..n + 2 * m)
            .map(|j| {
                std::array::from_fn(|i| {
                    if i >= n {
                        0.0
                    } else if j < n {
                        dsc.phi[i * n + j]
                    } else if j < n + m {
                        dsc.g0[i * m + (j - n)]
                    } else {
                        dsc.g1[i * m + (j - n - m)]
                    }
                })
            })
            .collect();
        let oc: Vec<[f64; YP]> = (0..n + m)
            .map(|j| {
                std::array::from_fn(|i| {
                    if i >= N_OUT_CL {
                        0.0
                    } else if j < n {
                        dsc.c[i * n + j]
                    } else {
                        dsc.d[i * m + (j - n)]
                    }
                })
            })
            .collect();
        let mut yout = [0.0f64; N_OUT_CL];
        for k in 0..steps {
            let mut y = [0.0f64; YP];
            for (j, col) in oc.iter().enumerate() {
                let zj = if j < n { x[j] } else { w[j - n] };
                for i in 0..YP {
                    y[i] += col[i] * zj;
                }
            }
            yout.copy_from_slice(&y[..N_OUT_CL]);
            sink(&yout);
            if k + 1 == steps {
                break;
            }
            w_next[..4].copy_from_slice(&self.road.q[k + 1]);
            // F_h, the noise and s are held over the step (zero-order), see the module comment.
            w_next[4..m].copy_from_slice(&w[4..m]);
            // The feedforward is known ahead: first-order hold, like the road.
            if let Some(o) = inp.ff {
                w_next[o..o + 4].copy_from_slice(&ff_at(k + 1));
            }
            let mut xn = [0.0f64; XP];
            for (j, col) in sc.iter().enumerate() {
                let zj = if j < n {
                    x[j]
                } else if j < n + m {
                    w[j - n]
                } else {
                    w_next[j - n - m]
                };
                for i in 0..XP {
                    xn[i] += col[i] * zj;
                }
            }
            x.copy_from_slice(&xn[..n]);
            w = w_next;
            held(&x, k + 1, &mut w);
            sample_noise(&mut w);
        }
        if !x.iter().all(|v| v.is_finite()) {
            return Err(LinalgError::NotFinite);
        }
        Ok(steps)
    }
}

/// The largest input vector: road, UMF residual, up to 16 sensors' noise, preview
/// feedforward, saturation excess.
const MAX_INPUTS: usize = 32;
/// Padded length of the output columns (a multiple of the SIMD width).
const YP: usize = 16;
