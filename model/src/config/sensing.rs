//! `[control] controller` and `[sensing]`: output feedback from a sensor set (docs/model.md §11).
//! Both default to what the paper does (full-state LQR), and a config that leaves them at
//! their defaults serialises and hashes as before.

use super::ConfigError;
use crate::lqg::{SensorKind, DEFAULT_SENSORS};
use serde::{Deserialize, Serialize};

/// What the LQR gain acts on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ControlLaw {
    /// u = −K x, all 22 (26) states measured.
    #[default]
    Lqr,
    /// u = −K x̂, x̂ from a steady-state Kalman filter on `[sensing]`.
    Lqg,
}

impl ControlLaw {
    pub fn is_lqr(&self) -> bool {
        *self == ControlLaw::Lqr
    }
    pub fn name(self) -> &'static str {
        match self {
            ControlLaw::Lqr => "lqr",
            ControlLaw::Lqg => "lqg",
        }
    }
}

/// The sensor set and its noise (SPEC §11.1's defaults).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensingCfg {
    #[serde(default = "default_sensors")]
    pub sensors: Vec<String>,
    #[serde(default)]
    pub noise: NoiseDensities,
    /// σ_p: white accelerations of intensity σ_p² on the 11 velocity equations of the filter's
    /// model (a tuning knob of the filter; the true plant has none).
    #[serde(default)]
    pub process_noise: f64,
    /// σ_u, N·√s: fictitious white noise of intensity σ_u² I₄ on the command in the filter's
    /// design (loop transfer recovery at the plant input, docs/model.md §11e); 0 = none, and
    /// then left out of the config's text and hash.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub input_noise: f64,
    /// The knobs the search tunes (SPEC §15): one log10 design variable each, after the 15
    /// weights, in this order; the configured value is then only the seed's.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub tune: Vec<Knob>,
    /// The box of each tuned knob.
    #[serde(default, skip_serializing_if = "TuneBounds::is_default")]
    pub tune_bounds: TuneBounds,
}

/// A design knob of the Kalman filter that the search can tune.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Knob {
    /// σ_p (`process_noise`).
    ProcessNoise,
    /// σ_u, N·√s (`input_noise`).
    InputNoise,
}

impl Knob {
    pub const ALL: [Knob; 2] = [Knob::ProcessNoise, Knob::InputNoise];

    pub fn name(self) -> &'static str {
        match self {
            Knob::ProcessNoise => "process_noise",
            Knob::InputNoise => "input_noise",
        }
    }
}

/// `[sensing] tune_bounds`: `[lo, hi]` of each knob (SPEC §15's defaults).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TuneBounds {
    #[serde(default = "b_process")]
    pub process_noise: [f64; 2],
    #[serde(default = "b_input")]
    pub input_noise: [f64; 2],
}

fn b_process() -> [f64; 2] {
    [1e-3, 1e3]
}
fn b_input() -> [f64; 2] {
    [1e-1, 1e4]
}

impl Default for TuneBounds {
    fn default() -> Self {
        TuneBounds {
            process_noise: b_process(),
            input_noise: b_input(),
        }
    }
}

impl TuneBounds {
    pub fn is_default(&self) -> bool {
        *self == TuneBounds::default()
    }
    pub fn of(&self, k: Knob) -> [f64; 2] {
        match k {
            Knob::ProcessNoise => self.process_noise,
            Knob::InputNoise => self.input_noise,
        }
    }
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

/// One-sided noise density ρ per sensor kind, unit/√Hz.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseDensities {
    #[serde(default = "d_zs_acc")]
    pub zs_acc: f64,
    #[serde(default = "d_stroke")]
    pub stroke: f64,
    #[serde(default = "d_zt_acc")]
    pub zt_acc: f64,
    #[serde(default = "d_e")]
    pub e: f64,
}

fn default_sensors() -> Vec<String> {
    DEFAULT_SENSORS.map(String::from).to_vec()
}
fn d_zs_acc() -> f64 {
    SensorKind::ZsAcc.default_noise()
}
fn d_stroke() -> f64 {
    SensorKind::Stroke.default_noise()
}
fn d_zt_acc() -> f64 {
    SensorKind::ZtAcc.default_noise()
}
fn d_e() -> f64 {
    SensorKind::E.default_noise()
}

impl Default for NoiseDensities {
    fn default() -> Self {
        NoiseDensities {
            zs_acc: d_zs_acc(),
            stroke: d_stroke(),
            zt_acc: d_zt_acc(),
            e: d_e(),
        }
    }
}

