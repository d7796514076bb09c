//! Controllers (docs/model.md §8). Every controller is a full-state feedback u = −K x (K is 4×22), so
//! one closed-loop evaluator serves passive, Skyhook and every LQR alike.

use crate::config::{N_OUT, N_WEIGHTS};
use crate::linalg::fma::product_tn;
use crate::model::{Plant, N_U};
use crate::riccati::{care_with, CareError, CareOptions, CareSolution};
use faer::Mat;

/// The 15 LQR weights: q_1..q_11 on the outputs y, then r_1..r_4 on the controls.
pub type Weights = [f64; N_WEIGHTS];

/// A realistic optimum for tests and profiling: the default GA's seed-1 result of session 2
/// (H ≈ 9.694, several weights on the box bounds, z̈_s at its 1.2 cap).
pub const REFERENCE_DESIGN: Weights = [
    1.784616795655157,
    983276521973671.4,
    991603006234688.4,
    475883417998053.06,
    473132557035911.8,
    1.0,
    1.0,
    1.0,
    1.0005271668489235,
    1.6120188191666818,
    54318877.873701535,
    74.16893086624219,
    74.52156842255583,
    22.361858577219877,
    22.244315348334343,
];

/// The controllers compared in the paper's tables.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ControllerKind {
    Passive,
    Skyhook,
    LqrBryson,
    /// The Bryson gain acting on the Kalman filter's estimate (`[sensing]`).
    LqgBryson,
    LqrWeights,
    /// The given weights' gain acting on the estimate.
    LqgWeights,
    /// The Bryson LQR with its road-preview feedforward (`[control] preview`).
    PreviewBryson,
    /// The given weights' LQR with its road-preview feedforward.
    PreviewWeights,
    /// The Bryson gain on the filter's estimate with its preview feedforward (an LQG config:
    /// with wheelbase preview driven by the filter's road estimate, docs/model.md §11g).
    LqgPreviewBryson,
    /// The given weights' gain on the estimate with its preview feedforward.
    LqgPreviewWeights,
    /// [`Self::LqgPreviewBryson`] with its feedforward fed the true road: the ideal preview of
    /// the same design, against which the estimate's cost is measured.
    IdealPreviewBryson,
    /// [`Self::LqgPreviewWeights`] with its feedforward fed the true road.
    IdealPreviewWeights,
}

impl ControllerKind {
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::Passive => "passive",
            ControllerKind::Skyhook => "skyhook",
            ControllerKind::LqrBryson => "lqr_bryson",
            ControllerKind::LqgBryson => "lqg_bryson",
            ControllerKind::LqrWeights => "lqr_weights",
            ControllerKind::LqgWeights => "lqg_weights",
            ControllerKind::PreviewBryson => "preview_bryson",
            ControllerKind::PreviewWeights => "preview_weights",
            ControllerKind::LqgPreviewBryson => "lqg_preview_bryson",
            ControllerKind::LqgPreviewWeights => "lqg_preview_weights",
            ControllerKind::IdealPreviewBryson => "lqg_ideal_preview_bryson",
            ControllerKind::IdealPreviewWeights => "lqg_ideal_preview_weights",
        }
    }
    pub fn title(self) -> &'static str {
        match self {
            ControllerKind::Passive => "Passive",
            ControllerKind::Skyhook => "Skyhook",
            ControllerKind::LqrBryson => "LQR without GA",
            ControllerKind::LqgBryson => "LQG without GA",
            ControllerKind::LqrWeights => "LQR (weights)",
            ControllerKind::LqgWeights => "LQG (weights)",
            ControllerKind::PreviewBryson => "LQR+preview without GA",
            ControllerKind::PreviewWeights => "LQR+preview (weights)",
            ControllerKind::LqgPreviewBryson => "LQG+preview without GA",
            ControllerKind::LqgPreviewWeights => "LQG+preview (weights)",
            ControllerKind::IdealPreviewBryson => "LQG+ideal preview without GA",
            ControllerKind::IdealPreviewWeights => "LQG+ideal preview (weights)",
        }
    }

    /// Whether the column adds the road-preview feedforward to its gain.
    pub fn previews(self) -> bool {
        matches!(
            self,
            ControllerKind::PreviewBryson
                | ControllerKind::PreviewWeights
                | ControllerKind::LqgPreviewBryson
                | ControllerKind::LqgPreviewWeights
                | ControllerKind::IdealPreviewBryson
                | ControllerKind::IdealPreviewWeights
        )
    }

    /// What the gain acts on.
    pub fn law(self) -> crate::config::ControlLaw {
        match self {
            ControllerKind::LqgBryson
            | ControllerKind::LqgWeights
            | ControllerKind::LqgPreviewBryson
            | ControllerKind::LqgPreviewWeights
            | ControllerKind::IdealPreviewBryson
            | ControllerKind::IdealPreviewWeights => crate::config::ControlLaw::Lqg,
            _ => crate::config::ControlLaw::Lqr,
        }
    }

    /// Whether this column's gain comes from the given weights (its title is the caller's).
    pub fn from_weights(self) -> bool {
        matches!(
            self,
            ControllerKind::LqrWeights
                | ControllerKind::LqgWeights
                | ControllerKind::PreviewWeights
                | ControllerKind::LqgPreviewWeights
                | ControllerKind::IdealPreviewWeights
        )
    }
}

