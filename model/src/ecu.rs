//! The loop that an ECU runs (SPEC §17, §18): the sampled controller's step and the vehicle
//! held over each tick, with the timing of the car. Both are kept as plain row-major arrays
//! stepped by row-wise dot products accumulated from 0 in column order, so that the C that
//! `hmas export --format c` and `--format fmu` generate does the same floating-point operations
//! in the same order and gives the same bits (Rust never contracts a product and a sum into an
//! FMA; the C is compiled with `-ffp-contract=off`).
//!
//! Timing, with T the tick: the command u_k is held on [kT, (k+1)T); the measurement taken at
//! kT sees it, y_k = C_m x(kT) + D_m u_k + D_q q_k; the step after the sample advances the
//! estimate and writes u_{k+1}, the command of the next tick. The road is held over each tick.
//!
//! With road preview ([`EcuPreview`]) the step also reads the road heights ahead of the front
//! axle measured at kT and adds a feedforward over a ring buffer of them; the estimator is fed
//! the applied command, so the feedforward leaves the feedback loop (its stability and margins)
//! as it is.

use faer::Mat;

use crate::linalg::LinalgError;
use crate::lqg::{sensor_rows, Controller, Sensor};
use crate::model::{Plant, N_U, N_Y, OUTPUT_NAMES, OUTPUT_UNITS};
use crate::preview::Feedforward;

/// Row-major copy of a matrix.
fn rows_of(m: &Mat<f64>) -> Vec<f64> {
    (0..m.nrows())
        .flat_map(|i| (0..m.ncols()).map(move |j| m[(i, j)]))
        .collect()
}

/// `out[i] = Σ_j a[i][j] v[j]`, each sum from 0 in column order (the C does the same).
fn mat_vec(a: &[f64], v: &[f64], out: &mut [f64]) {
    let w = v.len();
    for (i, o) in out.iter_mut().enumerate() {
        let row = &a[i * w..(i + 1) * w];
        let mut acc = 0.0;
        for j in 0..w {
            acc += row[j] * v[j];
        }
        *o = acc;
    }
}

/// The sampled output-feedback controller: x̂[k+1] = Φ x̂[k] + Γ_u u[k] + Γ_y y[k],
/// u[k+1] = sat(C_d x̂[k+1]) with C_d = −K̄ (no direct term: u is known before y is sampled).
#[derive(Debug, Clone, PartialEq)]
pub struct EcuController {
    /// [Φ | Γ_u | Γ_y], n × (n + 4 + p), row-major.
    pub hold: Vec<f64>,
    /// C_d = −K̄, 4 × n, row-major.
    pub gain: Vec<f64>,
    /// Estimator states and measurements.
    pub n: usize,
    pub p: usize,
    /// The tick T, s.
    pub dt: f64,
    /// With `[actuator] saturate`: the command is clipped to ±f_sat (N) and the estimator is fed
    /// the clipped command.
    pub saturation: Option<f64>,
    /// The road-preview feedforward (`[control] preview`); `None` without preview.
    pub preview: Option<EcuPreview>,
}

/// The names of the road-preview inputs: the heights of the left and the right track
/// `ahead` s before the front axle (wheels 1 and 3 run on the left track, 2 and 4 on the
/// right). The rear wheels' road is the front wheels' τ earlier, which the ring buffer holds:
/// a measurement of it would be redundant, or would disagree with the one the design assumes.
pub const ROAD_AHEAD_NAMES: [&str; 2] = ["road_ahead_1", "road_ahead_2"];

