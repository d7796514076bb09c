//! The run configuration: one serde/TOML schema for every parameter of SPEC.md.
//!
//! The commented default file (`default_config.toml`) is the single source of the defaults:
//! `Config::default()` parses it, so the printed file and the defaults cannot drift apart.
//! Loading rejects unknown keys and validates every field; each error is one line that names
//! the field, the value and the allowed range.

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// The commented default configuration, printed by `hmas config`.
pub const DEFAULT_CONFIG: &str = include_str!("default_config.toml");

/// Number of evaluation indices (outputs y).
pub const N_OUT: usize = 11;
/// Number of weights the GA tunes (11 output weights, 4 input weights).
pub const N_WEIGHTS: usize = 15;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    pub vehicle: Vehicle,
    pub motor: Motor,
    pub road: Road,
    pub scenario: Scenarios,
    pub control: Control,
    pub evaluator: EvaluatorCfg,
    pub fitness: Fitness,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Vehicle {
    pub m_s: f64,
    pub m_ms: f64,
    pub m_t: f64,
    pub d: f64,
    pub l_f: f64,
    pub l_r: f64,
    pub i_x: f64,
    pub i_y: f64,
    pub k_t: f64,
    pub k_bea: f64,
    pub c_s: f64,
    pub kappa: f64,
    pub a_e: f64,
    pub v_0: f64,
    pub p_a: f64,
    pub g: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Motor {
    pub r: f64,
    pub l: f64,
    pub g_0: f64,
    pub p: u32,
    pub b_r: Vec<f64>,
    pub b_t: Vec<f64>,
    pub b_ar: f64,
    pub phi_ar: f64,
    pub e_dyn: f64,
    pub r_w: f64,
    pub quadrature_points: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Road {
    pub class: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub g_d_n0: Option<f64>,
    pub n_0: f64,
    pub n_00: f64,
    pub coherence: Coherence,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Coherence {
    pub a: f64,
    pub w: f64,
    pub p: f64,
    pub n_c: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenarios {
    pub random: RandomScenario,
    pub bump: BumpScenario,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RandomScenario {
    pub v_kmh: f64,
    pub duration: f64,
    pub seed: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BumpScenario {
    pub v_kmh: f64,
    pub t_0: f64,
    pub duration: f64,
    pub h_b: f64,
    pub l_b: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Control {
    pub c_sky: f64,
    pub u_ref: f64,
}

/// Which evaluator computes the RMS values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EvaluatorKind {
    /// Frequency domain, infinite horizon, noise-free (random road only).
    Stationary,
    /// Exact discretisation of the closed loop over the scenario's duration.
    Time,
}

/// Which road the vehicle drives on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ScenarioKind {
    Random,
    Bump,
}

impl ScenarioKind {
    pub fn name(self) -> &'static str {
        match self {
            ScenarioKind::Random => "random",
            ScenarioKind::Bump => "bump",
        }
    }
}

impl EvaluatorKind {
    pub fn name(self) -> &'static str {
        match self {
            EvaluatorKind::Stationary => "stationary",
            EvaluatorKind::Time => "time",
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvaluatorCfg {
    pub kind: EvaluatorKind,
    pub scenario: ScenarioKind,
    pub dt: f64,
    pub f_min: f64,
    pub f_max: f64,
    pub points_per_decade: usize,
    pub umf_harmonics: bool,
}

/// How an infeasible candidate is ranked.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Penalty {
    /// The paper: a fitness worse than any feasible one, growing with the violation.
    Paper,
    /// Deb's feasibility rules: feasible beats infeasible; among infeasible, less violation wins.
    Deb,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fitness {
    pub w: [f64; N_OUT],
    pub c: [f64; N_OUT],
    pub penalty: Penalty,
    pub w_min: f64,
    pub w_max: f64,
}

/// A configuration error: one line naming the field, the value and what is allowed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct ConfigError(pub String);

impl Default for Config {
    fn default() -> Self {
        Config::from_toml_str(DEFAULT_CONFIG).expect("the embedded default configuration is valid")
    }
}

impl Config {
    /// Parses and validates a TOML text holding exactly the model's sections. Unknown keys and
    /// invalid values are errors.
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        let (cfg, _) = Self::from_toml_sections(text, &[])?;
        Ok(cfg)
    }

    /// Parses a TOML document that holds the model's sections and, besides them, the top-level
    /// tables named in `foreign` (e.g. `ga`, which the search owns): those are returned
    /// unparsed for their owner, everything else must belong to the model.
    pub fn from_toml_sections(
        text: &str,
        foreign: &[&str],
    ) -> Result<(Self, toml::Table), ConfigError> {
        let mut table: toml::Table = text.parse().map_err(|e: toml::de::Error| {
            ConfigError(format!(
                "config is not valid TOML: {}",
                one_line(&e.to_string())
            ))
        })?;
        let mut rest = toml::Table::new();
        for key in foreign {
            if let Some(v) = table.remove(*key) {
                rest.insert((*key).to_owned(), v);
            }
        }
        let cfg: Config =
            serde_path_to_error::deserialize(toml::Value::Table(table)).map_err(|e| {
                let path = e.path().to_string();
                let inner = one_line(&e.inner().to_string());
                ConfigError(format!("config field `{path}`: {inner}"))
            })?;
        cfg.validate()?;
        Ok((cfg, rest))
    }

    /// The TOML text of this configuration (without comments), e.g. for a run directory.
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("a Config always serialises")
    }

    /// SHA-256 of the parts that define the fitness (everything but `[ga]`): a worker and a
    /// coordinator must agree on it, whatever GA settings the coordinator uses.
    pub fn model_hash(&self) -> [u8; 32] {
        let c = self;
        let json = serde_json::to_vec(&(
            &c.vehicle,
            &c.motor,
            &c.road,
            &c.scenario,
            &c.control,
            &c.evaluator,
            &c.fitness,
        ))
        .expect("serialisable");
        Sha256::digest(&json).into()
    }

    /// Road roughness G_d(n_0) in m³, from the explicit value or the ISO 8608 class.
    pub fn g_d_n0(&self) -> f64 {
        match self.road.g_d_n0 {
            Some(v) => v,
            None => iso8608_class(&self.road.class).expect("validated"),
        }
    }

    /// Checks every field. The message names the field, the value and the allowed range.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let v = &self.vehicle;
        for (name, val, unit) in [
            ("vehicle.m_s", v.m_s, "kg"),
            ("vehicle.m_ms", v.m_ms, "kg"),
            ("vehicle.m_t", v.m_t, "kg"),
            ("vehicle.d", v.d, "m"),
            ("vehicle.l_f", v.l_f, "m"),
            ("vehicle.l_r", v.l_r, "m"),
            ("vehicle.i_x", v.i_x, "kg·m²"),
            ("vehicle.i_y", v.i_y, "kg·m²"),
            ("vehicle.k_t", v.k_t, "N/m"),
            ("vehicle.k_bea", v.k_bea, "N/m"),
            ("vehicle.kappa", v.kappa, "-"),
            ("vehicle.a_e", v.a_e, "m²"),
            ("vehicle.v_0", v.v_0, "m³"),
            ("vehicle.p_a", v.p_a, "Pa"),
            ("vehicle.g", v.g, "m/s²"),
        ] {
            positive(name, val, unit)?;
        }
        non_negative("vehicle.c_s", v.c_s, "N·s/m")?;

        let m = &self.motor;
        positive("motor.r", m.r, "m")?;
        positive("motor.l", m.l, "m")?;
        positive("motor.g_0", m.g_0, "m")?;
        if m.p < 2 {
            return Err(ConfigError(format!(
                "config field `motor.p` = {}: must be an integer >= 2 pole pairs (with p = 1 the \
                 field itself pulls the rotor and the linearisation of SPEC §2 does not hold)",
                m.p
            )));
        }
        if m.b_r.is_empty() {
            return Err(ConfigError(
                "config field `motor.b_r` = []: give at least the fundamental radial field in T"
                    .into(),
            ));
        }
        for (i, b) in m.b_r.iter().enumerate() {
            finite(&format!("motor.b_r[{i}]"), *b, "T")?;
        }
        for (i, b) in m.b_t.iter().enumerate() {
            finite(&format!("motor.b_t[{i}]"), *b, "T")?;
        }
        finite("motor.b_ar", m.b_ar, "T")?;
        finite("motor.phi_ar", m.phi_ar, "rad")?;
        non_negative("motor.e_dyn", m.e_dyn, "m")?;
        if m.e_dyn >= 0.5 * m.g_0 {
            return Err(ConfigError(format!(
                "config field `motor.e_dyn` = {}: must be below half the magnetic gap g_0 = {} m",
                m.e_dyn, m.g_0
            )));
        }
        positive("motor.r_w", m.r_w, "m")?;
        if !(16..=65536).contains(&m.quadrature_points) {
            return Err(ConfigError(format!(
                "config field `motor.quadrature_points` = {}: must be in 16..=65536",
                m.quadrature_points
            )));
        }

        let k_e = crate::umf::Umf::new(m).k_e();
        if !(k_e < v.k_bea) {
            return Err(ConfigError(format!(
                "config field `vehicle.k_bea` = {}: must exceed the UMF stiffness k_e = {k_e:.4e} N/m \
                 of [motor]; otherwise the net bearing stiffness k_bea − k_e ≤ 0 and the \
                 stator/rotor mode is unstable (raise k_bea or weaken the motor field b_r)",
                v.k_bea
            )));
        }

        let r = &self.road;
        match r.g_d_n0 {
            Some(g) => positive("road.g_d_n0", g, "m³")?,
            None => {
                if iso8608_class(&r.class).is_none() {
                    return Err(ConfigError(format!(
                        "config field `road.class` = {:?}: must be an ISO 8608 class letter A..H \
                         (or set road.g_d_n0 in m³)",
                        r.class
                    )));
                }
            }
        }
        positive("road.n_0", r.n_0, "1/m")?;
        positive("road.n_00", r.n_00, "1/m")?;
        positive("road.coherence.a", r.coherence.a, "-")?;
        positive("road.coherence.w", r.coherence.w, "-")?;
        non_negative("road.coherence.p", r.coherence.p, "-")?;
        positive("road.coherence.n_c", r.coherence.n_c, "1/m")?;

        let s = &self.scenario;
        positive("scenario.random.v_kmh", s.random.v_kmh, "km/h")?;
        positive("scenario.random.duration", s.random.duration, "s")?;
        positive("scenario.bump.v_kmh", s.bump.v_kmh, "km/h")?;
        positive("scenario.bump.duration", s.bump.duration, "s")?;
        non_negative("scenario.bump.t_0", s.bump.t_0, "s")?;
        positive("scenario.bump.l_b", s.bump.l_b, "m")?;
        finite("scenario.bump.h_b", s.bump.h_b, "m")?;

        let c = &self.control;
        non_negative("control.c_sky", c.c_sky, "N·s/m")?;
        positive("control.u_ref", c.u_ref, "N")?;

        let e = &self.evaluator;
        positive("evaluator.dt", e.dt, "s")?;
        for (name, dur) in [
            ("scenario.random.duration", s.random.duration),
            ("scenario.bump.duration", s.bump.duration),
        ] {
            if e.dt * 10.0 > dur {
                return Err(ConfigError(format!(
                    "config field `evaluator.dt` = {}: must be at most a tenth of {name} = {dur} s",
                    e.dt
                )));
            }
            if dur / e.dt > 5.0e7 {
                return Err(ConfigError(format!(
                    "config field `{name}` = {dur}: more than 5e7 time steps of dt = {} s",
                    e.dt
                )));
            }
        }
        positive("evaluator.f_min", e.f_min, "Hz")?;
        positive("evaluator.f_max", e.f_max, "Hz")?;
        if e.f_max <= e.f_min * 10.0 {
            return Err(ConfigError(format!(
                "config field `evaluator.f_max` = {}: must exceed 10 × evaluator.f_min = {} Hz",
                e.f_max,
                10.0 * e.f_min
            )));
        }
        if !(5..=2000).contains(&e.points_per_decade) {
            return Err(ConfigError(format!(
                "config field `evaluator.points_per_decade` = {}: must be in 5..=2000",
                e.points_per_decade
            )));
        }
        if e.kind == EvaluatorKind::Stationary && e.scenario == ScenarioKind::Bump {
            return Err(ConfigError(
                "config field `evaluator.kind` = \"stationary\": the stationary evaluator applies to \
                 the random road only; use kind = \"time\" with scenario = \"bump\""
                    .into(),
            ));
        }

        let f = &self.fitness;
        for (j, w) in f.w.iter().enumerate() {
            non_negative(&format!("fitness.w[{j}]"), *w, "-")?;
        }
        if f.w.iter().all(|w| *w == 0.0) {
            return Err(ConfigError(
                "config field `fitness.w`: at least one weight must be > 0".into(),
            ));
        }
        for (j, c) in f.c.iter().enumerate() {
            positive(&format!("fitness.c[{j}]"), *c, "-")?;
        }
        positive("fitness.w_min", f.w_min, "-")?;
        positive("fitness.w_max", f.w_max, "-")?;
        if f.w_max <= f.w_min {
            return Err(ConfigError(format!(
                "config field `fitness.w_max` = {}: must exceed fitness.w_min = {}",
                f.w_max, f.w_min
            )));
        }

        Ok(())
    }
}

/// G_d(n_0) of an ISO 8608 class letter: 4^(k+1)·1e-6 m³ for A..H = k 1..8.
pub fn iso8608_class(class: &str) -> Option<f64> {
    let c = class.trim().to_ascii_uppercase();
    let k = match c.as_str() {
        "A" => 1,
        "B" => 2,
        "C" => 3,
        "D" => 4,
        "E" => 5,
        "F" => 6,
        "G" => 7,
        "H" => 8,
        _ => return None,
    };
    Some(4f64.powi(k + 1) * 1e-6)
}

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

fn finite(name: &str, v: f64, unit: &str) -> Result<(), ConfigError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ConfigError(format!(
            "config field `{name}` = {v}: must be a finite number ({unit})"
        )))
    }
}

