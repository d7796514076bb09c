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
use crate::model::{dof_ms, dof_t, N_X};
use crate::road::RoadSamples;
use crate::umf::Umf;
use faer::linalg::solvers::Solve;
use faer::Mat;

/// How the run starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Start {
    /// Static equilibrium on the initial road heights, x(0) = −A_cl⁻¹ B q(0).
    Equilibrium,
    /// At rest, x(0) = 0.
    Rest,
}

/// A time-domain scenario: sampled road, start, and optionally the UMF harmonics.
#[derive(Debug, Clone)]
pub struct TimeDomain {
    pub road: RoadSamples,
    pub start: Start,
    /// The motor model and the vehicle speed (m/s) for the harmonic UMF residual.
    pub umf: Option<(Umf, f64)>,
}

/// Exact FOH discretisation of one closed loop.
struct Discrete {
    m: usize,
    phi: Vec<f64>, // row-major N_X × N_X
    g0: Vec<f64>,  // row-major N_X × m
    g1: Vec<f64>,
    c: Vec<f64>, // row-major N_OUT_CL × N_X
    d: Vec<f64>, // row-major N_OUT_CL × m
}

/// Sampled outputs of a run (for plots): y[k][j] for the 11 indices then 4 forces.
#[derive(Debug, Clone)]
pub struct Trajectory {
    pub dt: f64,
    pub y: Vec<[f64; N_OUT_CL]>,
}

impl TimeDomain {
    fn inputs(&self) -> usize {
        if self.umf.is_some() {
            8
        } else {
            4
        }
    }

    fn discretise(&self, cl: &ClosedLoop) -> Result<Discrete, LinalgError> {
        let n = N_X;
        let m = self.inputs();
        let h = self.road.dt;
        let big = n + 2 * m;
        let mut blk = Mat::<f64>::zeros(big, big);
        for i in 0..n {
            for j in 0..n {
                blk[(i, j)] = cl.a[(i, j)] * h;
            }
            for j in 0..m {
                blk[(i, n + j)] = cl.b[(i, j)] * h;
            }
        }
        for j in 0..m {
            blk[(n + j, n + m + j)] = 1.0;
        }
        let e = expm(blk.as_ref());
        let mut phi = vec![0.0; n * n];
        let mut g0 = vec![0.0; n * m];
        let mut g1 = vec![0.0; n * m];
        for i in 0..n {
            for j in 0..n {
                phi[i * n + j] = e[(i, j)];
            }
            for j in 0..m {
                let ga = e[(i, n + j)]; // ∫₀ʰ e^{Aτ} dτ B
                let gb = e[(i, n + m + j)]; // ∫₀ʰ e^{Aτ} (h−τ)/h dτ B
                g0[i * m + j] = ga - gb;
                g1[i * m + j] = gb;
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
                d[i * m + j] = cl.d[(i, j)];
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

    fn initial_state(&self, cl: &ClosedLoop) -> [f64; N_X] {
        match self.start {
            Start::Rest => [0.0; N_X],
            Start::Equilibrium => {
                let q0 = self.road.q[0];
                let bq = Mat::from_fn(N_X, 1, |i, _| {
                    (0..4).map(|j| cl.b[(i, j)] * q0[j]).sum::<f64>()
                });
                let x = cl.a.partial_piv_lu().solve(&bq);
                std::array::from_fn(|i| -x[(i, 0)])
            }
        }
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

    /// Steps the closed loop through the road, calling `sink` with the outputs at every sample.
    fn run(
        &self,
        cl: &ClosedLoop,
        mut sink: impl FnMut(&[f64; N_OUT_CL]),
    ) -> Result<usize, LinalgError> {
        let dsc = self.discretise(cl)?;
        let n = N_X;
        let m = dsc.m;
        let mut x = self.initial_state(cl);
        let mut w = [0.0f64; 8];
        let mut w_next = [0.0f64; 8];
        let steps = self.road.q.len();
        let fh = |x: &[f64; N_X], k: usize, out: &mut [f64; 8]| {
            if let Some((umf, v)) = &self.umf {
                let t = k as f64 * self.road.dt;
                let beta = umf.rotor_angle(*v, t);
                let field = umf.field(beta);
                for i in 0..4 {
                    let e = x[dof_ms(i)] - x[dof_t(i)];
                    out[4 + i] = umf.residual(&field, e, beta);
                }
            }
        };
        w[..4].copy_from_slice(&self.road.q[0]);
        fh(&x, 0, &mut w);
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
            // F_h is held over the step (zero-order), see the module comment.
            w_next[4..].copy_from_slice(&w[4..]);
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
            x.copy_from_slice(&xn[..N_X]);
            w = w_next;
            fh(&x, k + 1, &mut w);
        }
        if !x.iter().all(|v| v.is_finite()) {
            return Err(LinalgError::NotFinite);
        }
        Ok(steps)
    }
}

/// Padded lengths of the state and output columns (multiples of the SIMD width).
const XP: usize = 24;
const YP: usize = 16;
