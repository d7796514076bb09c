//! `[uncertainty]` (docs/model.md §11f): relative half-ranges of named parameters, how many
//! samples cover them, and what a sample that fails does to the fitness.
//!
//! ```toml
//! [uncertainty]
//! m_s = 0.2        # p = p₀ (1 + r ξ), ξ ∈ [−1, 1], 0 < r < 1
//! k_t = 0.1        # any [vehicle] or [motor] number by name, or k_e, actuator_gain
//! samples = 64     # Latin hypercube; with ≤ 4 ranges also the box's vertices
//! use = "check"    # "check" | "stability" | "margin"
//! ```

use super::ConfigError;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// What the samples do.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum UncertaintyUse {
    /// Reported only.
    #[default]
    Check,
    /// A design unstable in any sample is infeasible (each unstable sample adds 1 to the
    /// violation).
    Stability,
    /// `[fitness] min_disk_margin` must hold in every sample too.
    Margin,
}

impl UncertaintyUse {
    pub fn name(self) -> &'static str {
        match self {
            UncertaintyUse::Check => "check",
            UncertaintyUse::Stability => "stability",
            UncertaintyUse::Margin => "margin",
        }
    }
}

/// The parameters that are not fields of `[vehicle]` or `[motor]`.
pub const DERIVED: [&str; 2] = ["k_e", "actuator_gain"];

/// `[uncertainty]`; empty `ranges`: none.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(try_from = "BTreeMap<String, Raw>", into = "BTreeMap<String, Raw>")]
pub struct UncertaintyCfg {
    /// Parameter name → relative half-range r.
    pub ranges: BTreeMap<String, f64>,
    /// Latin-hypercube samples (besides the nominal plant and the vertices).
    pub samples: usize,
    pub usage: UncertaintyUse,
}

/// One value of the table as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Raw {
    Int(i64),
    Num(f64),
    Text(String),
}

impl TryFrom<BTreeMap<String, Raw>> for UncertaintyCfg {
    type Error = ConfigError;
    fn try_from(m: BTreeMap<String, Raw>) -> Result<Self, ConfigError> {
        let mut out = UncertaintyCfg {
            samples: 64,
            ..UncertaintyCfg::default()
        };
        for (k, v) in m {
            match (k.as_str(), v) {
                ("samples", Raw::Int(n)) if n >= 0 => out.samples = n as usize,
                ("samples", v) => {
                    return Err(ConfigError(format!(
                        "config field `uncertainty.samples` = {v:?}: a whole number of samples (e.g. 64)"
                    )))
                }
                ("use", Raw::Text(t)) => {
                    out.usage = match t.as_str() {
                        "check" => UncertaintyUse::Check,
                        "stability" => UncertaintyUse::Stability,
                        "margin" => UncertaintyUse::Margin,
                        _ => {
                            return Err(ConfigError(format!(
                                "config field `uncertainty.use` = \"{t}\": one of \"check\", \"stability\", \"margin\""
                            )))
                        }
                    }
                }
                (name, Raw::Num(r)) => {
                    out.ranges.insert(name.to_string(), r);
                }
                (name, Raw::Int(r)) => {
                    out.ranges.insert(name.to_string(), r as f64);
                }
                (name, Raw::Text(t)) => {
                    return Err(ConfigError(format!(
                        "config field `uncertainty.{name}` = \"{t}\": a relative half-range r in (0, 1), e.g. {name} = 0.2"
                    )))
                }
            }
        }
        Ok(out)
    }
}

impl From<UncertaintyCfg> for BTreeMap<String, Raw> {
    fn from(u: UncertaintyCfg) -> Self {
        let mut m: BTreeMap<String, Raw> = u
            .ranges
            .into_iter()
            .map(|(k, r)| (k, Raw::Num(r)))
            .collect();
        m.insert("samples".into(), Raw::Int(u.samples as i64));
        m.insert("use".into(), Raw::Text(u.usage.name().into()));
        m
    }
}

impl UncertaintyCfg {
    pub fn is_empty(&self) -> bool {
        self.ranges.is_empty()
    }

    /// Names, ranges and sample count: `known` are the `[vehicle]` and `[motor]` numbers.
    pub fn validate(&self, known: &[String]) -> Result<(), ConfigError> {
        for (name, r) in &self.ranges {
            if !known.iter().any(|k| k == name) && !DERIVED.contains(&name.as_str()) {
                return Err(ConfigError(format!(
                    "config field `uncertainty.{name}`: not a parameter (any number of [vehicle] or \
                     [motor] by name, or {}): {}",
                    DERIVED.join(", "),
                    known.join(" ")
                )));
            }
            if !(r.is_finite() && *r > 0.0 && *r < 1.0) {
                return Err(ConfigError(format!(
                    "config field `uncertainty.{name}` = {r}: a relative half-range in (0, 1) \
                     (0.2 is ±20 %; a unit slip such as 20 for 20 % would make the parameter \
                     negative)"
                )));
            }
        }
        if !self.ranges.is_empty() && !(1..=1024).contains(&self.samples) {
            return Err(ConfigError(format!(
                "config field `uncertainty.samples` = {}: 1 to 1024",
                self.samples
            )));
        }
        Ok(())
    }
}
