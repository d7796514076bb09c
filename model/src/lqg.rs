//! Output feedback from the sensors a car has (SPEC §11): a steady-state Kalman filter on a
//! configurable sensor set, the LQR gain acting on its estimate, and the exact stationary RMS of
//! that loop on the true road (coherence and rear delay, which the filter's own road model
//! ignores) with white sensor noise.
//!
//! The filter's design model augments the 22 states with four independent first-order road
//! tracks, q̇_i = −2π n₀₀ v q_i + b w_i, b = 2π n₀ √(G_d(n₀) v / 2); its gain comes from the
//! filter Riccati equation, solved as the checked CARE of the dual data
//! (A_fᵀ, C_mᵀ, B_w W B_wᵀ, V). This first version covers the ideal actuator (22 plant states).

use crate::closed_loop::{ClosedLoop, N_OUT_CL};
use crate::linalg::lyap::lyapunov;
use crate::linalg::schur::real_schur;
use crate::linalg::{to_colmajor, LinalgError};
use crate::model::{dof_ms, dof_t, Plant, N_DOF, N_U, N_W, N_X, N_Y};
use crate::riccati::{care, CareError};
use crate::road::RoadSpectrum;
use faer::Mat;
use std::f64::consts::PI;

/// What one sensor measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SensorKind {
    /// Body vertical acceleration at a corner, m/s².
    ZsAcc,
    /// Suspension stroke (a height sensor), m.
    Stroke,
    /// Wheel vertical acceleration, m/s².
    ZtAcc,
    /// Motor eccentricity (an air-gap sensor), m.
    E,
}

impl SensorKind {
    pub fn prefix(self) -> &'static str {
        match self {
            SensorKind::ZsAcc => "zs_acc",
            SensorKind::Stroke => "stroke",
            SensorKind::ZtAcc => "zt_acc",
            SensorKind::E => "e",
        }
    }
    /// SPEC §11.1's default noise density, unit/√Hz.
    pub fn default_noise(self) -> f64 {
        match self {
            SensorKind::ZsAcc => 1e-3,
            SensorKind::Stroke => 1e-5,
            SensorKind::ZtAcc => 1e-2,
            SensorKind::E => 1e-6,
        }
    }
}

/// One sensor: its kind and corner (0..4).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sensor {
    pub kind: SensorKind,
    pub corner: usize,
}

impl Sensor {
    /// `zs_acc_1` … `e_4`; the error lists the catalogue.
    pub fn parse(name: &str) -> Result<Self, String> {
        for kind in [
            SensorKind::ZsAcc,
            SensorKind::Stroke,
            SensorKind::ZtAcc,
            SensorKind::E,
        ] {
            if let Some(rest) = name
                .strip_prefix(kind.prefix())
                .and_then(|r| r.strip_prefix('_'))
            {
                if let Ok(i @ 1..=4) = rest.parse::<usize>() {
                    return Ok(Sensor {
                        kind,
                        corner: i - 1,
                    });
                }
            }
        }
        Err(format!(
            "unknown sensor `{name}` (the catalogue: zs_acc_1..4, stroke_1..4, zt_acc_1..4, e_1..4)"
        ))
    }
}

/// The sensor set and its noise.
#[derive(Debug, Clone, PartialEq)]
pub struct Sensing {
    pub sensors: Vec<Sensor>,
    /// One-sided noise density ρ of each sensor, unit/√Hz.
    pub noise: Vec<f64>,
    /// σ_p: white accelerations on the 11 velocity equations of the design model (0: none).
    pub process_noise: f64,
}

impl Sensing {
    /// SPEC §11.1's default: four body accelerometers and four height sensors.
    pub fn default_set() -> Self {
        Self::with_scale(
            &[
                "zs_acc_1", "zs_acc_2", "zs_acc_3", "zs_acc_4", "stroke_1", "stroke_2", "stroke_3",
                "stroke_4",
            ],
            1.0,
        )
        .expect("the catalogue's names")
    }

    /// The named sensors with `scale` × their default noise densities.
    pub fn with_scale(names: &[&str], scale: f64) -> Result<Self, String> {
        let sensors = names
            .iter()
            .map(|n| Sensor::parse(n))
            .collect::<Result<Vec<_>, _>>()?;
        let noise = sensors
            .iter()
            .map(|s| scale * s.kind.default_noise())
            .collect();
        Ok(Sensing {
            sensors,
            noise,
            process_noise: 0.0,
        })
    }
}

/// One measurement row: its coefficients on x (22), u (4) and the road heights q (4).
struct Row {
    x: [f64; N_X],
    u: [f64; N_U],
    q: [f64; 4],
}

