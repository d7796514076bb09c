//! The 11-DOF HM-AS vehicle model (docs/model.md §3): matrices assembled from the parameters.
//!
//! Degrees of freedom q = [z_s φ θ z_t1..z_t4 z_ms1..z_ms4]; state x = [q, q̇] (22);
//! control u = [F_u1..F_u4]; disturbance ω = [q_1..q_4, F_h1..F_h4];
//! outputs y = [z̈_s e_1..e_4 F_d1..F_d4 φ̈ θ̈]. The equations are written once, as a mass,
//! stiffness and damping matrix plus force-input maps, and the state space follows from them.

use crate::config::{Config, ConfigError};
use crate::umf::Umf;
use faer::Mat;

pub const N_DOF: usize = 11;
pub const N_X: usize = 22;
pub const N_U: usize = 4;
pub const N_W: usize = 8;
pub const N_Y: usize = 11;

/// Names of the outputs (evaluation indices), in order.
pub const OUTPUT_NAMES: [&str; N_Y] = [
    "zs_acc",
    "e1",
    "e2",
    "e3",
    "e4",
    "fd1",
    "fd2",
    "fd3",
    "fd4",
    "roll_acc",
    "pitch_acc",
];
/// Units of the outputs.
pub const OUTPUT_UNITS: [&str; N_Y] = [
    "m/s²", "m", "m", "m", "m", "N", "N", "N", "N", "rad/s²", "rad/s²",
];
/// Human labels of the outputs (paper symbols).
pub const OUTPUT_LABELS: [&str; N_Y] = [
    "z̈_s", "e_1", "e_2", "e_3", "e_4", "F_d1", "F_d2", "F_d3", "F_d4", "φ̈", "θ̈",
];
/// Names of the states, in order.
pub const STATE_NAMES: [&str; N_X] = [
    "z_s", "phi", "theta", "z_t1", "z_t2", "z_t3", "z_t4", "z_ms1", "z_ms2", "z_ms3", "z_ms4",
    "dz_s", "dphi", "dtheta", "dz_t1", "dz_t2", "dz_t3", "dz_t4", "dz_ms1", "dz_ms2", "dz_ms3",
    "dz_ms4",
];
/// Names of the controls.
pub const CONTROL_NAMES: [&str; N_U] = ["F_u1", "F_u2", "F_u3", "F_u4"];
/// The actuator lag states of a plant with a bandwidth (SPEC §10.3).
pub const LAG_STATE_NAMES: [&str; N_U] = ["Fu1", "Fu2", "Fu3", "Fu4"];

/// The state names of a plant (or the columns of a gain) with `n` states: the vehicle's 22,
/// then the actuator lags' `Fu1..Fu4` when there are 26.
pub fn state_names_of(n: usize) -> Vec<&'static str> {
    let mut v = STATE_NAMES.to_vec();
    if n > N_X {
        v.extend(LAG_STATE_NAMES);
    }
    v
}
/// Names of the disturbance inputs ω (the columns of B_ω and D_ω): the road heights q_i under
/// the tyres, then the harmonic UMF residual force of each motor.
pub const DISTURBANCE_NAMES: [&str; N_W] = [
    "road_q1", "road_q2", "road_q3", "road_q4", "F_h1", "F_h2", "F_h3", "F_h4",
];

/// Index of the DOF of rotor+wheel i (0-based corner) and of stator i.
pub const fn dof_t(i: usize) -> usize {
    3 + i
}
pub const fn dof_ms(i: usize) -> usize {
    7 + i
}

/// Static air-spring quantities derived from the load distribution (Eq. 9).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AirSprings {
    /// Absolute static pressure of each corner, Pa.
    pub p: [f64; 4],
    /// Stiffness of each corner, N/m.
    pub k_a: [f64; 4],
}

