//! The objectives of the Pareto search (SPEC §12): groups of index names, each objective the
//! mean of its group's ratios to passive, or `force`, the mean actuator force RMS over the
//! corners in kN; and the hypervolume's reference point, from the caps of each group's
//! indices unless configured.

use crate::comfort::COMFORT_NAMES;
use crate::config::{Fitness, N_OUT};
use crate::control::Weights;
use crate::evaluator::Outcome;
use crate::model::OUTPUT_NAMES;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The name of the force objective.
pub const FORCE: &str = "force";

/// What one objective averages.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Group {
    /// Mean of these indices' ratios to passive: 0..11 the paper's indices (`OUTPUT_NAMES`),
    /// 11.. the ISO 2631-1 ones (`COMFORT_NAMES`).
    Ratios(Vec<usize>),
    /// Mean of the four actuator force RMS values, kN.
    Force,
}

/// The resolved objectives of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectiveSpec {
    pub names: Vec<String>,
    pub groups: Vec<Group>,
    /// The hypervolume's reference point, one value per objective.
    pub reference: Vec<f64>,
}

impl ObjectiveSpec {
    /// Resolves groups of index names against the model's indices and the caps `c`; the error
    /// names the unknown index or the objective that needs a `reference`.
    pub fn resolve(
        groups: &[Vec<String>],
        names: &[String],
        reference: &BTreeMap<String, f64>,
        fitness: &Fitness,
    ) -> Result<Self, String> {
        let cap = |j: usize| {
            if j < N_OUT {
                fitness.c[j]
            } else {
                fitness.c_comfort[j - N_OUT]
            }
        };
        let mut out = ObjectiveSpec {
            names: names.to_vec(),
            groups: Vec::new(),
            reference: Vec::new(),
        };
        for (k, g) in groups.iter().enumerate() {
            let name = &names[k];
            let group = if g.iter().any(|n| n == FORCE) {
                if g.len() != 1 {
                    return Err(format!(
                        "config field `pareto.objectives[{k}]`: `force` (kN) cannot be averaged \
                         with ratios; give it a group of its own"
                    ));
                }
                Group::Force
            } else {
                let mut idx = Vec::new();
                for n in g {
                    let j = OUTPUT_NAMES
                        .iter()
                        .chain(&COMFORT_NAMES)
                        .position(|o| o == n)
                        .ok_or_else(|| {
                            format!(
                                "config field `pareto.objectives[{k}]`: unknown index `{n}` (the \
                                 indices are {} {}, and `force`)",
                                OUTPUT_NAMES.join(" "),
                                COMFORT_NAMES.join(" ")
                            )
                        })?;
                    if idx.contains(&j) {
                        return Err(format!(
                            "config field `pareto.objectives[{k}]`: `{n}` is listed twice"
                        ));
                    }
                    idx.push(j);
                }
                Group::Ratios(idx)
            };
            let r = match (reference.get(name), &group) {
                (Some(r), _) => *r,
                (None, Group::Ratios(idx)) => idx.iter().map(|&j| cap(j)).fold(0.0, f64::max),
                (None, Group::Force) => {
                    return Err(format!(
                        "the objective `{name}` (actuator force, kN) has no cap to take a \
                         hypervolume reference from: set `pareto.reference = {{ {name} = ... }}`"
                    ))
                }
            };
            if !(r.is_finite() && r > 0.0) {
                return Err(format!(
                    "the objective `{name}` has no finite reference point ({r}): set \
                     `pareto.reference = {{ {name} = ... }}`"
                ));
            }
            out.groups.push(group);
            out.reference.push(r);
        }
        Ok(out)
    }

    /// Starting designs around `bryson` (the "LQR without GA" weights): Bryson itself, then for
    /// each ratio objective its group's output weights raised by 1, 2, …, `decades` decades.
    /// Bryson's design is infeasible with the default caps (z̈_s 1.23× passive), so alone it
    /// is soon dominated by the first feasible designs and lost; the raised variants point the
    /// search at each objective's end of the front, and some of them are feasible.
    pub fn seeds(&self, bryson: &Weights, decades: u32) -> Vec<Weights> {
        let mut out = vec![*bryson];
        for g in &self.groups {
            if let Group::Ratios(idx) = g {
                // An ISO index has no weight of its own: raise those of the motions it weighs.
                let mut q: Vec<usize> = idx
                    .iter()
                    .flat_map(|&j| match j {
                        j if j < N_OUT => vec![j],
                        j if j == N_OUT + 3 => vec![0, 9, 10],
                        j => vec![crate::comfort::WEIGHTED[j - N_OUT].0],
                    })
                    .collect();
                q.sort_unstable();
                q.dedup();
                for k in 1..=decades {
                    let mut w = *bryson;
                    for &j in &q {
                        w[j] *= crate::math::pow(10.0, f64::from(k));
                    }
                    out.push(w);
                }
            }
        }
        out
    }