fn row(plant: &Plant, s: Sensor) -> Row {
    let mut r = Row {
        x: [0.0; N_X],
        u: [0.0; N_U],
        q: [0.0; 4],
    };
    // An acceleration is a row of ẋ = A x + B_u u + B_ω ω (the velocity half).
    let acc = |dof: usize, w: f64, r: &mut Row| {
        let k = N_DOF + dof;
        for j in 0..N_X {
            r.x[j] += w * plant.a[(k, j)];
        }
        for j in 0..N_U {
            r.u[j] += w * plant.b_u[(k, j)];
        }
        for j in 0..4 {
            r.q[j] += w * plant.b_w[(k, j)];
        }
    };
    let i = s.corner;
    let arms = [1.0, plant.corners.roll_arm[i], plant.corners.pitch_arm[i]];
    match s.kind {
        SensorKind::ZsAcc => {
            for (dof, w) in arms.iter().enumerate() {
                acc(dof, *w, &mut r);
            }
        }
        SensorKind::ZtAcc => acc(dof_t(i), 1.0, &mut r),
        SensorKind::Stroke => {
            for (dof, w) in arms.iter().enumerate() {
                r.x[dof] += w;
            }
            r.x[dof_ms(i)] -= 1.0;
        }
        SensorKind::E => {
            r.x[dof_ms(i)] += 1.0;
            r.x[dof_t(i)] -= 1.0;
        }
    }
    r
}

/// Why a filter could not be designed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LqgError {
    #[error("the Kalman filter covers the ideal actuator so far: set actuator.bandwidth_hz = 0")]
    Bandwidth,
    #[error("the sensor list is empty, or its noise densities do not match it one for one")]
    Sensors,
    #[error("every sensor noise density must be finite and > 0 (the filter Riccati needs V > 0)")]
    Noise,
    #[error("the filter Riccati equation: {0}")]
    Care(#[from] CareError),
}

/// Number of design-model states: the plant's 22 and four road tracks.
pub const N_F: usize = N_X + 4;

/// The steady-state Kalman filter of one sensor set, speed and road.
#[derive(Debug, Clone)]
pub struct Filter {
    pub a_f: Mat<f64>,
    pub b_f: Mat<f64>,
    /// Measurements y_m = C_m x_f + D_m u + v; `c_x`, `d_q` split C_m on the plant's true state
    /// and road (the loop is driven by the true road, not the model's).
    pub c_m: Mat<f64>,
    pub d_m: Mat<f64>,
    pub c_x: Mat<f64>,
    pub d_q: Mat<f64>,
    /// L = P C_mᵀ V⁻¹ (26 × sensors).
    pub l: Mat<f64>,
    /// Noise intensities ρ²/2 of the sensors.
    pub v: Vec<f64>,
    /// The filter Riccati solution's relative residual.
    pub residual: f64,
}

impl Filter {
    /// Designs the filter on `plant` for the road `spectrum` (speed and roughness).
    pub fn design(
        plant: &Plant,
        spectrum: &RoadSpectrum,
        sensing: &Sensing,
    ) -> Result<Self, LqgError> {
        if plant.n_x() != N_X {
            return Err(LqgError::Bandwidth);
        }
        if sensing.sensors.is_empty() || sensing.noise.len() != sensing.sensors.len() {
            return Err(LqgError::Sensors);
        }
        if !sensing.noise.iter().all(|r| r.is_finite() && *r > 0.0) {
            return Err(LqgError::Noise);
        }
        let p = sensing.sensors.len();
        let rows: Vec<Row> = sensing.sensors.iter().map(|s| row(plant, *s)).collect();
        let alpha = 2.0 * PI * spectrum.n_00 * spectrum.v;
        let b = 2.0 * PI * spectrum.n_0 * (spectrum.g_d_n0 * spectrum.v / 2.0).sqrt();
        let a_f = Mat::from_fn(N_F, N_F, |i, j| match (i < N_X, j < N_X) {
            (true, true) => plant.a[(i, j)],
            (true, false) => plant.b_w[(i, j - N_X)],
            (false, false) if i == j => -alpha,
            _ => 0.0,
        });
        let b_f = Mat::from_fn(
            N_F,
            N_U,
            |i, j| if i < N_X { plant.b_u[(i, j)] } else { 0.0 },
        );
        let c_x = Mat::from_fn(p, N_X, |k, j| rows[k].x[j]);
        let d_q = Mat::from_fn(p, 4, |k, j| rows[k].q[j]);
        let c_m = Mat::from_fn(p, N_F, |k, j| {
            if j < N_X {
                rows[k].x[j]
            } else {
                rows[k].q[j - N_X]
            }
        });
        let d_m = Mat::from_fn(p, N_U, |k, j| rows[k].u[j]);
        let sp2 = sensing.process_noise * sensing.process_noise;
        let q_f = Mat::from_fn(N_F, N_F, |i, j| {
            if i != j {
                0.0
            } else if i >= N_X {
                b * b
            } else if i >= N_DOF {
                sp2
            } else {
                0.0
            }
        });
        let v: Vec<f64> = sensing.noise.iter().map(|r| 0.5 * r * r).collect();
        let vm = Mat::from_fn(p, p, |i, j| if i == j { v[i] } else { 0.0 });
        let at = a_f.transpose().to_owned();
        let ct = c_m.transpose().to_owned();
        let sol = care(at.as_ref(), ct.as_ref(), q_f.as_ref(), vm.as_ref(), None)?;
        Ok(Filter {
            a_f,
            b_f,
            c_m,
            d_m,
            c_x,
            d_q,
            l: sol.k.transpose().to_owned(),
            v,
            residual: sol.residual,
        })
    }