/// The road-preview feedforward as an ECU runs it: an FIR over the last `taps.len()`
/// measurements r_j = (q_left, q_right)(jT + t_p) of the road ahead of the front axle,
///
///   u_ff[k+1] = Σ_a taps[a] r_{k−a},
///
/// the command of the next tick. It is the design's kernel ([`crate::preview::Taps`] at the
/// tick T) evaluated at (k+1)T, when the command is applied, with each road sample the kernel
/// reads taken from the measurements: the front samples and the rear ones (the front delayed
/// by τ) interpolated linearly between the two measurements around them (τ/T and t_p/T are
/// rarely whole), and the few samples beyond the newest measurement (the kernel at (k+1)T
/// reaches up to 2T past kT + t_p) the controller's road model's expectation
/// e^{−α s} r_k, as the design itself treats the road beyond its preview. All of that is
/// linear in the measurements, so it folds into one kernel at export: the ECU does 8 products
/// per measurement held and nothing else.
#[derive(Debug, Clone, PartialEq)]
pub struct EcuPreview {
    /// taps[a][force][track]: the weight of the measurement a ticks old (a = 0 the newest),
    /// track 0 `road_ahead_1` (left), 1 `road_ahead_2` (right), N/m.
    pub taps: Vec<[[f64; 2]; N_U]>,
    /// The rear-axle delay τ and the look-ahead t_p the kernel was designed for, s.
    pub tau: f64,
    pub ahead: f64,
    /// Where the road heights come from: measured inputs, or the estimator's road states.
    pub source: RoadSource,
}

/// Where the ring buffer's road heights come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RoadSource {
    /// Measured at kT, `preview_ahead_s` before the front axle: the step's inputs
    /// `road_ahead_1`, `road_ahead_2` (a camera, or the front axle's own road for wheelbase
    /// preview with full-state feedback).
    Measured,
    /// The estimator's own front road states, ξ[`states[0]`] = q̂₁ (left) and ξ[`states[1]`] =
    /// q̂₂ (right), read right after the step has advanced the estimate to (k+1)T: an LQG
    /// design's wheelbase preview (docs/model.md §11g). The step reads no road input. The
    /// estimator is fed the applied command, and on its design plant the command does not
    /// reach its road estimate, so the feedforward still leaves the loop as it is.
    Estimated { states: [usize; 2] },
}

impl EcuPreview {
    /// The feedforward `ff` at the tick `dt`, on the road heights ahead measured at each tick.
    pub fn new(ff: &Feedforward, dt: f64) -> Result<Self, LinalgError> {
        Self::folded(ff, dt, ff.road.ahead, RoadSource::Measured)
    }

    /// The feedforward `ff` (wheelbase preview, t_p = 0) at the tick `dt`, on the estimator's
    /// front road states `states` (q̂₁, q̂₂ in ξ). The step reads them from ξ_{k+1}, the
    /// estimate at (k+1)T: the newest road sample is then one tick after kT, where a measured
    /// one would be t_p after it, and the same folding holds with t_p replaced by T.
    pub fn estimated(ff: &Feedforward, dt: f64, states: [usize; 2]) -> Result<Self, LinalgError> {
        if ff.road.ahead != 0.0 {
            // A filter estimates the road under the wheels, not ahead of them.
            return Err(LinalgError::NotFinite);
        }
        Self::folded(ff, dt, dt, RoadSource::Estimated { states })
    }