impl AirSprings {
    pub fn from_config(cfg: &Config) -> Self {
        let v = &cfg.vehicle;
        let wb = v.l_f + v.l_r;
        let pf = v.m_s * v.g * v.l_r / (2.0 * wb * v.a_e) + v.p_a;
        let pr = v.m_s * v.g * v.l_f / (2.0 * wb * v.a_e) + v.p_a;
        let p = [pf, pf, pr, pr];
        let k_a = p.map(|pi| v.kappa * pi * v.a_e * v.a_e / v.v_0);
        AirSprings { p, k_a }
    }
}

/// Body-corner geometry: z_s,i = z_s + roll_arm[i] φ + pitch_arm[i] θ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Corners {
    pub roll_arm: [f64; 4],
    pub pitch_arm: [f64; 4],
}

impl Corners {
    pub fn from_config(cfg: &Config) -> Self {
        let v = &cfg.vehicle;
        let h = v.d / 2.0;
        Corners {
            roll_arm: [h, -h, h, -h],
            pitch_arm: [-v.l_f, -v.l_f, v.l_r, v.l_r],
        }
    }
}

/// The continuous-time plant ẋ = A x + B_u u + B_ω ω, y = C x + D_u u + D_ω ω (Eq. 29).
#[derive(Debug, Clone)]
pub struct Plant {
    pub a: Mat<f64>,
    pub b_u: Mat<f64>,
    pub b_w: Mat<f64>,
    pub c: Mat<f64>,
    pub d_u: Mat<f64>,
    pub d_w: Mat<f64>,
    pub air: AirSprings,
    pub corners: Corners,
    /// UMF negative stiffness used in A, N/m.
    pub k_e: f64,
    /// The applied actuator forces F_u = C_F x + D_F u: u itself for an ideal actuator
    /// (C_F = 0, D_F = I); the four lag states with a bandwidth (C_F = [0 I], D_F = 0).
    pub c_f: Mat<f64>,
    pub d_f: Mat<f64>,
    /// The actuator bandwidth f_a (Hz) of the lag states; 0 for an ideal actuator.
    pub bandwidth_hz: f64,
}

impl Plant {
    /// Assembles the model; k_e comes from the UMF quadrature of the configured motor.
    pub fn from_config(cfg: &Config) -> Result<Self, ConfigError> {
        let k_e = Umf::new(&cfg.motor).k_e();
        let plant = Self::with_k_e(cfg, k_e)?;
        Ok(match cfg.actuator.bandwidth_hz {
            f if f > 0.0 => plant.with_bandwidth(f),
            _ => plant,
        })
    }

    /// Number of states: 22, or 26 with an actuator bandwidth.
    pub fn n_x(&self) -> usize {
        self.a.nrows()
    }

    /// The plant with each actuator following its command through a first-order lag,
    /// Ḟ_u,i = 2π f_a (F_cmd,i − F_u,i) (SPEC §10.3): x_a = [x; F_u1..F_u4], u = F_cmd. The
    /// outputs see F_u through the former D_u columns and F_cmd not at all, so the output
    /// weighting has no cross term and R alone weighs the command.
    pub fn with_bandwidth(&self, f_a: f64) -> Plant {
        let n = self.n_x();
        let na = n + N_U;
        let wa = 2.0 * std::f64::consts::PI * f_a;
        let a = Mat::from_fn(na, na, |i, j| match (i < n, j < n) {
            (true, true) => self.a[(i, j)],
            (true, false) => self.b_u[(i, j - n)],
            (false, false) if i == j => -wa,
            _ => 0.0,
        });
        let b_u = Mat::from_fn(na, N_U, |i, j| if i >= n && i - n == j { wa } else { 0.0 });
        let b_w = Mat::from_fn(na, N_W, |i, j| if i < n { self.b_w[(i, j)] } else { 0.0 });
        let c = Mat::from_fn(N_Y, na, |i, j| {
            if j < n {
                self.c[(i, j)]
            } else {
                self.d_u[(i, j - n)]
            }
        });
        Plant {
            a,
            b_u,
            b_w,
            c,
            d_u: Mat::zeros(N_Y, N_U),
            d_w: self.d_w.clone(),
            air: self.air,
            corners: self.corners,
            k_e: self.k_e,
            c_f: Mat::from_fn(N_U, na, |i, j| if j >= n && j - n == i { 1.0 } else { 0.0 }),
            d_f: Mat::zeros(N_U, N_U),
            bandwidth_hz: f_a,
        }
    }

