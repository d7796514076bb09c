//! Output feedback from the sensors a car has (SPEC §11): a steady-state Kalman filter on a
//! configurable sensor set, the LQR gain acting on its estimate, and the exact stationary RMS of
//! that loop on the true road (coherence and rear delay, which the filter's own road model
//! ignores) with white sensor noise.
//!
//! The filter's design model augments the 22 states with four independent first-order road
//! tracks, q̇_i = −2π n₀₀ v q_i + b w_i, b = 2π n₀ √(G_d(n₀) v / 2); its gain comes from the
//! filter Riccati equation, solved as the checked CARE of the dual data
//! (A_fᵀ, C_mᵀ, B_w W B_wᵀ, V). With an actuator bandwidth the design model carries the four
//! lag states too (30 states).

use crate::closed_loop::{ClosedLoop, Noise, N_OUT_CL};
use crate::comfort::{StateSpace, WEIGHTED};
use crate::linalg::dense::{mul, mul_nt, mul_tn, Cm};
use crate::linalg::lyap::{lyapunov, solve_quasi_triangular_sym};
use crate::linalg::schur::{real_schur, RealSchur};
use crate::linalg::{to_colmajor, LinalgError};
use crate::model::{dof_ms, dof_t, Plant, N_DOF, N_U, N_W};
use crate::riccati::{care_from, care_with, CareError, CareOptions};
use crate::road::RoadSpectrum;
use crate::stationary::Moments;
use faer::Mat;
use std::f64::consts::PI;
use std::sync::{Arc, OnceLock};

/// SPEC §11.1's default sensor set: four body accelerometers and four height sensors.
pub const DEFAULT_SENSORS: [&str; 8] = [
    "zs_acc_1", "zs_acc_2", "zs_acc_3", "zs_acc_4", "stroke_1", "stroke_2", "stroke_3", "stroke_4",
];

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

    /// `zs_acc_1` etc.
    pub fn name(&self) -> String {
        format!("{}_{}", self.kind.prefix(), self.corner + 1)
    }
    /// The unit of the measurement.
    pub fn unit(&self) -> &'static str {
        match self.kind {
            SensorKind::ZsAcc | SensorKind::ZtAcc => "m/s²",
            SensorKind::Stroke | SensorKind::E => "m",
        }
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
    /// σ_u, N·√s: fictitious white noise on the command in the filter's design (loop transfer
    /// recovery; 0: none).
    pub input_noise: f64,
}

impl Sensing {
    /// SPEC §11.1's default: four body accelerometers and four height sensors.
    pub fn default_set() -> Self {
        Self::from_config(&crate::config::SensingCfg::default())
    }

    /// The config's sensors and densities (validated there).
    pub fn from_config(cfg: &crate::config::SensingCfg) -> Self {
        let sensors: Vec<Sensor> = cfg
            .sensors
            .iter()
            .filter_map(|n| Sensor::parse(n).ok())
            .collect();
        let noise = sensors.iter().map(|s| cfg.density(s.kind)).collect();
        Sensing {
            sensors,
            noise,
            process_noise: cfg.process_noise,
            input_noise: cfg.input_noise,
        }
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
            input_noise: 0.0,
        })
    }
}

/// One measurement row: its coefficients on x (n), u (4) and the disturbances ω (the road
/// heights q, then the UMF residual F_h, which a wheel accelerometer sees directly).
#[derive(Debug, Clone, PartialEq)]
struct Row {
    x: Vec<f64>,
    u: [f64; N_U],
    q: [f64; N_W],
}

/// Every sensor of the catalogue, in its order: zs_acc_1..4, stroke_1..4, zt_acc_1..4, e_1..4.
pub fn catalogue() -> Vec<Sensor> {
    [
        SensorKind::ZsAcc,
        SensorKind::Stroke,
        SensorKind::ZtAcc,
        SensorKind::E,
    ]
    .into_iter()
    .flat_map(|kind| (0..4).map(move |corner| Sensor { kind, corner }))
    .collect()
}