    /// The kernel folded onto the ring, with the newest road sample `newest` s after kT.
    fn folded(
        ff: &Feedforward,
        dt: f64,
        newest: f64,
        source: RoadSource,
    ) -> Result<Self, LinalgError> {
        if !(dt.is_finite() && dt > 0.0 && dt <= 10.0) {
            return Err(LinalgError::NotFinite);
        }
        let taps = ff.taps(dt)?;
        let road = ff.road;
        // Ticks from the newest sample (at kT + t_p measured, (k+1)T estimated) to the
        // kernel's sample i of the command applied at (k+1)T, for the front (at (k+1+i)T) and
        // the rear (τ earlier).
        let ahead = newest / dt;
        let front = |i: usize| (1 + i) as f64 - ahead;
        let rear = |i: usize| (1 + i) as f64 - ahead - road.tau / dt;
        let mut g: Vec<[[f64; 2]; N_U]> = Vec::new();
        let mut add = |x: f64, t: &[[f64; 2]; N_U]| {
            // (age, weight) of the measurements that make the sample x ticks after the newest.
            let parts: [(usize, f64); 2] = if x > 0.0 {
                [(0, (-road.alpha * x * dt).exp()), (0, 0.0)]
            } else {
                let a = (-x).floor();
                let phi = -x - a;
                [(a as usize, 1.0 - phi), (a as usize + 1, phi)]
            };
            for (age, w) in parts {
                if w == 0.0 {
                    continue;
                }
                if g.len() <= age {
                    g.resize(age + 1, [[0.0; 2]; N_U]);
                }
                for f in 0..N_U {
                    for l in 0..2 {
                        g[age][f][l] += w * t[f][l];
                    }
                }
            }
        };
        for (i, t) in taps.front.iter().enumerate() {
            add(front(i), t);
        }
        for (i, t) in taps.rear.iter().enumerate() {
            add(rear(i), t);
        }
        if g.is_empty() || !g.iter().flatten().flatten().all(|v| v.is_finite()) {
            return Err(LinalgError::NotFinite);
        }
        Ok(EcuPreview {
            taps: g,
            tau: road.tau,
            ahead: road.ahead,
            source,
        })
    }

    /// The ring buffer's length: the measurements the feedforward reads.
    pub fn len(&self) -> usize {
        self.taps.len()
    }

    /// Never: a feedforward reads at least the newest measurement.
    pub fn is_empty(&self) -> bool {
        self.taps.is_empty()
    }

    /// Puts the measurement `r` into the ring buffer `ring`, whose newest entry is then
    /// `ring[*head]` (the oldest is overwritten).
    pub fn push(ring: &mut [[f64; 2]], head: &mut usize, r: [f64; 2]) {
        *head = if *head == 0 {
            ring.len() - 1
        } else {
            *head - 1
        };
        ring[*head] = r;
    }

    /// u_ff from the ring buffer (`ring[head]` the newest): by force, the sum by age from the
    /// newest, left then right, from 0 (the C does the same). The four forces' sums run side
    /// by side over one pass of the ring: each is its own chain of additions in that order.
    pub fn feedforward(&self, ring: &[[f64; 2]], head: usize) -> [f64; N_U] {
        let len = ring.len();
        assert_eq!(len, self.len(), "the ring of this feedforward");
        let mut acc = [0.0; N_U];
        let mut m = head;
        for t in &self.taps {
            let [left, right] = ring[m];
            for (a, tf) in acc.iter_mut().zip(t) {
                *a += tf[0] * left;
                *a += tf[1] * right;
            }
            m = if m + 1 == len { 0 } else { m + 1 };
        }
        acc
    }

    /// The kernel by age, 8 values per measurement: F_u1 left, F_u1 right, F_u2 left, ….
    pub fn by_age(&self) -> Vec<f64> {
        self.taps.iter().flatten().flatten().copied().collect()
    }
}

/// The controller's memory between ticks: the estimate and the command being applied.
#[derive(Debug, Clone, PartialEq)]
pub struct EcuState {
    pub xi: Vec<f64>,
    pub u: [f64; N_U],
    /// [x̂; u; y] of the step, kept so that a step allocates nothing.
    scratch: Vec<f64>,
    /// With preview: the road-ahead measurements, `ring[head]` the newest, the one a ticks
    /// old at `(head + a) % len` (a fixed-size ring, as the C has it).
    pub ring: Vec<[f64; 2]>,
    pub head: usize,
}

