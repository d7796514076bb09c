//! The run configuration: one serde/TOML schema for every parameter of the model (docs/model.md).
//!
//! The commented default file (`default_config.toml`) is the single source of the defaults:
//! `Config::default()` parses it, so the printed file and the defaults cannot drift apart.
//! Loading rejects unknown keys and validates every field; each error is one line that names
//! the field, the value and the allowed range.

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

mod conditions;
mod fitness;
mod plausible;
mod sensing;
mod uncertainty;
mod validate;

pub use conditions::{Aggregate, Condition, ConditionCfg, MAX_CONDITIONS};
pub use fitness::{Actuator, Fitness, Penalty, N_COMFORT};
pub use sensing::{ControlLaw, Knob, NoiseDensities, SensingCfg, TuneBounds};
pub use uncertainty::{UncertaintyCfg, UncertaintyUse, DERIVED};

pub use plausible::{Range, RANGES};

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
    #[serde(default)]
    pub actuator: Actuator,
    /// The operating conditions (SPEC §9.1); empty: the single condition of
    /// `[scenario.random]` and `[road]`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub conditions: Vec<ConditionCfg>,
    /// The sensors of `controller = "lqg"`.
    #[serde(default, skip_serializing_if = "SensingCfg::is_default")]
    pub sensing: SensingCfg,
    /// Parameter uncertainty (docs/model.md §11f); none by default.
    #[serde(default, skip_serializing_if = "UncertaintyCfg::is_empty")]
    pub uncertainty: UncertaintyCfg,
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
    /// "lqr" (full state, the paper's) or "lqg" (a Kalman filter on `[sensing]`).
    #[serde(default, skip_serializing_if = "ControlLaw::is_lqr")]
    pub controller: ControlLaw,
    /// Road preview (docs/model.md §13): what the controller knows of the road ahead.
    #[serde(default, skip_serializing_if = "PreviewMode::is_none")]
    pub preview: PreviewMode,
    /// With `preview = "ahead"`: how long before the front axle the road is known, s.
    #[serde(default, skip_serializing_if = "is_zero_f64")]
    pub preview_ahead_s: f64,
}

fn is_zero_f64(v: &f64) -> bool {
    *v == 0.0
}

/// What the controller knows of the road ahead (SPEC §19).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PreviewMode {
    /// Nothing: u = −K x (the paper's).
    #[default]
    None,
    /// The rear wheels' road, from the front wheels' (τ = (l_f + l_r)/v earlier).
    Wheelbase,
    /// The road `preview_ahead_s` ahead of the front axle too (a camera or lidar).
    Ahead,
}

impl PreviewMode {
    pub fn is_none(&self) -> bool {
        *self == PreviewMode::None
    }
    pub fn name(self) -> &'static str {
        match self {
            PreviewMode::None => "none",
            PreviewMode::Wheelbase => "wheelbase",
            PreviewMode::Ahead => "ahead",
        }
    }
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

/// Top-level tables of a run's file that belong to the searches (`[ga]`, `[pareto]`), not to
/// the model: the coordinator parses them, a worker reads past them.
pub const SEARCH_SECTIONS: &[&str] = &["ga", "pareto"];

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
    /// unparsed for their owner, everything else must belong to the model. The document is
    /// layered on the embedded defaults: it need only hold what it changes (`[vehicle] m_s =
    /// 1500.0` alone is a valid file), and a key the defaults do not have is still an error.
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
        let mut merged: toml::Table = DEFAULT_CONFIG
            .parse()
            .expect("the embedded defaults are valid TOML");
        layer(&mut merged, table);
        let cfg: Config =
            serde_path_to_error::deserialize(toml::Value::Table(merged)).map_err(|e| {
                let path = e.path().to_string();
                let inner = one_line(&e.inner().to_string());
                // A section that resolves its own fields (`[fitness]`) names them itself.
                if inner.starts_with("config field `") {
                    ConfigError(inner)
                } else {
                    ConfigError(format!("config field `{path}`: {inner}"))
                }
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
        // The sensing only defines the fitness of an LQG run (and an LQR config hashes as it
        // always did).
        let sensing = (!c.control.controller.is_lqr()).then_some(&c.sensing);
        let mut json = serde_json::to_vec(&(
            &c.vehicle,
            &c.motor,
            &c.road,
            &c.scenario,
            &c.control,
            &c.evaluator,
            &c.fitness,
            &c.actuator,
            &c.conditions,
        ))
        .expect("serialisable");
        if let Some(s) = sensing {
            json.extend(serde_json::to_vec(s).expect("serialisable"));
        }
        // Uncertainty samples define the fitness only when they enter it.
        if !c.uncertainty.is_empty() && c.uncertainty.usage != UncertaintyUse::Check {
            json.extend(serde_json::to_vec(&c.uncertainty).expect("serialisable"));
        }
        Sha256::digest(&json).into()
    }

    /// The numbers of `[vehicle]` and `[motor]` by name: what `[uncertainty]` can scale.
    pub fn parameter_names(&self) -> Vec<String> {
        let mut out = Vec::new();
        for v in [
            serde_json::to_value(&self.vehicle).expect("serialisable"),
            serde_json::to_value(&self.motor).expect("serialisable"),
        ] {
            if let serde_json::Value::Object(m) = v {
                out.extend(m.into_iter().filter(|(_, x)| x.is_f64()).map(|(k, _)| k));
            }
        }
        out
    }

    /// Road roughness G_d(n_0) in m³, from the explicit value or the ISO 8608 class.
    pub fn g_d_n0(&self) -> f64 {
        match self.road.g_d_n0 {
            Some(v) => v,
            None => iso8608_class(&self.road.class).expect("validated"),
        }
    }
}

