//! The closed loop of the plant under full-state feedback u = −K x, with the 11 evaluation
//! indices and the 4 actuator forces as outputs:
//!
//!   ẋ = (A − B_u K) x + B_ω ω,   [y; u] = [C − D_u K; −K] x + [D_ω; 0] ω.

use crate::linalg::fma::product;
use crate::linalg::schur::{eigenvalues_only, real_schur, RealSchur};
use crate::linalg::{to_colmajor, LinalgError};
use crate::model::{Plant, N_U, N_W, N_Y};
use crate::preview::Feedforward;
use faer::Mat;
use std::sync::Arc;

/// Outputs of the closed loop: 11 indices then 4 forces.
pub const N_OUT_CL: usize = N_Y + N_U;

/// RMS of the 11 indices and of the 4 actuator forces.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rms {
    pub y: [f64; N_Y],
    pub u: [f64; N_U],
}

impl Rms {
    pub fn from_mean_squares(ms: &[f64; N_OUT_CL]) -> Self {
        Rms {
            y: std::array::from_fn(|j| ms[j].sqrt()),
            u: std::array::from_fn(|i| ms[N_Y + i].sqrt()),
        }
    }
    pub fn is_finite(&self) -> bool {
        self.y.iter().chain(&self.u).all(|v| v.is_finite())
    }
}

/// A loop's eigenvalues, (re, im).
pub type Poles = Vec<(f64, f64)>;

#[derive(Debug, Clone)]
pub struct ClosedLoop {
    pub a: Mat<f64>,
    /// Input map of ω = [q_1..q_4, F_h1..F_h4].
    pub b: Mat<f64>,
    pub c: Mat<f64>,
    pub d: Mat<f64>,
    pub k: Mat<f64>,
    /// How a change s of the applied command (saturation's clip(F_cmd) − F_cmd) enters the
    /// state (B_u) and the outputs (D_u for the indices; D_F for the forces).
    pub b_s: Mat<f64>,
    pub d_s: Mat<f64>,
    /// The sensor noise of an output-feedback (LQG) loop; `None` under full-state feedback.
    pub noise: Option<Arc<Noise>>,
    /// The road-preview feedforward u_ff (docs/model.md §13), added to −K x and entering like
    /// the saturation excess (through `b_s`, `d_s`); `None` without preview.
    pub preview: Option<Arc<Feedforward>>,
    /// With output feedback and wheelbase preview: the rows (2 × n) of the loop state that are
    /// the filter's estimates of the left and right front road heights. The feedforward is then
    /// driven by these estimates (the front road now, and their delay line for the rear)
    /// instead of the true road; `None`: driven by the true road (a measured preview).
    pub preview_estimate: Option<Arc<Mat<f64>>>,
}

/// How white sensor noise enters a loop, and the loop's structure when it has one.
#[derive(Debug, Clone)]
pub struct Noise {
    /// B_v (n × sensors).
    pub b_v: Mat<f64>,
    /// The noise intensities ρ²/2 (E[v(t) v(s)] = V δ(t − s)).
    pub v: Vec<f64>,
    /// When the loop is block upper-triangular [[A₁, A₁₂], [0, F]] with F fixed per run (the
    /// filter runs on the plant it was designed for): the size of A₁ and F's Schur form.
    pub fixed_block: Option<(usize, Arc<RealSchur>)>,
}

impl ClosedLoop {
    pub fn new(plant: &Plant, k: &Mat<f64>) -> Self {
        let n = plant.n_x();
        let a = &plant.a - product(plant.b_u.as_ref(), k.as_ref());
        let cy = &plant.c - product(plant.d_u.as_ref(), k.as_ref());
        let cf = &plant.c_f - product(plant.d_f.as_ref(), k.as_ref());
        let c = Mat::from_fn(N_OUT_CL, n, |i, j| {
            if i < N_Y {
                cy[(i, j)]
            } else {
                cf[(i - N_Y, j)]
            }
        });
        let d = Mat::from_fn(
            N_OUT_CL,
            N_W,
            |i, j| if i < N_Y { plant.d_w[(i, j)] } else { 0.0 },
        );
        let d_s = Mat::from_fn(N_OUT_CL, N_U, |i, j| {
            if i < N_Y {
                plant.d_u[(i, j)]
            } else {
                plant.d_f[(i - N_Y, j)]
            }
        });
        ClosedLoop {
            a,
            b: plant.b_w.clone(),
            c,
            d,
            k: k.clone(),
            b_s: plant.b_u.clone(),
            d_s,
            noise: None,
            preview: None,
            preview_estimate: None,
        }
    }

    /// The same loop with the preview feedforward `ff`.
    pub fn with_preview(mut self, ff: Option<Arc<Feedforward>>) -> Self {
        self.preview = ff;
        self
    }

    /// The same loop with its preview feedforward driven by the state rows `rows` (the
    /// filter's front road estimates, see [`Self::preview_estimate`]) instead of the true road.
    pub fn with_preview_estimate(mut self, rows: Option<Arc<Mat<f64>>>) -> Self {
        self.preview_estimate = rows;
        self
    }

    /// Number of states.
    pub fn n_x(&self) -> usize {
        self.a.nrows()
    }

    /// Eigenvalues of A − B_u K, `(re, im)`.
    pub fn poles(&self) -> Result<Vec<(f64, f64)>, LinalgError> {
        if self.noise.as_ref().is_some_and(|v| v.fixed_block.is_some()) {
            return Ok(self.schur()?.eigenvalues());
        }
        Ok(eigenvalues_only(&to_colmajor(self.a.as_ref()), self.n_x())?)
    }

    /// The real Schur form of A_cl: from the plant block's alone when the loop has a fixed
    /// block (see [`Noise::fixed_block`]).
    pub fn schur(&self) -> Result<RealSchur, LinalgError> {
        let n = self.n_x();
        if let Some((n1, f)) = self.noise.as_ref().and_then(|v| v.fixed_block.as_ref()) {
            let top = self.a.submatrix(0, 0, *n1, *n1).to_owned();
            let top = real_schur(&to_colmajor(top.as_ref()), *n1)?;
            let a12 = self.a.submatrix(0, *n1, *n1, n - n1).to_owned();
            return Ok(RealSchur::compose(&top, &to_colmajor(a12.as_ref()), f));
        }
        Ok(real_schur(&to_colmajor(self.a.as_ref()), n)?)
    }
}