    /// The objectives of an outcome (NaN for a failed evaluation).
    pub fn objectives(&self, o: &Outcome) -> Vec<f64> {
        self.groups
            .iter()
            .map(|g| match g {
                Group::Ratios(idx) => {
                    idx.iter()
                        .map(|&j| {
                            if j < N_OUT {
                                o.ratios[j]
                            } else {
                                o.comfort_ratios[j - N_OUT]
                            }
                        })
                        .sum::<f64>()
                        / idx.len() as f64
                }
                Group::Force => o.force_rms.iter().sum::<f64>() / o.force_rms.len() as f64 / 1e3,
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::evaluator::Evaluator;

    fn s(v: &[&str]) -> Vec<String> {
        v.iter().map(|x| x.to_string()).collect()
    }

    #[test]
    fn objectives_are_group_means_and_references_come_from_the_caps() {
        let mut cfg = Config::default();
        cfg.fitness.c[1] = 1.5;
        let groups = vec![s(&["zs_acc"]), s(&["e1", "e2", "e3", "e4"]), s(&["force"])];
        let names = s(&["comfort", "motor", "force"]);
        let mut refs = BTreeMap::new();
        let e = ObjectiveSpec::resolve(&groups, &names, &refs, &cfg.fitness).unwrap_err();
        assert!(e.contains("pareto.reference") && e.contains("force"), "{e}");
        refs.insert("force".to_string(), 1.0);
        let spec = ObjectiveSpec::resolve(&groups, &names, &refs, &cfg.fitness).unwrap();
        assert_eq!(spec.reference, vec![1.2, 1.5, 1.0]);
        let ev = Evaluator::from_config(&cfg).unwrap();
        let o = ev.evaluate(&[1.0; 15]);
        let f = spec.objectives(&o);
        assert_eq!(f[0], o.ratios[0]);
        assert_eq!(
            f[1],
            (o.ratios[1] + o.ratios[2] + o.ratios[3] + o.ratios[4]) / 4.0
        );
        assert_eq!(f[2], o.force_rms.iter().sum::<f64>() / 4e3);
        let bad = vec![s(&["zs_acc"]), s(&["e5"])];
        let e = ObjectiveSpec::resolve(&bad, &s(&["a", "b"]), &refs, &cfg.fitness).unwrap_err();
        assert!(e.contains("unknown index `e5`"), "{e}");
        // Seeds: Bryson, then each ratio group raised by 1..=2 decades (force has no q).
        let seeds = spec.seeds(&[1.0; 15], 2);
        assert_eq!(seeds.len(), 1 + 2 * 2);
        assert_eq!(seeds[1][0], 10.0);
        assert_eq!(seeds[2][0], 100.0);
        assert_eq!(&seeds[3][1..5], &[10.0; 4]);
        assert_eq!(seeds[3].iter().filter(|w| **w != 1.0).count(), 4);
        let mixed = vec![s(&["zs_acc", "force"]), s(&["e1"])];
        let e = ObjectiveSpec::resolve(&mixed, &s(&["a", "b"]), &refs, &cfg.fitness).unwrap_err();
        assert!(e.contains("group of its own"), "{e}");
        // An ISO index: its ratio, a reference from its cap (none by default), seeds that
        // raise the weights of the motions it weighs.
        let iso = vec![s(&["comfort_av"]), s(&["fd1"])];
        let e = ObjectiveSpec::resolve(&iso, &s(&["av", "fd"]), &refs, &cfg.fitness).unwrap_err();
        assert!(e.contains("no finite reference") && e.contains("av"), "{e}");
        cfg.fitness.c_comfort[3] = 1.1;
        let spec = ObjectiveSpec::resolve(&iso, &s(&["av", "fd"]), &refs, &cfg.fitness).unwrap();
        assert_eq!(spec.reference, vec![1.1, 1.2]);
        assert_eq!(spec.objectives(&o)[0], o.comfort_ratios[3]);
        let seeds = spec.seeds(&[1.0; 15], 1);
        assert_eq!(seeds[1].iter().filter(|w| **w == 10.0).count(), 3);
        assert_eq!((seeds[1][0], seeds[1][9], seeds[1][10]), (10.0, 10.0, 10.0));
    }
}
