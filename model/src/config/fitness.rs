//! `[fitness]` and `[actuator]`: what a design is scored on and what its hardware may do.
//!
//! `w` and `c` are either the paper's list of 11 (index order of `OUTPUT_NAMES`) or a table
//! keyed by index name, which also reaches the four ISO 2631-1 comfort indices
//! (`COMFORT_NAMES`). A table starts from the defaults (1 and 1.2 for the 11, weight 0 and no
//! cap for the comfort indices), so `w = { comfort_av = 1.0, zs_acc = 0.0 }` changes two
//! values. A fitness that leaves the comfort indices at their defaults is written back as the
//! two lists, so its text and its hash are those of the paper's configuration.

use super::{Aggregate, ConfigError, N_OUT};
use crate::comfort::COMFORT_NAMES;
use crate::model::OUTPUT_NAMES;
use serde::de::{MapAccess, SeqAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::collections::BTreeMap;

/// Number of comfort indices that can be weighted and capped.
pub const N_COMFORT: usize = COMFORT_NAMES.len();

/// How an infeasible candidate is ranked.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Penalty {
    /// The paper: a fitness worse than any feasible one, growing with the violation.
    Paper,
    /// Deb's feasibility rules: feasible beats infeasible; among infeasible, less violation wins.
    Deb,
}

/// The weights and caps of the fitness (SPEC §6, §13): H = Σ w_j ratio_j over the 11 indices
/// and the comfort indices; ratio_j ≤ c_j for feasibility (c = ∞: no cap).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "RawFitness", into = "RawFitness")]
pub struct Fitness {
    pub w: [f64; N_OUT],
    pub c: [f64; N_OUT],
    /// Weights of the comfort indices (`COMFORT_NAMES` order), default 0.
    pub w_comfort: [f64; N_COMFORT],
    /// Caps of the comfort indices, default +∞ (no cap).
    pub c_comfort: [f64; N_COMFORT],
    pub penalty: Penalty,
    pub w_min: f64,
    pub w_max: f64,
    /// How the conditions' H_c combine (SPEC §9.2).
    pub aggregate: Aggregate,
    /// kg on board of the plant the gain is designed on (SPEC §9.2).
    pub design_payload: f64,
    /// The multiloop disk margin α every condition must reach (docs/model.md §14; 0 = off).
    pub min_disk_margin: f64,
}

impl Fitness {
    /// H of the passive suspension: every ratio is 1, so Σ w_j over all weighted indices.
    pub fn passive_h(&self) -> f64 {
        self.w.iter().sum::<f64>() + self.w_comfort.iter().sum::<f64>()
    }

    /// Every index the fitness can see, with its cap: the 11, then the comfort indices
    /// (an uncapped one has c = ∞).
    pub fn indexed<'a>(
        &self,
        ratios: &'a [f64; N_OUT],
        comfort_ratios: &'a [f64; N_COMFORT],
    ) -> Vec<(&'static str, f64, f64)> {
        OUTPUT_NAMES
            .iter()
            .zip(ratios.iter().zip(&self.c))
            .chain(
                COMFORT_NAMES
                    .iter()
                    .zip(comfort_ratios.iter().zip(&self.c_comfort)),
            )
            .map(|(n, (r, c))| (*n, *r, *c))
            .collect()
    }

    /// Whether the comfort indices enter the fitness at all.
    pub fn uses_comfort(&self) -> bool {
        self.w_comfort.iter().any(|w| *w != 0.0) || self.c_comfort.iter().any(|c| c.is_finite())
    }
}

/// Defaults of a table-form `w` / `c`.
const W_DEFAULT: f64 = 1.0;
const C_DEFAULT: f64 = 1.2;

/// `w` or `c` as written.
#[derive(Debug, Clone, PartialEq)]
enum PerIndex {
    List(Vec<f64>),
    Named(BTreeMap<String, f64>),
}

impl Serialize for PerIndex {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            PerIndex::List(v) => v.serialize(s),
            PerIndex::Named(m) => m.serialize(s),
        }
    }
}