/// The measurement rows of `sensors` on `plant` as a real sensor sees them:
/// y = C x + D_u u + D_q q, with the road heights q₁..q₄ (an accelerometer on the wheel feels
/// the tyre's force on the road; the filter treats that term as its road states' business).
pub fn sensor_rows(plant: &Plant, sensors: &[Sensor]) -> (Mat<f64>, Mat<f64>, Mat<f64>) {
    let rows: Vec<Row> = sensors.iter().map(|s| row(plant, *s)).collect();
    (
        Mat::from_fn(rows.len(), plant.n_x(), |r, j| rows[r].x[j]),
        Mat::from_fn(rows.len(), N_U, |r, j| rows[r].u[j]),
        Mat::from_fn(rows.len(), 4, |r, j| rows[r].q[j]),
    )
}

fn row(plant: &Plant, s: Sensor) -> Row {
    let n = plant.n_x();
    let mut r = Row {
        x: vec![0.0; n],
        u: [0.0; N_U],
        q: [0.0; N_W],
    };
    // An acceleration is a row of ẋ = A x + B_u u + B_ω ω (the velocity half).
    let acc = |dof: usize, w: f64, r: &mut Row| {
        let k = N_DOF + dof;
        for j in 0..n {
            r.x[j] += w * plant.a[(k, j)];
        }
        for j in 0..N_U {
            r.u[j] += w * plant.b_u[(k, j)];
        }
        for j in 0..N_W {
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
    #[error("the sensor list is empty, or its noise densities do not match it one for one")]
    Sensors,
    #[error("every sensor noise density must be finite and > 0 (the filter Riccati needs V > 0)")]
    Noise,
    #[error("the filter Riccati equation: {0} (very accurate sensors make it ill-conditioned in double precision: raise the noise densities)")]
    Care(#[from] CareError),
    #[error("the filter's error dynamics: {0}")]
    Schur(#[from] LinalgError),
}

/// The steady-state Kalman filter of one sensor set, speed and road.
#[derive(Debug, Clone)]
pub struct Filter {
    /// The design model x_f = [x; q₁..q₄] (n + 4 states; n is the design plant's 22 or 26).
    pub a_f: Mat<f64>,
    pub b_f: Mat<f64>,
    /// Measurements y_m = C_m x_f + D_m u + v.
    pub c_m: Mat<f64>,
    pub d_m: Mat<f64>,
    /// L = P C_mᵀ V⁻¹ ((n + 4) × sensors).
    pub l: Mat<f64>,
    /// P, the stabilising solution of the filter Riccati equation (the error covariance of
    /// the design model).
    pub p: Mat<f64>,
    /// Noise intensities ρ²/2 of the sensors.
    pub v: Vec<f64>,
    /// The filter Riccati solution's relative residual and route.
    pub residual: f64,
    pub route: &'static str,
    /// The sensors, in the order of y_m.
    pub sensors: Vec<Sensor>,
    rows: Vec<Row>,
    /// F = A_f − L C_m, the estimation error's dynamics on the design plant, and its real Schur
    /// form (shared by every loop on that plant).
    pub f: Mat<f64>,
    f_schur: Arc<RealSchur>,
    /// Its eigenvalues' largest real part (< 0).
    pub slowest: f64,
}

impl Filter {
    /// Designs the filter on `plant` for the road `spectrum` (speed and roughness).
    pub fn design(
        plant: &Plant,
        spectrum: &RoadSpectrum,
        sensing: &Sensing,
    ) -> Result<Self, LqgError> {
        if sensing.sensors.is_empty() || sensing.noise.len() != sensing.sensors.len() {
            return Err(LqgError::Sensors);
        }
        if !sensing.noise.iter().all(|r| r.is_finite() && *r > 0.0) {
            return Err(LqgError::Noise);
        }
        let n = plant.n_x();
        let nf = n + 4;
        let p = sensing.sensors.len();
        let rows: Vec<Row> = sensing.sensors.iter().map(|s| row(plant, *s)).collect();
        let alpha = 2.0 * PI * spectrum.n_00 * spectrum.v;
        let b = 2.0 * PI * spectrum.n_0 * (spectrum.g_d_n0 * spectrum.v / 2.0).sqrt();
        let a_f = Mat::from_fn(nf, nf, |i, j| match (i < n, j < n) {
            (true, true) => plant.a[(i, j)],
            (true, false) => plant.b_w[(i, j - n)],
            (false, false) if i == j => -alpha,
            _ => 0.0,
        });
        let b_f = Mat::from_fn(nf, N_U, |i, j| if i < n { plant.b_u[(i, j)] } else { 0.0 });
        let c_m = Mat::from_fn(p, nf, |k, j| {
            if j < n {
                rows[k].x[j]
            } else {
                rows[k].q[j - n]
            }
        });
        let d_m = Mat::from_fn(p, N_U, |k, j| rows[k].u[j]);
        let sp2 = sensing.process_noise * sensing.process_noise;
        let mut q_f = Mat::from_fn(nf, nf, |i, j| {
            if i != j {
                0.0
            } else if i >= n {
                b * b
            } else if (N_DOF..2 * N_DOF).contains(&i) {
                sp2
            } else {
                0.0
            }
        });
        let v: Vec<f64> = sensing.noise.iter().map(|r| 0.5 * r * r).collect();
        // Loop transfer recovery (SPEC §15): fictitious noise σ_u² I₄ on the command reaches
        // the states through B_f and the accelerometers through D_m, so the design uses
        // Q_f + σ_u² B_f B_fᵀ, R_f = V + σ_u² D_m D_mᵀ and the cross term S_f = σ_u² B_f D_mᵀ.
        let su2 = sensing.input_noise * sensing.input_noise;
        let (r_extra, s_f) = if su2 > 0.0 {
            q_f = &q_f + (&b_f * b_f.transpose()) * su2;
            (
                Some((&d_m * d_m.transpose()) * su2),
                Some((&b_f * d_m.transpose()) * su2),
            )
        } else {
            (None, None)
        };
        let at = a_f.transpose().to_owned();
        let ct = c_m.transpose().to_owned();
        let opt = CareOptions {
            kleinman_fallback: true,
            max_newton: 30,
            ..CareOptions::default()
        };
        let sol = filter_riccati(
            at.as_ref(),
            ct.as_ref(),
            q_f.as_ref(),
            &v,
            r_extra.as_ref(),
            s_f.as_ref(),
            opt,
        )?;
        let l = sol.k.transpose().to_owned();
        let f = &a_f - &l * &c_m;
        let f_schur = real_schur(&to_colmajor(f.as_ref()), nf).map_err(LinalgError::from)?;
        let slowest = f_schur
            .eigenvalues()
            .iter()
            .map(|e| e.0)
            .fold(f64::NEG_INFINITY, f64::max);
        if !(slowest < 0.0) {
            return Err(LqgError::Care(CareError::Unstable(slowest)));
        }
        Ok(Filter {
            a_f,
            b_f,
            c_m,
            d_m,
            l,
            p: sol.x,
            v,
            residual: sol.residual,
            route: sol.route.name(),
            sensors: sensing.sensors.clone(),
            rows,
            f,
            f_schur: Arc::new(f_schur),
            slowest,
        })
    }

    /// The measurement rows of `plant` for this filter's sensors: y = C_x x + D_m u (+ the
    /// road and UMF terms, which are disturbances): the plant that a margin at the sensors or
    /// a sampled loop closes with the controller.
    pub fn sensed(&self, plant: &Plant) -> (Mat<f64>, Mat<f64>) {
        let rows: Vec<Row> = self.sensors.iter().map(|s| row(plant, *s)).collect();
        let n = plant.n_x();
        (
            Mat::from_fn(rows.len(), n, |r, j| rows[r].x[j]),
            Mat::from_fn(rows.len(), N_U, |r, j| rows[r].u[j]),
        )
    }

    /// Number of design-model states.
    pub fn n_f(&self) -> usize {
        self.a_f.nrows()
    }

    /// K̄ = [K 0]: the gain on the design model's state (no feedback of the road estimate).
    fn kbar(&self, k: &Mat<f64>) -> Mat<f64> {
        let n = k.ncols();
        Mat::from_fn(N_U, self.n_f(), |i, j| if j < n { k[(i, j)] } else { 0.0 })
    }

    /// Whether `plant`, whose measurement rows are `rows`, is the plant the filter was designed
    /// on (then the loop is block triangular: the estimation error does not depend on the plant
    /// state).
    fn designed_on(&self, plant: &Plant, rows: &[Row]) -> bool {
        let n = plant.n_x();
        n + 4 == self.n_f()
            && (0..n).all(|i| {
                (0..n).all(|j| plant.a[(i, j)] == self.a_f[(i, j)])
                    && (0..4).all(|j| plant.b_w[(i, j)] == self.a_f[(i, n + j)])
                    && (0..N_U).all(|j| plant.b_u[(i, j)] == self.b_f[(i, j)])
            })
            && rows == self.rows.as_slice()
    }

    /// The closed loop of `plant` (the design plant or a condition's) and this filter under
    /// u = −[K 0] x̂_f, driven by the true road (and the UMF residual on the plant) and the
    /// sensor noise, with the 11 indices and the 4 forces as outputs.
    ///
    /// State z = (x, ε) with ε = x̂_f − [x; 0]: on the design plant
    ///   ẋ = (A − BK) x − B K̄ ε + B_ω ω,   ε̇ = F ε + (L D_q − E B_ω) ω + L v,
    /// with F = A_f − L C_m fixed per run, so the loop is block upper-triangular and its Schur
    /// form needs only the plant block's (the separation principle). On another plant the
    /// ε equation also has an x term, and the loop is general.
    pub fn closed_loop(&self, plant: &Plant, k: &Mat<f64>) -> ClosedLoop {
        let n = plant.n_x();
        let nf = self.n_f();
        let nz = n + nf;
        let p = self.v.len();
        // The plant under u = −K x: A − B K, the outputs' C − D K, D and the saturation's rows.
        let full = ClosedLoop::new(plant, k);
        let rows: Vec<Row> = self.sensors.iter().map(|s| row(plant, *s)).collect();
        let matched = self.designed_on(plant, &rows);
        // True measurement rows of this plant; their disturbance part is the road (which the
        // filter models) and the UMF residual (which it does not).
        let cx = Mat::from_fn(p, n, |r, j| rows[r].x[j]);
        let dq = Mat::from_fn(p, N_W, |r, j| rows[r].q[j]);
        let dm = Mat::from_fn(p, N_U, |r, j| rows[r].u[j]);
        let kbar = self.kbar(k);
        let bkbar = &plant.b_u * &kbar; // n × nf
                                        // E m: a plant-sized matrix in the design model's rows.
        let e_of =
            |m: &Mat<f64>| Mat::from_fn(nf, m.ncols(), |i, j| if i < n { m[(i, j)] } else { 0.0 });
        // ε̇'s blocks (general form; on the design plant the x block vanishes and the ε block
        // is F, exactly so in exact arithmetic, and set so here).
        let (ex, ee) = if matched {
            (Mat::zeros(nf, n), self.f.clone())
        } else {
            let g = &self.f - &self.b_f * &kbar + &self.l * (&self.d_m - &dm) * &kbar;
            let ge = g.submatrix(0, 0, nf, n).to_owned();
            (&self.l * &cx + ge - e_of(&full.a), g + e_of(&bkbar))
        };
        let a = Mat::from_fn(nz, nz, |i, j| match (i < n, j < n) {
            (true, true) => full.a[(i, j)],
            (true, false) => -bkbar[(i, j - n)],
            (false, true) => ex[(i - n, j)],
            (false, false) => ee[(i - n, j - n)],
        });
        let eb = &self.l * &dq - e_of(&plant.b_w); // nf × N_W
        let b = Mat::from_fn(nz, N_W, |i, j| {
            if i < n {
                plant.b_w[(i, j)]
            } else {
                eb[(i - n, j)]
            }
        });
        // The outputs see the estimate through u = −K̄ x̂_f: their u column times −K̄ on ε.
        let ds_kbar = &full.d_s * &kbar;
        let c = Mat::from_fn(N_OUT_CL, nz, |i, j| {
            if j < n {
                full.c[(i, j)]
            } else {
                -ds_kbar[(i, j - n)]
            }
        });
        // Saturation's excess s = clip(u) − u: the estimator is fed the applied force (as an
        // ECU that knows its limit does, against windup), so on the design plant s does not
        // enter the estimation error at all.
        let es = &self.b_f - &self.l * &self.d_m + &self.l * &dm - e_of(&plant.b_u); // nf × 4
        let b_s = Mat::from_fn(nz, N_U, |i, j| {
            if i < n {
                plant.b_u[(i, j)]
            } else if matched {
                0.0
            } else {
                es[(i - n, j)]
            }
        });
        let b_v = Mat::from_fn(nz, p, |i, j| if i < n { 0.0 } else { self.l[(i - n, j)] });
        ClosedLoop {
            a,
            b,
            c,
            d: full.d,
            k: Mat::from_fn(
                N_U,
                nz,
                |i, j| if j < n { k[(i, j)] } else { kbar[(i, j - n)] },
            ),
            b_s,
            d_s: full.d_s,
            noise: Some(Arc::new(Noise {
                b_v,
                v: self.v.clone(),
                fixed_block: matched.then(|| (n, Arc::clone(&self.f_schur))),
            })),
            preview: None,
            preview_estimate: None,
        }
    }

    /// The filter's own states that estimate the left and right front road heights, q̂₁ and
    /// q̂₂ (the road states follow the car's): what an ECU's estimated preview reads.
    pub fn front_road_states(&self) -> [usize; 2] {
        let n = self.n_f() - 4;
        [n, n + 1]
    }

    /// The rows (2 × (n + n_f)) of the state of [`Self::closed_loop`] on `plant` that are the
    /// filter's estimates of the left and right front road heights, q̂₁ and q̂₂: the state is
    /// (x, ε) with ε = x̂_f − [x; 0], so the road part of ε is the road estimate itself.
    pub fn front_road_rows(&self, plant: &Plant) -> Mat<f64> {
        let n = plant.n_x();
        let nz = n + self.n_f();
        Mat::from_fn(2, nz, |i, j| if j == 2 * n + i { 1.0 } else { 0.0 })
    }

    /// The controller for an ECU sampling every `dt`: the estimator
    /// x̂̇ = F x̂ + (B_f − L D_m) u + L y_m discretised exactly with both the command u and the
    /// measurements held over the step (zero-order hold, as the actuator holds the command),
    /// then u[k] = −K̄ x̂[k]:
    /// A_d = e^{F dt} − Γ_u K̄, B_d = Γ_y, C_d = −K̄, D_d = 0. Why not the hold of the
    /// continuous A_k: with body accelerometers A_k contains L D_m K̄ (the sensors see the force
    /// directly), which puts its poles far in the right half-plane (about +1.8e4 rad/s for the
    /// default design); the loop cancels them in continuous time, a 1 kHz hold of A_k does not.
    /// F is stable and its hold is accurate.
    pub fn controller_zoh(&self, k: &Mat<f64>, dt: f64) -> Result<Controller, LinalgError> {
        Ok(self.ecu(k, dt, None)?.discrete())
    }

    /// The sampled controller as an ECU runs it (SPEC §17, §18): the estimator's hold
    /// x̂[k+1] = Φ x̂[k] + Γ_u u_applied[k] + Γ_y y[k] and the command u[k+1] = −K̄ x̂[k+1],
    /// clipped to ±`saturation` when the actuator saturates (the estimator is then fed the
    /// applied force, as in continuous time). [`crate::ecu::EcuController::discrete`] folds the
    /// unsaturated law into A_d = Φ − Γ_u K̄.
    pub fn ecu(
        &self,
        k: &Mat<f64>,
        dt: f64,
        saturation: Option<f64>,
    ) -> Result<crate::ecu::EcuController, LinalgError> {
        // A sample time beyond a few seconds is no ECU's, and F dt must not overflow the
        // exponential's scaling.
        if !(dt.is_finite() && dt > 0.0 && dt <= 10.0) {
            return Err(LinalgError::NotFinite);
        }
        let nf = self.n_f();
        let p = self.v.len();
        let kbar = self.kbar(k);
        let bu = &self.b_f - &self.l * &self.d_m;
        // [Φ | Γ_u | Γ_y]: the hold of the estimator with both the command and the
        // measurements as held inputs.
        let b = Mat::from_fn(nf, N_U + p, |i, j| {
            if j < N_U {
                bu[(i, j)]
            } else {
                self.l[(i, j - N_U)]
            }
        });
        let (phi, gamma) = crate::margins::zoh(&self.f, &b, dt);
        let hold = Mat::from_fn(nf, nf + N_U + p, |i, j| {
            if j < nf {
                phi[(i, j)]
            } else {
                gamma[(i, j - nf)]
            }
        });
        // `new` refuses non-finite entries.
        crate::ecu::EcuController::new(hold, -&kbar, p, dt, saturation)
    }

    /// The controller as a state-space system from the measurements y_m to the commanded
    /// forces: x̂̇ = A_k x̂ + B_k y_m, u = C_k x̂ + D_k y_m, with A_k = A_f − L C_m −
    /// (B_f − L D_m) K̄, B_k = L, C_k = −K̄, D_k = 0.
    pub fn controller(&self, k: &Mat<f64>) -> Controller {
        let kbar = self.kbar(k);
        let a = &self.f - (&self.b_f - &self.l * &self.d_m) * &kbar;
        Controller {
            a,
            b: self.l.clone(),
            c: -&kbar,
            d: Mat::zeros(N_U, self.v.len()),
            dt: 0.0,
        }
    }
}

/// The filter Riccati equation as the dual CARE (Aᵀ, Cᵀ, Q, V). When the direct routes fail
/// (accurate sensors: a slow error pole beside very fast ones), a continuation in the noise:
/// the solution at V·4^j for the smallest j that solves directly, then Kleinman's iteration
/// from each solution at half the noise of the one before, down to V. Each start stabilises
/// (any filter gain stabilising A − LC does, whatever V it was designed for), and each is close
/// to the next solution, so each Newton run is short and well conditioned. If a step fails,
/// the direct route's error is reported.
fn filter_riccati(
    at: faer::MatRef<'_, f64>,
    ct: faer::MatRef<'_, f64>,
    q: faer::MatRef<'_, f64>,
    v: &[f64],
    r_extra: Option<&Mat<f64>>,
    s_f: Option<&Mat<f64>>,
    opt: CareOptions,
) -> Result<crate::riccati::CareSolution, CareError> {
    // R(s) = s V + σ_u² D_m D_mᵀ: the continuation scales the sensor noise only.
    let vm = |s: f64| {
        Mat::from_fn(v.len(), v.len(), |i, j| {
            let d = if i == j { s * v[i] } else { 0.0 };
            d + r_extra.map_or(0.0, |r| r[(i, j)])
        })
    };
    let n = s_f.map(|m| m.as_ref());
    let direct = care_with(at, ct, q, vm(1.0).as_ref(), n, opt);
    let Err(e) = direct else {
        return direct;
    };
    let Some((mut scale, mut sol)) = (1..=16).find_map(|j| {
        let s = 4f64.powi(j);
        care_with(at, ct, q, vm(s).as_ref(), n, opt)
            .ok()
            .map(|x| (s, x))
    }) else {
        return Err(e);
    };
    while scale > 1.0 {
        scale = (scale / 2.0).max(1.0);
        sol = match care_from(at, ct, q, vm(scale).as_ref(), n, sol.k.as_ref(), opt) {
            Ok(s) => s,
            Err(_) => return Err(e),
        };
    }
    Ok(sol)
}

/// A linear controller x̂̇ = A x̂ + B y, u = C x̂ + D y (continuous), or
/// x̂[k+1] = A x̂[k] + B y[k], u[k] = C x̂[k] + D y[k] (discrete, `dt` > 0).
#[derive(Debug, Clone)]
pub struct Controller {
    pub a: Mat<f64>,
    pub b: Mat<f64>,
    pub c: Mat<f64>,
    pub d: Mat<f64>,
    /// The sample time; 0 for the continuous controller.
    pub dt: f64,
}

/// The stationary covariance Σ of a loop's state due to its sensor noise alone:
/// A_cl Σ + Σ A_clᵀ + B_v V B_vᵀ = 0; `None` for a loop without noise. `sch` is A_cl's Schur form.
/// The evaluators use [`noise_moments`]; this dense route is its independent check (tests).
pub fn noise_covariance(cl: &ClosedLoop, sch: &RealSchur) -> Result<Option<Mat<f64>>, LinalgError> {
    let Some(noise) = cl.noise.as_ref() else {
        return Ok(None);
    };
    let n = cl.n_x();
    let q = Mat::from_fn(n, n, |i, j| {
        -(0..noise.v.len())
            .map(|k| noise.b_v[(i, k)] * noise.v[k] * noise.b_v[(j, k)])
            .sum::<f64>()
    });
    let sigma = lyapunov(&sch.transposed(), q.as_ref())?;
    if !sigma.col_iter().all(|c| c.iter().all(|v| v.is_finite())) {
        return Err(LinalgError::NotFinite);
    }
    Ok(Some(sigma))
}

/// c Σ cᵀ of every output row of `c` (no output sees the noise directly: u is a strictly
/// proper function of it).
pub fn output_mean_squares(c: &Mat<f64>, sigma: &Mat<f64>) -> Vec<f64> {
    let cs = c * sigma;
    (0..c.nrows())
        .map(|r| {
            (0..c.ncols())
                .map(|j| cs[(r, j)] * c[(r, j)])
                .sum::<f64>()
                .max(0.0)
        })
        .collect()
}

/// The sensor noise's part of a loop's plain and ISO-weighted mean squares (`None` without
/// noise). The weighted ones come from one Lyapunov equation of the loop cascaded into the
/// three weighting filters, in the order (filters, loop) so that the cascade is block
/// upper-triangular and its Schur form is composed from the loop's.
pub fn noise_moments(cl: &ClosedLoop, sch: &RealSchur) -> Result<Option<Moments>, LinalgError> {
    let Some(noise) = cl.noise.as_ref() else {
        return Ok(None);
    };
    let n = cl.n_x();
    let filters = iso_filters();
    let nw: usize = filters.iter().map(|f| f.n).sum();
    // A₁₂ = B_W C_sel (nw × n), column-major.
    let mut a12 = vec![0.0; nw * n];
    let mut off = 0;
    for (f, (out, _)) in filters.iter().zip(WEIGHTED) {
        for i in 0..f.n {
            for j in 0..n {
                a12[off + i + j * nw] = f.b[i] * cl.c[(out, j)];
            }
        }
        off += f.n;
    }
    let RealSchur { t, z, .. } = RealSchur::compose(iso_schur(), &a12, sch).transposed();
    let m = nw + n;
    let p = noise.v.len();
    // A Σ + Σ Aᵀ = −B̃ V B̃ᵀ with B̃ = [0; B_v]. In the coordinates of the Schur form of Aᵀ
    // (Σ = Z Y Zᵀ): Tᵀ Y + Y T = −(Zᵀ B̃) V (Zᵀ B̃)ᵀ, a rank-p right-hand side, and every
    // output's c Σ cᵀ = (c Z) Y (c Z)ᵀ, so Σ itself is never formed.
    // Zᵀ B̃ = (rows nw.. of Z)ᵀ B_v, then −(Zᵀ B̃) V (Zᵀ B̃)ᵀ.
    let z_loop = Cm::from_fn(n, m, |r, i| z[(nw + r) + i * m]);
    let b_v = Cm::from_ref(noise.b_v.as_ref());
    let zb = mul_tn(&z_loop, &b_v); // m × p
    let zbv = Cm::from_fn(m, p, |i, k| -zb[(i, k)] * noise.v[k]);
    let mut y = mul_nt(&zbv, &zb).v;
    solve_quasi_triangular_sym(&t, m, &mut y)?;
    // c Σ cᵀ = (c Z) Y (c Z)ᵀ for the 15 outputs and the 3 weighted rows over (filters, loop),
    // as two products of an 18 × m block (the tiled kernels of `linalg::dense`).
    let rows = N_OUT_CL + WEIGHTED.len();
    let mut c_rows = Cm::zeros(rows, m);
    for o in 0..N_OUT_CL {
        for r in 0..n {
            c_rows[(o, nw + r)] = cl.c[(o, r)];
        }
    }
    let mut off = 0;
    for (w, (f, (out, _))) in filters.iter().zip(WEIGHTED).enumerate() {
        for (i, ci) in f.c.iter().enumerate() {
            c_rows[(N_OUT_CL + w, off + i)] = *ci;
        }
        for r in 0..n {
            c_rows[(N_OUT_CL + w, nw + r)] = f.d * cl.c[(out, r)];
        }
        off += f.n;
    }
    let zm = Cm { r: m, c: m, v: z };
    let ym = Cm { r: m, c: m, v: y };
    let cz = mul(&c_rows, &zm);
    let czy = mul(&cz, &ym);
    let quad = |i: usize| {
        (0..m)
            .map(|j| czy[(i, j)] * cz[(i, j)])
            .sum::<f64>()
            .max(0.0)
    };
    let plain: [f64; N_OUT_CL] = std::array::from_fn(quad);
    let mut weighted = [0.0; N_OUT_CL];
    for (w, (out, _)) in WEIGHTED.iter().enumerate() {
        weighted[*out] = quad(N_OUT_CL + w);
    }
    if !plain.iter().chain(&weighted).all(|v| v.is_finite()) {
        return Err(LinalgError::NotFinite);
    }
    Ok(Some((plain, weighted)))
}

/// The three weighting filters of [`WEIGHTED`], in its order.
fn iso_filters() -> &'static [StateSpace; 3] {
    static F: OnceLock<[StateSpace; 3]> = OnceLock::new();
    F.get_or_init(|| WEIGHTED.map(|(_, w)| w.state_space()))
}

/// The Schur form of the block-diagonal A of the three filters (fixed: computed once).
fn iso_schur() -> &'static RealSchur {
    static S: OnceLock<RealSchur> = OnceLock::new();
    S.get_or_init(|| {
        let f = iso_filters();
        let nw: usize = f.iter().map(|f| f.n).sum();
        let mut a = vec![0.0; nw * nw];
        let mut off = 0;
        for fl in f {
            for i in 0..fl.n {
                for j in 0..fl.n {
                    a[(off + i) + (off + j) * nw] = fl.a[i * fl.n + j];
                }
            }
            off += fl.n;
        }
        real_schur(&a, nw).expect("the ISO weightings are stable fixed filters")
    })
}