impl EcuController {
    /// `hold` = [Φ | Γ_u | Γ_y] (n × (n + 4 + p)), `c_d` = −K̄ (4 × n).
    pub fn new(
        hold: Mat<f64>,
        c_d: Mat<f64>,
        p: usize,
        dt: f64,
        saturation: Option<f64>,
    ) -> Result<Self, LinalgError> {
        let n = hold.nrows();
        assert_eq!(
            hold.ncols(),
            n + N_U + p,
            "[Φ | Γ_u | Γ_y] has n + 4 + p columns"
        );
        assert_eq!((c_d.nrows(), c_d.ncols()), (N_U, n), "C_d is 4 × n");
        let (hold, gain) = (rows_of(&hold), rows_of(&c_d));
        if !hold.iter().chain(&gain).all(|v| v.is_finite())
            || saturation.is_some_and(|f| !(f.is_finite() && f > 0.0))
        {
            return Err(LinalgError::NotFinite);
        }
        Ok(EcuController {
            hold,
            gain,
            n,
            p,
            dt,
            saturation,
            preview: None,
        })
    }

    /// The same controller with the road-preview feedforward `p` (of the same tick).
    pub fn with_preview(mut self, p: Option<EcuPreview>) -> Self {
        self.preview = p;
        self
    }

    /// The road inputs a step reads: 2 with a preview of measured road heights, none without
    /// preview or with one of the estimator's road states.
    pub fn n_road(&self) -> usize {
        match self.preview.as_ref().map(|p| p.source) {
            Some(RoadSource::Measured) => ROAD_AHEAD_NAMES.len(),
            _ => 0,
        }
    }

    /// ξ_0 = 0, so u_0 = 0: the controller starts with the loop closed and no command; with
    /// preview the ring holds zeros (the rear feedforward of the first τ acts as if the road
    /// before the start had been flat).
    pub fn init(&self) -> EcuState {
        EcuState {
            xi: vec![0.0; self.n],
            u: [0.0; N_U],
            scratch: vec![0.0; self.n + N_U + self.p],
            ring: vec![[0.0; 2]; self.preview.as_ref().map_or(0, |p| p.len())],
            head: 0,
        }
    }

    /// One tick, right after sampling `y` (length p): advances the estimate and sets the
    /// command of the next tick in `s.u`. A controller with a preview of measured road heights
    /// needs [`Self::step_road`].
    pub fn step(&self, s: &mut EcuState, y: &[f64]) {
        self.step_road(s, y, &[]);
    }

    /// One tick, right after sampling `y` and the road heights ahead `r` (`road_ahead_1`,
    /// `road_ahead_2` at kT, m; empty without preview or with an estimated one, which takes
    /// q̂₁, q̂₂ from ξ_{k+1}): the command of the next tick is sat(−K̄ ξ_{k+1} + u_ff[k+1]),
    /// and the estimator is fed it at the next tick.
    pub fn step_road(&self, s: &mut EcuState, y: &[f64], r: &[f64]) {
        assert_eq!(y.len(), self.p, "one value per sensor");
        assert_eq!(
            r.len(),
            self.n_road(),
            "the road heights ahead, with preview only"
        );
        let (n, p) = (self.n, self.p);
        s.scratch[..n].copy_from_slice(&s.xi);
        s.scratch[n..n + N_U].copy_from_slice(&s.u);
        s.scratch[n + N_U..n + N_U + p].copy_from_slice(y);
        mat_vec(&self.hold, &s.scratch, &mut s.xi);
        let mut u = [0.0; N_U];
        mat_vec(&self.gain, &s.xi, &mut u);
        if let Some(pv) = &self.preview {
            let r = match pv.source {
                RoadSource::Measured => [r[0], r[1]],
                RoadSource::Estimated { states } => [s.xi[states[0]], s.xi[states[1]]],
            };
            EcuPreview::push(&mut s.ring, &mut s.head, r);
            for (uf, ff) in u.iter_mut().zip(pv.feedforward(&s.ring, s.head)) {
                *uf += ff;
            }
        }
        if let Some(f) = self.saturation {
            for v in &mut u {
                *v = clip(*v, f);
            }
        }
        s.u = u;
    }