fn positive(name: &str, v: f64, unit: &str) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(ConfigError(format!(
            "config field `{name}` = {v}: must be a finite number > 0 ({unit})"
        )))
    }
}

fn non_negative(name: &str, v: f64, unit: &str) -> Result<(), ConfigError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(ConfigError(format!(
            "config field `{name}` = {v}: must be a finite number >= 0 ({unit})"
        )))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_file_parses_and_matches_paper_values() {
        let c = Config::default();
        assert_eq!(c.vehicle.m_s, 710.0);
        assert_eq!(c.vehicle.k_bea, 5.0e6);
        assert_eq!(c.g_d_n0(), 256e-6);
        // Round trip through the comment-free serialisation.
        let again = Config::from_toml_str(&c.to_toml_string()).unwrap();
        assert_eq!(again, c);
    }

    fn with(replace: &str, by: &str) -> Result<Config, ConfigError> {
        assert!(DEFAULT_CONFIG.contains(replace), "{replace}");
        Config::from_toml_str(&DEFAULT_CONFIG.replacen(replace, by, 1))
    }

    #[test]
    fn negative_mass_names_the_field() {
        let e = with("m_s = 710.0", "m_s = -710.0").unwrap_err().0;
        assert!(
            e.contains("vehicle.m_s") && e.contains("-710") && e.contains("> 0"),
            "{e}"
        );
        assert!(!e.contains('\n'));
    }

    #[test]
    fn nan_names_the_field() {
        let e = with("c_s = 1767.0", "c_s = nan").unwrap_err().0;
        assert!(e.contains("vehicle.c_s") && e.contains("NaN"), "{e}");
    }

    #[test]
    fn unknown_key_names_the_field() {
        let e = with("m_t = 34.4", "m_t = 34.4\nm_tt = 3.0").unwrap_err().0;
        assert!(e.contains("m_tt") && e.contains("vehicle"), "{e}");
        assert!(!e.contains('\n'));
    }

    #[test]
    fn bearing_weaker_than_the_umf_is_rejected() {
        let e = with("k_bea = 5000000.0", "k_bea = 200000.0").unwrap_err().0;
        assert!(
            e.contains("vehicle.k_bea") && e.contains("unstable") && e.contains("2.5000e5"),
            "{e}"
        );
    }

    #[test]
    fn bad_class_and_ranges() {
        assert!(with("class = \"C\"", "class = \"Z\"")
            .unwrap_err()
            .0
            .contains("road.class"));
        assert!(with("v_kmh = 72.0", "v_kmh = 0.0")
            .unwrap_err()
            .0
            .contains("scenario.random.v_kmh"));
        assert!(with("duration = 20.0", "duration = -1.0")
            .unwrap_err()
            .0
            .contains("scenario.random.duration"));
    }

    #[test]
    fn foreign_sections_are_handed_back_and_the_hash_sees_physics() {
        let text = format!("{DEFAULT_CONFIG}\n[ga]\npopulation = 10\n");
        let (a, rest) = Config::from_toml_sections(&text, &["ga"]).unwrap();
        assert_eq!(rest["ga"]["population"].as_integer(), Some(10));
        assert!(Config::from_toml_str(&text).unwrap_err().0.contains("ga"));
        let mut b = a.clone();
        assert_eq!(a.model_hash(), b.model_hash());
        b.vehicle.m_s = 711.0;
        assert_ne!(a.model_hash(), b.model_hash());
    }
}