impl<'de> Deserialize<'de> for PerIndex {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = PerIndex;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                write!(
                    f,
                    "a list of {N_OUT} numbers or a table keyed by index name (e.g. \
                     {{ comfort_av = 1.0 }})"
                )
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut a: A) -> Result<PerIndex, A::Error> {
                let mut v = Vec::new();
                while let Some(x) = a.next_element::<f64>()? {
                    v.push(x);
                }
                Ok(PerIndex::List(v))
            }
            fn visit_map<A: MapAccess<'de>>(self, mut a: A) -> Result<PerIndex, A::Error> {
                let mut m = BTreeMap::new();
                while let Some((k, x)) = a.next_entry::<String, f64>()? {
                    m.insert(k, x);
                }
                Ok(PerIndex::Named(m))
            }
        }
        d.deserialize_any(V)
    }
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFitness {
    w: PerIndex,
    c: PerIndex,
    penalty: Penalty,
    w_min: f64,
    w_max: f64,
    #[serde(default)]
    aggregate: Aggregate,
    #[serde(default)]
    design_payload: f64,
    /// Left out at 0, so that a config without it keeps its text and hash.
    #[serde(default, skip_serializing_if = "is_zero")]
    min_disk_margin: f64,
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

/// Resolves one `w`/`c` to the 11 and the comfort values.
fn resolve(
    field: &str,
    v: &PerIndex,
    default: f64,
    comfort_default: f64,
) -> Result<([f64; N_OUT], [f64; N_COMFORT]), ConfigError> {
    let mut out = ([default; N_OUT], [comfort_default; N_COMFORT]);
    match v {
        PerIndex::List(l) => {
            out.0 = l.as_slice().try_into().map_err(|_| {
                ConfigError(format!(
                    "config field `fitness.{field}`: a list needs {N_OUT} values (order {}), got \
                     {}; name the comfort indices in a table, e.g. {field} = {{ comfort_av = ... }}",
                    OUTPUT_NAMES.join(" "),
                    l.len()
                ))
            })?;
        }
        PerIndex::Named(m) => {
            for (name, x) in m {
                if let Some(j) = OUTPUT_NAMES.iter().position(|n| n == name) {
                    out.0[j] = *x;
                } else if let Some(j) = COMFORT_NAMES.iter().position(|n| n == name) {
                    out.1[j] = *x;
                } else {
                    return Err(ConfigError(format!(
                        "config field `fitness.{field}.{name}`: unknown index (the indices are {} \
                         and {})",
                        OUTPUT_NAMES.join(" "),
                        COMFORT_NAMES.join(" ")
                    )));
                }
            }
        }
    }
    Ok(out)
}

impl TryFrom<RawFitness> for Fitness {
    type Error = ConfigError;
    fn try_from(r: RawFitness) -> Result<Self, ConfigError> {
        let (w, w_comfort) = resolve("w", &r.w, W_DEFAULT, 0.0)?;
        let (c, c_comfort) = resolve("c", &r.c, C_DEFAULT, f64::INFINITY)?;
        Ok(Fitness {
            w,
            c,
            w_comfort,
            c_comfort,
            penalty: r.penalty,
            w_min: r.w_min,
            w_max: r.w_max,
            aggregate: r.aggregate,
            design_payload: r.design_payload,
            min_disk_margin: r.min_disk_margin,
        })
    }
}

impl From<Fitness> for RawFitness {
    fn from(f: Fitness) -> Self {
        let (w, c) = if f.uses_comfort() {
            let named = |a: &[f64; N_OUT], b: &[f64; N_COMFORT]| {
                PerIndex::Named(
                    OUTPUT_NAMES
                        .iter()
                        .zip(a)
                        .chain(COMFORT_NAMES.iter().zip(b))
                        .map(|(n, x)| ((*n).to_owned(), *x))
                        .collect(),
                )
            };
            (named(&f.w, &f.w_comfort), named(&f.c, &f.c_comfort))
        } else {
            (PerIndex::List(f.w.to_vec()), PerIndex::List(f.c.to_vec()))
        };
        RawFitness {
            w,
            c,
            penalty: f.penalty,
            w_min: f.w_min,
            w_max: f.w_max,
            aggregate: f.aggregate,
            design_payload: f.design_payload,
            min_disk_margin: f.min_disk_margin,
        }
    }
}

/// `[actuator]` (SPEC §10.2–10.3): limits on what a design asks of its actuators (0 = no
/// limit), saturation in the time domain, and a first-order actuator bandwidth (0 = ideal).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Actuator {
    /// N, on each corner's force RMS σ_F.
    pub f_rms_max: f64,
    /// N, on each corner's 3σ_F (stationary) or max |F_u| (time domain).
    pub f_peak_max: f64,
    /// N/s, on each corner's force-rate RMS.
    pub rate_rms_max: f64,
    /// W, on Σ_i P_pos,i (the power drawn without energy recovery).
    pub power_max: f64,
    /// Time domain only: the applied force is clip(F_cmd, ±f_sat).
    pub saturate: bool,
    /// N.
    pub f_sat: f64,
    /// Hz; 0 = ideal force source.
    pub bandwidth_hz: f64,
}

impl Default for Actuator {
    fn default() -> Self {
        Actuator {
            f_rms_max: 0.0,
            f_peak_max: 0.0,
            rate_rms_max: 0.0,
            power_max: 0.0,
            saturate: false,
            f_sat: 0.0,
            bandwidth_hz: 0.0,
        }
    }
}

impl Actuator {
    /// Whether a limit needs the force rate or the power, which cost an extra response pass.
    pub fn needs_sheet(&self) -> bool {
        self.rate_rms_max > 0.0 || self.power_max > 0.0
    }
    pub fn is_default(&self) -> bool {
        *self == Actuator::default()
    }
}