    /// The unsaturated feedback law as one discrete system from y to u:
    /// A_d = Φ + Γ_u C_d, B_d = Γ_y, C_d, D_d = 0. The preview's feedforward is not part of
    /// it: it adds to the command from inputs of its own, outside the loop.
    pub fn discrete(&self) -> Controller {
        let (n, p, w) = (self.n, self.p, self.n + N_U + self.p);
        let phi = Mat::from_fn(n, n, |i, j| self.hold[i * w + j]);
        let gu = Mat::from_fn(n, N_U, |i, j| self.hold[i * w + n + j]);
        let gy = Mat::from_fn(n, p, |i, j| self.hold[i * w + n + N_U + j]);
        let c = Mat::from_fn(N_U, n, |i, j| self.gain[i * n + j]);
        Controller {
            a: &phi + &gu * &c,
            b: gy,
            c,
            d: Mat::zeros(N_U, p),
            dt: self.dt,
        }
    }

    /// [Φ | Γ_u | Γ_y] as a matrix.
    pub fn hold_matrix(&self) -> Mat<f64> {
        let w = self.n + N_U + self.p;
        Mat::from_fn(self.n, w, |i, j| self.hold[i * w + j])
    }
}

/// The saturation of a command: clip(v, ±f) (NaN stays NaN, and the C does the same).
fn clip(v: f64, f: f64) -> f64 {
    if v > f {
        f
    } else if v < -f {
        -f
    } else {
        v
    }
}

/// The vehicle as a sampled system with inputs w = [u (4); q (4)]: x[k+1] = Φ x[k] + Γ w[k],
/// and outputs o = C x + D w, the 11 indices and then the sensors.
#[derive(Debug, Clone, PartialEq)]
pub struct Vehicle {
    /// States (22, or 26 with actuator lags).
    pub n: usize,
    /// [A | B_u | B_q], n × (n + 8), row-major: the continuous plant, which an FMU discretises
    /// for any step an importer asks for.
    pub continuous: Vec<f64>,
    /// [C | D_u | D_q], outputs × (n + 8), row-major.
    pub out: Vec<f64>,
    pub names: Vec<String>,
    pub units: Vec<&'static str>,
    /// The held system at `dt`: [Φ | Γ_u | Γ_q], n × (n + 8).
    pub hold: Vec<f64>,
    pub dt: f64,
}

/// Inputs of the vehicle: the commands, then the road heights.
pub const VEHICLE_INPUTS: usize = 2 * N_U;

impl Vehicle {
    /// `plant` with the 11 indices and `sensors` as outputs, held over `dt`.
    pub fn new(plant: &Plant, sensors: &[Sensor], dt: f64) -> Result<Self, LinalgError> {
        if !(dt.is_finite() && dt > 0.0 && dt <= 10.0) {
            return Err(LinalgError::NotFinite);
        }
        let n = plant.n_x();
        let w = n + VEHICLE_INPUTS;
        let abc = Mat::from_fn(n, w, |i, j| {
            if j < n {
                plant.a[(i, j)]
            } else if j < n + N_U {
                plant.b_u[(i, j - n)]
            } else {
                plant.b_w[(i, j - n - N_U)]
            }
        });
        let (cm, dm, dq) = sensor_rows(plant, sensors);
        let n_out = N_Y + sensors.len();
        let out = Mat::from_fn(n_out, w, |i, j| match (i < N_Y, j) {
            (true, j) if j < n => plant.c[(i, j)],
            (true, j) if j < n + N_U => plant.d_u[(i, j - n)],
            (true, j) => plant.d_w[(i, j - n - N_U)],
            (false, j) if j < n => cm[(i - N_Y, j)],
            (false, j) if j < n + N_U => dm[(i - N_Y, j - n)],
            (false, j) => dq[(i - N_Y, j - n - N_U)],
        });
        let hold = hold_of(&abc, dt)?;
        Ok(Vehicle {
            n,
            continuous: rows_of(&abc),
            out: rows_of(&out),
            names: OUTPUT_NAMES
                .iter()
                .map(|s| s.to_string())
                .chain(sensors.iter().map(|s| s.name()))
                .collect(),
            units: OUTPUT_UNITS
                .iter()
                .copied()
                .chain(sensors.iter().map(|s| s.unit()))
                .collect(),
            hold,
            dt,
        })
    }