/// Skyhook (Eq. 36): F_u,i = −c_sky ż_s,i with ż_s,i the body-corner velocity.
pub fn skyhook_gain(plant: &Plant, c_sky: f64) -> Mat<f64> {
    plant.corner_velocity_rows() * c_sky
}

/// The LQR data of output weighting (Eq. 31–33), with the weight-independent products cached.
#[derive(Debug, Clone)]
pub struct LqrDesign {
    a: Mat<f64>,
    b: Mat<f64>,
    c: Mat<f64>,
    d: Mat<f64>,
}

impl LqrDesign {
    pub fn new(plant: &Plant) -> Self {
        LqrDesign {
            a: plant.a.clone(),
            b: plant.b_u.clone(),
            c: plant.c.clone(),
            d: plant.d_u.clone(),
        }
    }

    /// Q_c = Cᵀ Q C, R_c = D_uᵀ Q D_u + R, N_c = Cᵀ Q D_u for Q = diag(q), R = diag(r) (the
    /// weights' `q` and `r` parts).
    pub fn weighting(&self, w: &Weights) -> (Mat<f64>, Mat<f64>, Mat<f64>) {
        let p = &w[..N_OUT];
        let s = &w[N_OUT..];
        let qc_half = Mat::from_fn(N_OUT, self.c.ncols(), |i, j| self.c[(i, j)] * p[i]); // Q C
        let qd = Mat::from_fn(N_OUT, N_U, |i, j| self.d[(i, j)] * p[i]); // Q D
        let qc = product_tn(self.c.as_ref(), qc_half.as_ref());
        let mut rc = product_tn(self.d.as_ref(), qd.as_ref());
        for (i, si) in s.iter().enumerate() {
            rc[(i, i)] += si;
        }
        let nc = product_tn(self.c.as_ref(), qd.as_ref());
        (qc, rc, nc)
    }

    /// K = lqr(A, B_u, Q_c, R_c, N_c), checked.
    pub fn solve(&self, w: &Weights) -> Result<CareSolution, CareError> {
        self.solve_with(w, CareOptions::default())
    }

    pub fn solve_with(&self, w: &Weights, opt: CareOptions) -> Result<CareSolution, CareError> {
        let (q, r, n) = self.weighting(w);
        care_with(
            self.a.as_ref(),
            self.b.as_ref(),
            q.as_ref(),
            r.as_ref(),
            Some(n.as_ref()),
            opt,
        )
    }
}

/// Bryson's rule (docs/model.md §8): q_j = 1/y_ref,j², r_i = 1/u_ref², scaled so the smallest weight is 1.
pub fn bryson_weights(y_ref: &[f64; N_OUT], u_ref: f64) -> Weights {
    let mut w = [0.0; N_WEIGHTS];
    for j in 0..N_OUT {
        w[j] = 1.0 / (y_ref[j] * y_ref[j]);
    }
    for i in 0..N_U {
        w[N_OUT + i] = 1.0 / (u_ref * u_ref);
    }
    let min = w.iter().copied().fold(f64::INFINITY, f64::min);
    w.map(|x| x / min)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    #[test]
    fn bryson_scaling_and_common_factor() {
        let y = [
            1.0, 1e-4, 1e-4, 1e-4, 1e-4, 900.0, 900.0, 900.0, 900.0, 1.7, 0.75,
        ];
        let w = bryson_weights(&y, 1000.0);
        let min = w.iter().copied().fold(f64::INFINITY, f64::min);
        assert_eq!(min, 1.0);
        // A common factor of the weights leaves K unchanged.
        let plant = Plant::from_config(&Config::default()).unwrap();
        let d = LqrDesign::new(&plant);
        let k1 = d.solve(&w).unwrap().k;
        let k2 = d.solve(&w.map(|x| x * 1e3)).unwrap().k;
        let rel = (&k1 - &k2).norm_l2() / k1.norm_l2();
        assert!(rel < 1e-8, "{rel}");
    }

    #[test]
    fn skyhook_gain_is_corner_velocity() {
        let cfg = Config::default();
        let plant = Plant::from_config(&cfg).unwrap();
        let k = skyhook_gain(&plant, 2000.0);
        // Corner 1 (front-left): ż_s + (d/2) φ̇ − l_f θ̇.
        assert_eq!(k[(0, 11)], 2000.0);
        assert!((k[(0, 12)] - 2000.0 * 0.775).abs() < 1e-12);
        assert!((k[(0, 13)] + 2000.0 * 0.795).abs() < 1e-12);
        assert_eq!(k[(0, 0)], 0.0);
    }
}