    /// The closed loop of the plant and this filter under u = −[K 0] x̂_f (48 states:
    /// x, then x̂_f), driven by the true road (and the UMF residual on the plant), with the 11
    /// indices and the 4 forces as outputs; and B_v, how the sensor noise enters it.
    pub fn closed_loop(&self, plant: &Plant, k: &Mat<f64>) -> (ClosedLoop, Mat<f64>) {
        let n = N_X + N_F;
        let p = self.v.len();
        let kbar = Mat::from_fn(N_U, N_F, |i, j| if j < N_X { k[(i, j)] } else { 0.0 });
        let buk = &plant.b_u * &kbar; // 22 × 26
        let lc = &self.l * &self.c_x; // 26 × 22
        let filt = &self.a_f - &self.l * &self.c_m - &self.b_f * &kbar; // 26 × 26
        let a = Mat::from_fn(n, n, |i, j| match (i < N_X, j < N_X) {
            (true, true) => plant.a[(i, j)],
            (true, false) => -buk[(i, j - N_X)],
            (false, true) => lc[(i - N_X, j)],
            (false, false) => filt[(i - N_X, j - N_X)],
        });
        let ldq = &self.l * &self.d_q; // 26 × 4
        let b = Mat::from_fn(n, N_W, |i, j| {
            if i < N_X {
                plant.b_w[(i, j)]
            } else if j < 4 {
                ldq[(i - N_X, j)]
            } else {
                0.0
            }
        });
        let duk = &plant.d_u * &kbar; // 11 × 26
        let c = Mat::from_fn(N_OUT_CL, n, |i, j| match (i < N_Y, j < N_X) {
            (true, true) => plant.c[(i, j)],
            (true, false) => -duk[(i, j - N_X)],
            (false, true) => 0.0,
            (false, false) => -kbar[(i - N_Y, j - N_X)],
        });
        let d = Mat::from_fn(
            N_OUT_CL,
            N_W,
            |i, j| if i < N_Y { plant.d_w[(i, j)] } else { 0.0 },
        );
        let b_v = Mat::from_fn(
            n,
            p,
            |i, j| if i < N_X { 0.0 } else { self.l[(i - N_X, j)] },
        );
        let cl = ClosedLoop {
            a,
            b,
            c,
            d,
            k: Mat::from_fn(
                N_U,
                n,
                |i, j| if j < N_X { 0.0 } else { kbar[(i, j - N_X)] },
            ),
            b_s: Mat::from_fn(n, N_U, |i, j| if i < N_X { plant.b_u[(i, j)] } else { 0.0 }),
            d_s: Mat::from_fn(N_OUT_CL, N_U, |i, j| {
                if i < N_Y {
                    plant.d_u[(i, j)]
                } else if i - N_Y == j {
                    1.0
                } else {
                    0.0
                }
            }),
        };
        (cl, b_v)
    }

    /// The noise part of every output's mean square: diag(C Σ Cᵀ) with
    /// A_cl Σ + Σ A_clᵀ + B_v V B_vᵀ = 0 (no output sees the noise directly: u is a strictly
    /// proper function of it).
    pub fn noise_mean_squares(
        &self,
        cl: &ClosedLoop,
        b_v: &Mat<f64>,
    ) -> Result<[f64; N_OUT_CL], LinalgError> {
        let n = cl.n_x();
        let at = cl.a.transpose().to_owned();
        let sch = real_schur(&to_colmajor(at.as_ref()), n)?;
        let bvb = Mat::from_fn(n, n, |i, j| {
            -(0..self.v.len())
                .map(|k| b_v[(i, k)] * self.v[k] * b_v[(j, k)])
                .sum::<f64>()
        });
        let sigma = lyapunov(&sch, bvb.as_ref())?;
        let cs = &cl.c * &sigma;
        let out: [f64; N_OUT_CL] =
            std::array::from_fn(|r| (0..n).map(|j| cs[(r, j)] * cl.c[(r, j)]).sum());
        if !out
            .iter()
            .all(|v| v.is_finite() && *v >= -1e-12 * v.abs().max(1.0))
        {
            return Err(LinalgError::NotFinite);
        }
        Ok(out.map(|v| v.max(0.0)))
    }
}