    pub fn n_out(&self) -> usize {
        self.names.len()
    }

    /// [x; u; q] into `xw` (length n + 8): what [`Vehicle::outputs`] and [`Vehicle::step`] take,
    /// filled once per tick into a buffer the caller keeps.
    pub fn state_and_inputs(&self, x: &[f64], u: &[f64; N_U], q: &[f64; 4], xw: &mut [f64]) {
        let n = self.n;
        xw[..n].copy_from_slice(x);
        xw[n..n + N_U].copy_from_slice(u);
        xw[n + N_U..].copy_from_slice(q);
    }

    /// The outputs at a tick: o = [C | D] xw, xw = [x; u; q].
    pub fn outputs(&self, xw: &[f64], o: &mut [f64]) {
        mat_vec(&self.out, xw, o);
    }

    /// One tick: x ← [Φ | Γ] xw, xw = [x; u; q].
    pub fn step(&self, xw: &[f64], x: &mut [f64]) {
        mat_vec(&self.hold, xw, x);
    }
}

/// [Φ | Γ] of [A | B] (n × w) held over `dt` ([`crate::margins::zoh`]), row-major.
fn hold_of(abc: &Mat<f64>, dt: f64) -> Result<Vec<f64>, LinalgError> {
    let n = abc.nrows();
    let a = abc.submatrix(0, 0, n, n).to_owned();
    let b = abc.submatrix(0, n, n, abc.ncols() - n).to_owned();
    let (phi, gamma) = crate::margins::zoh(&a, &b, dt);
    let hold = Mat::from_fn(n, abc.ncols(), |i, j| {
        if j < n {
            phi[(i, j)]
        } else {
            gamma[(i, j - n)]
        }
    });
    let hold = rows_of(&hold);
    if hold.iter().all(|v| v.is_finite()) {
        Ok(hold)
    } else {
        Err(LinalgError::NotFinite)
    }
}

/// A run of the sampled loop: per tick k, the command u_k and the vehicle's outputs at kT.
#[derive(Debug, Clone, PartialEq)]
pub struct EcuRun {
    pub dt: f64,
    pub u: Vec<[f64; N_U]>,
    pub out: Vec<Vec<f64>>,
}

impl EcuRun {
    /// The RMS over the run of each command, then of each output.
    pub fn rms(&self) -> Vec<f64> {
        let k = self.u.len().max(1) as f64;
        let mut s = vec![0.0; N_U + self.out.first().map_or(0, |o| o.len())];
        for (u, o) in self.u.iter().zip(&self.out) {
            for (acc, v) in s.iter_mut().zip(u.iter().chain(o)) {
                *acc += v * v;
            }
        }
        s.iter().map(|v| (v / k).sqrt()).collect()
    }
}

/// Why a sampled run cannot be made.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum EcuError {
    #[error("the controller samples every {ctrl} s and the vehicle is held over {plant} s: the same tick is needed")]
    Tick { ctrl: f64, plant: f64 },
    #[error("the controller's sensor {0} is not an output of the vehicle")]
    Sensor(String),
    #[error("the controller reads {ctrl} sensors but {given} were named")]
    Sensors { ctrl: usize, given: usize },
    #[error("the sampled loop diverged at tick {0} (a non-finite value): is the loop stable at this rate?")]
    Diverged(usize),
    #[error("the controller previews the road: it needs the road heights ahead at each of the {ticks} ticks ({given} given)")]
    RoadAhead { ticks: usize, given: usize },
}