    /// The names of the states: the 22 of the vehicle, then `Fu1..Fu4` with a bandwidth.
    pub fn state_names(&self) -> Vec<&'static str> {
        state_names_of(self.n_x())
    }

    /// u = 0 on this plant.
    pub fn passive_gain(&self) -> Mat<f64> {
        Mat::zeros(N_U, self.n_x())
    }

    /// Assembles the model with an explicit UMF stiffness (k_e = 0 turns the UMF off).
    pub fn with_k_e(cfg: &Config, k_e: f64) -> Result<Self, ConfigError> {
        let v = &cfg.vehicle;
        if k_e >= v.k_bea {
            return Err(ConfigError(format!(
                "config field `vehicle.k_bea` = {}: must exceed the UMF stiffness k_e = {k_e:.6e} N/m \
                 of [motor], or the stator/rotor mode is unstable (net bearing stiffness k_bea − k_e ≤ 0); \
                 raise k_bea or weaken the motor field",
                v.k_bea
            )));
        }
        let air = AirSprings::from_config(cfg);
        let corners = Corners::from_config(cfg);
        let n = N_DOF;
        // Mass, stiffness and damping of the 11 DOF; force maps of u, q and F_h.
        let mut mass = [0.0; N_DOF];
        mass[0] = v.m_s;
        mass[1] = v.i_x;
        mass[2] = v.i_y;
        let mut kk = Mat::<f64>::zeros(n, n);
        let mut cc = Mat::<f64>::zeros(n, n);
        let mut fu = Mat::<f64>::zeros(n, N_U);
        let mut fw = Mat::<f64>::zeros(n, N_W);
        let k_net = v.k_bea - k_e;
        for i in 0..4 {
            let (t, ms) = (dof_t(i), dof_ms(i));
            mass[t] = v.m_t;
            mass[ms] = v.m_ms;
            // Suspension stroke f_d = J·q_body − z_ms with J = [1, roll_arm, pitch_arm].
            let mut j = [0.0; N_DOF];
            j[0] = 1.0;
            j[1] = corners.roll_arm[i];
            j[2] = corners.pitch_arm[i];
            j[ms] = -1.0;
            for r in 0..n {
                for c in 0..n {
                    kk[(r, c)] += air.k_a[i] * j[r] * j[c];
                    cc[(r, c)] += v.c_s * j[r] * j[c];
                }
            }
            // F_s = … − F_u: body gets +J F_u, stator −F_u (the transpose of the stroke map).
            for (r, jr) in j.iter().enumerate() {
                fu[(r, i)] = *jr;
            }
            // Bearing with the UMF negative stiffness in parallel, between stator and rotor.
            kk[(ms, ms)] += k_net;
            kk[(t, t)] += k_net;
            kk[(ms, t)] -= k_net;
            kk[(t, ms)] -= k_net;
            // Tyre.
            kk[(t, t)] += v.k_t;
            fw[(t, i)] = v.k_t;
            // Harmonic UMF residual: + on the rotor, − on the stator.
            fw[(t, 4 + i)] = 1.0;
            fw[(ms, 4 + i)] = -1.0;
        }
        let mut a = Mat::<f64>::zeros(N_X, N_X);
        let mut b_u = Mat::<f64>::zeros(N_X, N_U);
        let mut b_w = Mat::<f64>::zeros(N_X, N_W);
        for r in 0..n {
            a[(r, n + r)] = 1.0;
            for c in 0..n {
                a[(n + r, c)] = -kk[(r, c)] / mass[r];
                a[(n + r, n + c)] = -cc[(r, c)] / mass[r];
            }
            for c in 0..N_U {
                b_u[(n + r, c)] = fu[(r, c)] / mass[r];
            }
            for c in 0..N_W {
                b_w[(n + r, c)] = fw[(r, c)] / mass[r];
            }
        }
        // Outputs.
        let mut c = Mat::<f64>::zeros(N_Y, N_X);
        let mut d_u = Mat::<f64>::zeros(N_Y, N_U);
        let mut d_w = Mat::<f64>::zeros(N_Y, N_W);
        for (row, xrow) in [(0usize, n), (9, n + 1), (10, n + 2)] {
            for col in 0..N_X {
                c[(row, col)] = a[(xrow, col)];
            }
            for col in 0..N_U {
                d_u[(row, col)] = b_u[(xrow, col)];
            }
            for col in 0..N_W {
                d_w[(row, col)] = b_w[(xrow, col)];
            }
        }
        for i in 0..4 {
            c[(1 + i, dof_ms(i))] = 1.0;
            c[(1 + i, dof_t(i))] = -1.0;
            c[(5 + i, dof_t(i))] = v.k_t;
            d_w[(5 + i, i)] = -v.k_t;
        }
        Ok(Plant {
            a,
            b_u,
            b_w,
            c,
            d_u,
            d_w,
            air,
            corners,
            k_e,
            c_f: Mat::zeros(N_U, N_X),
            d_f: Mat::identity(N_U, N_U),
            bandwidth_hz: 0.0,
        })
    }

    /// Body-corner velocity map: ż_s,i = (row i) · x. Used by Skyhook.
    pub fn corner_velocity_rows(&self) -> Mat<f64> {
        let mut m = Mat::<f64>::zeros(4, self.n_x());
        for i in 0..4 {
            m[(i, N_DOF)] = 1.0;
            m[(i, N_DOF + 1)] = self.corners.roll_arm[i];
            m[(i, N_DOF + 2)] = self.corners.pitch_arm[i];
        }
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::eigenvalues;

    #[test]
    fn air_spring_numbers_of_spec() {
        let air = AirSprings::from_config(&Config::default());
        assert!((air.p[0] - 373_771.0).abs() < 1.0, "{}", air.p[0]);
        assert!((air.p[2] - 323_229.0).abs() < 1.0, "{}", air.p[2]);
        assert!((air.k_a[0] - 10_684.0).abs() < 1.0, "{}", air.k_a[0]);
        assert!((air.k_a[2] - 9_239.0).abs() < 1.0, "{}", air.k_a[2]);
        assert_eq!(air.p[0], air.p[1]);
        assert_eq!(air.k_a[2], air.k_a[3]);
    }

    #[test]
    fn matrices_have_the_structure_of_spec() {
        let cfg = Config::default();
        let p = Plant::from_config(&cfg).unwrap();
        // D_u nonzero only in the acceleration rows; D_ω only −k_t for the tyre loads.
        for r in 0..N_Y {
            let acc = r == 0 || r == 9 || r == 10;
            let any = (0..N_U).any(|c| p.d_u[(r, c)] != 0.0);
            assert_eq!(any, acc, "row {r}");
        }
        for i in 0..4 {
            assert_eq!(p.d_w[(5 + i, i)], -260_000.0);
        }
        // Positive F_u lifts the body corner: z̈_s responds with 1/m_s.
        assert!((p.d_u[(0, 0)] - 1.0 / 710.0).abs() < 1e-15);
        // Roll sign: F_u1 (front-left) makes φ̈ > 0 (positive roll lifts the left side).
        assert!(p.d_u[(9, 0)] > 0.0 && p.d_u[(9, 1)] < 0.0);
        // Pitch sign: rear force lifts the rear, θ̈ > 0.
        assert!(p.d_u[(10, 2)] > 0.0 && p.d_u[(10, 0)] < 0.0);
    }

    #[test]
    fn k_bea_below_k_e_is_rejected() {
        let cfg = Config::default();
        let e = Plant::with_k_e(&cfg, 6.0e6).unwrap_err().0;
        assert!(e.contains("vehicle.k_bea") && e.contains("unstable"), "{e}");
    }

    /// Independent check of the passive modes: the undamped natural frequencies of the
    /// body on its suspension, computed from closed forms with the corner springs in series
    /// with the tyre, and the full eigenvalues of A.
    #[test]
    fn passive_natural_frequencies() {
        let mut cfg = Config::default();
        cfg.vehicle.c_s = 0.0;
        let p = Plant::with_k_e(&cfg, 0.0).unwrap();
        let ev = eigenvalues(p.a.as_ref()).unwrap();
        let mut f: Vec<f64> = ev
            .iter()
            .filter(|z| z.1 > 0.0)
            .map(|z| z.1 / (2.0 * std::f64::consts::PI))
            .collect();
        f.sort_by(|a, b| a.partial_cmp(b).unwrap());
        assert_eq!(f.len(), 11, "{ev:?}");
        // Closed-form approximations (body modes on the series springs k_a·k_t/(k_a+k_t),
        // unsprung on tyre + air spring, stator/rotor on the bearing with both masses).
        let v = &cfg.vehicle;
        let ka = AirSprings::from_config(&cfg).k_a;
        let ser = |k: f64| k * v.k_t / (k + v.k_t);
        let (kf, kr) = (ser(ka[0]), ser(ka[2]));
        let k_heave = 2.0 * (kf + kr);
        let k_roll = (v.d / 2.0).powi(2) * 2.0 * (kf + kr);
        let k_pitch = 2.0 * (kf * v.l_f.powi(2) + kr * v.l_r.powi(2));
        let k_cross = 2.0 * (kr * v.l_r - kf * v.l_f);
        // Heave/pitch are coupled: 2×2 eigenproblem.
        let (a11, a22, a12) = (
            k_heave / v.m_s,
            k_pitch / v.i_y,
            k_cross / (v.m_s * v.i_y).sqrt(),
        );
        let tr = a11 + a22;
        let det = a11 * a22 - a12 * a12;
        let disc = (tr * tr / 4.0 - det).sqrt();
        let w = |x: f64| x.sqrt() / (2.0 * std::f64::consts::PI);
        let pitch = w(tr / 2.0 - disc);
        let heave = w(tr / 2.0 + disc);
        let roll = w(k_roll / v.i_x);
        // Corner unsprung pair (stator on the air spring, rotor on the tyre, bearing between),
        // body held fixed: a 2×2 generalised eigenproblem in closed form.
        let (k11, k22, k12) = (ka[0] + v.k_bea, v.k_bea + v.k_t, -v.k_bea);
        let (b11, b22, b12) = (k11 / v.m_ms, k22 / v.m_t, k12 / (v.m_ms * v.m_t).sqrt());
        let (tr2, det2) = (b11 + b22, b11 * b22 - b12 * b12);
        let disc2 = (tr2 * tr2 / 4.0 - det2).sqrt();
        let hop_f = w(tr2 / 2.0 - disc2);
        let stator = w(tr2 / 2.0 + disc2);
        // Body modes: pitch 0.91, heave 1.17, roll 1.31 Hz (docs/model.md §13).
        for (got, want, tol) in [(f[0], pitch, 0.01), (f[1], heave, 0.01), (f[2], roll, 0.01)] {
            assert!((got - want).abs() < tol * want, "{got} vs {want}");
        }
        assert!(
            (f[0] - 0.91).abs() < 0.01 && (f[1] - 1.17).abs() < 0.01 && (f[2] - 1.31).abs() < 0.01
        );
        // Wheel hop ≈ 10.2 Hz, four of them; stator/rotor ≈ 89 Hz, four of them.
        for fi in &f[3..7] {
            assert!((fi - hop_f).abs() < 0.01 * hop_f, "{fi} vs {hop_f}");
        }
        for fi in &f[7..11] {
            assert!((fi - stator).abs() < 0.01 * stator, "{fi} vs {stator}");
        }
        assert!((stator - 89.0).abs() < 1.5, "{stator}");
    }
}