impl Default for SensingCfg {
    fn default() -> Self {
        SensingCfg {
            sensors: default_sensors(),
            noise: NoiseDensities::default(),
            process_noise: 0.0,
            input_noise: 0.0,
            tune: Vec::new(),
            tune_bounds: TuneBounds::default(),
        }
    }
}

impl SensingCfg {
    pub fn is_default(&self) -> bool {
        *self == SensingCfg::default()
    }

    /// The value of knob `k`.
    pub fn knob(&self, k: Knob) -> f64 {
        match k {
            Knob::ProcessNoise => self.process_noise,
            Knob::InputNoise => self.input_noise,
        }
    }

    /// The same sensing with tuned knob `tune[j]` set to `values[j]` (values beyond `tune`
    /// ignored). The values are checked by [`Self::validate`] like configured ones.
    pub fn with_tuned(&self, values: &[f64]) -> SensingCfg {
        let mut s = self.clone();
        for (k, v) in self.tune.iter().zip(values) {
            s.set(*k, *v);
        }
        s
    }

    /// Sets knob `k` to `v`.
    pub fn set(&mut self, k: Knob, v: f64) {
        match k {
            Knob::ProcessNoise => self.process_noise = v,
            Knob::InputNoise => self.input_noise = v,
        }
    }

    /// The density of a sensor kind.
    pub fn density(&self, kind: SensorKind) -> f64 {
        match kind {
            SensorKind::ZsAcc => self.noise.zs_acc,
            SensorKind::Stroke => self.noise.stroke,
            SensorKind::ZtAcc => self.noise.zt_acc,
            SensorKind::E => self.noise.e,
        }
    }

    pub(super) fn validate(&self) -> Result<(), ConfigError> {
        if self.sensors.is_empty() || self.sensors.len() > 16 {
            return Err(ConfigError(format!(
                "config field `sensing.sensors`: {} sensors; give 1 to 16 of the catalogue zs_acc_1..4, stroke_1..4, zt_acc_1..4, e_1..4",
                self.sensors.len()
            )));
        }
        for (i, s) in self.sensors.iter().enumerate() {
            crate::lqg::Sensor::parse(s)
                .map_err(|e| ConfigError(format!("config field `sensing.sensors[{i}]`: {e}")))?;
            if self.sensors[..i].contains(s) {
                return Err(ConfigError(format!(
                    "config field `sensing.sensors[{i}]`: `{s}` is listed twice"
                )));
            }
        }
        for (name, v) in [
            ("zs_acc", self.noise.zs_acc),
            ("stroke", self.noise.stroke),
            ("zt_acc", self.noise.zt_acc),
            ("e", self.noise.e),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ConfigError(format!(
                    "config field `sensing.noise.{name}` = {v}: must be a finite density > 0 (unit/√Hz; the filter needs every sensor to be noisy)"
                )));
            }
        }
        if !(self.process_noise.is_finite() && self.process_noise >= 0.0) {
            return Err(ConfigError(format!(
                "config field `sensing.process_noise` = {}: must be a finite number >= 0 (σ_p, the filter model's white accelerations of intensity σ_p²)",
                self.process_noise
            )));
        }
        if !(self.input_noise.is_finite() && (0.0..=1e5).contains(&self.input_noise)) {
            return Err(ConfigError(format!(
                "config field `sensing.input_noise` = {}: must be a number in [0, 1e5] (σ_u in \
                 N·√s, the fictitious command noise of loop transfer recovery; 10 to 1000 is \
                 the useful range, and the filter's measurement covariance becomes singular \
                 near 1e4)",
                self.input_noise
            )));
        }
        for (i, k) in self.tune.iter().enumerate() {
            if self.tune[..i].contains(k) {
                return Err(ConfigError(format!(
                    "config field `sensing.tune[{i}]`: `{}` is listed twice",
                    k.name()
                )));
            }
        }
        for k in Knob::ALL {
            let [lo, hi] = self.tune_bounds.of(k);
            let top = if k == Knob::InputNoise { 1e5 } else { 1e6 };
            if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo < hi && hi <= top) {
                return Err(ConfigError(format!(
                    "config field `sensing.tune_bounds.{}` = [{lo}, {hi}]: must be [lo, hi] with \
                     0 < lo < hi <= {top:e} (the knob is searched in log10 between them)",
                    k.name()
                )));
            }
        }
        Ok(())
    }
}