/// Runs the loop on `road` (one sample per tick, held) from rest (x = 0, ξ = 0, u = 0), with
/// the controller's sensors named by `sensors` among the vehicle's outputs, noise-free.
pub fn run(
    ctrl: &EcuController,
    vehicle: &Vehicle,
    sensors: &[String],
    road: &[[f64; 4]],
) -> Result<EcuRun, EcuError> {
    run_road(ctrl, vehicle, sensors, road, &[])
}

/// [`run`] with the road heights ahead that a preview controller reads at each tick
/// (`ahead[k]`: `road_ahead_1`, `road_ahead_2` at kT; empty without preview or with a
/// preview of the estimator's road states).
pub fn run_road(
    ctrl: &EcuController,
    vehicle: &Vehicle,
    sensors: &[String],
    road: &[[f64; 4]],
    ahead: &[[f64; 2]],
) -> Result<EcuRun, EcuError> {
    let want = if ctrl.n_road() > 0 { road.len() } else { 0 };
    if ahead.len() != want {
        return Err(EcuError::RoadAhead {
            ticks: road.len(),
            given: ahead.len(),
        });
    }
    if ctrl.dt != vehicle.dt {
        return Err(EcuError::Tick {
            ctrl: ctrl.dt,
            plant: vehicle.dt,
        });
    }
    if sensors.len() != ctrl.p {
        return Err(EcuError::Sensors {
            ctrl: ctrl.p,
            given: sensors.len(),
        });
    }
    let idx = sensors
        .iter()
        .map(|s| {
            vehicle
                .names
                .iter()
                .position(|n| n == s)
                .ok_or_else(|| EcuError::Sensor(s.clone()))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let mut x = vec![0.0; vehicle.n];
    let mut s = ctrl.init();
    let mut o = vec![0.0; vehicle.n_out()];
    let mut y = vec![0.0; idx.len()];
    let mut xw = vec![0.0; vehicle.n + VEHICLE_INPUTS];
    let mut run = EcuRun {
        dt: ctrl.dt,
        u: Vec::with_capacity(road.len()),
        out: Vec::with_capacity(road.len()),
    };
    for (k, q) in road.iter().enumerate() {
        let u = s.u;
        vehicle.state_and_inputs(&x, &u, q, &mut xw);
        vehicle.outputs(&xw, &mut o);
        if !o.iter().chain(&u).all(|v| v.is_finite()) {
            return Err(EcuError::Diverged(k));
        }
        for (yi, &i) in y.iter_mut().zip(&idx) {
            *yi = o[i];
        }
        run.u.push(u);
        run.out.push(o.clone());
        vehicle.step(&xw, &mut x);
        ctrl.step_road(&mut s, &y, ahead.get(k).map_or(&[], |r| &r[..]));
    }
    Ok(run)
}

/// The road heights `ahead` s before the front axle at each of `ticks` ticks `dt` apart, from
/// a record `q` of the wheels' road that continues beyond the run (the same realisation):
/// the front heights t_p/T ticks later, interpolated linearly when t_p/T is not whole (the
/// road of the time domain is piecewise linear between its samples). `None` when the record
/// ends too early.
pub fn road_ahead(q: &[[f64; 4]], ticks: usize, ahead: f64, dt: f64) -> Option<Vec<[f64; 2]>> {
    let x = ahead / dt;
    let whole = x.floor() as usize;
    let s = x - whole as f64;
    let need = ticks + whole + usize::from(s > 0.0);
    if q.len() < need {
        return None;
    }
    Some(
        (0..ticks)
            .map(|k| {
                let a = q[k + whole];
                if s > 0.0 {
                    let b = q[k + whole + 1];
                    [(1.0 - s) * a[0] + s * b[0], (1.0 - s) * a[1] + s * b[1]]
                } else {
                    [a[0], a[1]]
                }
            })
            .collect(),
    )
}