/// Lays `over` on `base`: tables merge key by key, every other value (numbers, strings,
/// arrays) replaces the one below it.
pub fn layer(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => layer(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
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
    fn tuned_knobs_are_checked_and_only_for_lqg() {
        let lqg = "[control]\ncontroller = \"lqg\"\n[sensing]\n";
        let ok = Config::from_toml_str(&format!("{lqg}tune = [\"input_noise\"]")).unwrap();
        assert_eq!(ok.sensing.tune, vec![Knob::InputNoise]);
        assert_ne!(
            ok.model_hash(),
            Config::from_toml_str(lqg).unwrap().model_hash()
        );
        let e = Config::from_toml_str("[sensing]\ntune = [\"input_noise\"]")
            .unwrap_err()
            .0;
        assert!(e.contains("sensing.tune") && e.contains("lqg"), "{e}");
        let e = Config::from_toml_str(&format!(
            "{lqg}tune = [\"process_noise\", \"process_noise\"]"
        ))
        .unwrap_err()
        .0;
        assert!(e.contains("sensing.tune[1]") && e.contains("twice"), "{e}");
        let e = Config::from_toml_str(&format!("{lqg}tune = [\"sensor_noise\"]"))
            .unwrap_err()
            .0;
        assert!(e.contains("sensing.tune"), "{e}");
        let e = Config::from_toml_str(&format!(
            "{lqg}tune_bounds = {{ input_noise = [100.0, 10.0] }}"
        ))
        .unwrap_err()
        .0;
        assert!(
            e.contains("sensing.tune_bounds.input_noise") && e.contains("lo < hi"),
            "{e}"
        );
        // The tuned values of a design go where the configured ones were.
        let s = ok.sensing.with_tuned(&[42.0]);
        assert_eq!(
            (s.input_noise, s.process_noise),
            (42.0, ok.sensing.process_noise)
        );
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
    fn a_partial_file_is_layered_on_the_defaults() {
        let suv = "[vehicle]\nm_s = 1500.0\ni_x = 600.0\ni_y = 2400.0\nk_t = 300000.0\n\n[fitness]\nw = [2.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]\n";
        let c = Config::from_toml_str(suv).unwrap();
        let d = Config::default();
        assert_eq!(
            (c.vehicle.m_s, c.vehicle.i_x, c.vehicle.k_t),
            (1500.0, 600.0, 3.0e5)
        );
        assert_eq!(
            c.vehicle.m_t, d.vehicle.m_t,
            "untouched keys keep their defaults"
        );
        assert_eq!(c.fitness.w[0], 2.0);
        assert_eq!(c.fitness.c, d.fitness.c);
        assert_eq!(
            Config::from_toml_str("").unwrap(),
            d,
            "an empty file is the defaults"
        );
        // A typo is still refused, with the valid keys listed by serde.
        let e = Config::from_toml_str("[vehicle]\nms = 1500.0\n")
            .unwrap_err()
            .0;
        assert!(e.contains("ms") && e.contains("m_s"), "{e}");
        let e = Config::from_toml_str("[vehicel]\nm_s = 1500.0\n")
            .unwrap_err()
            .0;
        assert!(e.contains("vehicel"), "{e}");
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
