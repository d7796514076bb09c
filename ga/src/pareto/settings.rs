//! The `[pareto]` section: what a user configures (`default_pareto.toml` holds the defaults),
//! and the settings derived from it and the weight box. The objective groups stay names here:
//! which index a name means is the model's business, resolved by the caller.

use crate::batch::{GeneBox, MAX_EXTRA};
use crate::settings::{GaConfigError, MAX_POPULATION};
use crate::tie::WeightTie;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The commented default `[pareto]` section, appended to the defaults by `hmas config`.
pub const DEFAULT_PARETO: &str = include_str!("../default_pareto.toml");

/// The `[pareto]` section as configured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParetoConfig {
    pub population: usize,
    pub generations: usize,
    pub seed: u64,
    pub seed_bryson: bool,
    pub seed_decades: u32,
    pub crossover: f64,
    pub eta_c: f64,
    pub mutation: f64,
    pub eta_m: f64,
    pub objectives: Vec<Vec<String>>,
    #[serde(default)]
    pub names: Vec<String>,
    #[serde(default)]
    pub reference: BTreeMap<String, f64>,
}

fn defaults_table() -> toml::Table {
    let t: toml::Table = DEFAULT_PARETO
        .parse()
        .expect("the embedded [pareto] is valid TOML");
    match t.get("pareto") {
        Some(toml::Value::Table(p)) => p.clone(),
        _ => unreachable!("the embedded defaults have [pareto]"),
    }
}

impl Default for ParetoConfig {
    fn default() -> Self {
        let p: ParetoConfig = toml::Value::Table(defaults_table())
            .try_into()
            .expect("the embedded [pareto] is valid");
        p.validate().expect("the embedded [pareto] is valid");
        p
    }
}

impl ParetoConfig {
    /// The `[pareto]` table of a config file (`None`: the defaults), layered on the defaults.
    /// A table that gives its own `objectives` drops the default `names`, which name the
    /// default groups.
    pub fn from_table(table: Option<&toml::Value>) -> Result<Self, GaConfigError> {
        let mut merged = defaults_table();
        match table {
            None => {}
            Some(toml::Value::Table(t)) => {
                if t.contains_key("objectives") && !t.contains_key("names") {
                    merged.remove("names");
                }
                for (k, x) in t {
                    merged.insert(k.clone(), x.clone());
                }
            }
            Some(other) => {
                return Err(GaConfigError(format!(
                    "config field `pareto` = {other}: must be a table ([pareto])"
                )))
            }
        }
        let p: ParetoConfig = serde_path_to_error::deserialize(toml::Value::Table(merged))
            .map_err(|e| {
                let inner = e.inner().to_string();
                GaConfigError(format!(
                    "config field `pareto.{}`: {}",
                    e.path(),
                    inner.split_whitespace().collect::<Vec<_>>().join(" ")
                ))
            })?;
        p.validate()?;
        Ok(p)
    }

    /// Checks the numbers and the shape of the groups (not what the names mean).
    pub fn validate(&self) -> Result<(), GaConfigError> {
        let err = |m: String| Err(GaConfigError(m));
        if !(4..=MAX_POPULATION).contains(&self.population) || !self.population.is_multiple_of(2) {
            return err(format!(
                "config field `pareto.population` = {}: must be an even number in 4..={MAX_POPULATION}",
                self.population
            ));
        }
        if self.generations < 1 {
            return err("config field `pareto.generations` = 0: must be at least 1".into());
        }
        if self.seed_decades > 15 {
            return err(format!(
                "config field `pareto.seed_decades` = {}: must be in 0..=15 (decades of weight)",
                self.seed_decades
            ));
        }
        if (self.population as u64)
            .checked_mul(self.generations as u64)
            .is_none()
        {
            return err("config fields `pareto.population` × `pareto.generations`: the evaluation budget overflows".into());
        }
        for (name, v) in [("crossover", self.crossover), ("mutation", self.mutation)] {
            if !(v.is_finite() && (0.0..=1.0).contains(&v)) {
                return err(format!(
                    "config field `pareto.{name}` = {v}: must be a probability in [0, 1]"
                ));
            }
        }
        for (name, v) in [("eta_c", self.eta_c), ("eta_m", self.eta_m)] {
            if !(v.is_finite() && (0.0..=1000.0).contains(&v)) {
                return err(format!(
                    "config field `pareto.{name}` = {v}: must be a distribution index in [0, 1000]"
                ));
            }
        }
        if !(2..=6).contains(&self.objectives.len()) {
            return err(format!(
                "config field `pareto.objectives` has {} group(s): give 2 to 6 groups of index names",
                self.objectives.len()
            ));
        }
        if let Some(k) = self.objectives.iter().position(|g| g.is_empty()) {
            return err(format!(
                "config field `pareto.objectives[{k}]` is empty: list at least one index name"
            ));
        }
        if !self.names.is_empty() && self.names.len() != self.objectives.len() {
            return err(format!(
                "config field `pareto.names` has {} name(s) for {} objective groups: give one per group, or none",
                self.names.len(),
                self.objectives.len()
            ));
        }
        let names = self.objective_names();
        for (i, n) in names.iter().enumerate() {
            if names[..i].contains(n) {
                return err(format!(
                    "config field `pareto.names`: `{n}` names two objectives"
                ));
            }
        }
        for (k, v) in &self.reference {
            if !names.contains(k) {
                return err(format!(
                    "config field `pareto.reference.{k}`: no objective is called `{k}` (the objectives are {})",
                    names.join(", ")
                ));
            }
            if !(v.is_finite() && *v > 0.0) {
                return err(format!(
                    "config field `pareto.reference.{k}` = {v}: must be a finite number > 0"
                ));
            }
        }
        Ok(())
    }

    /// The objectives' names: the configured ones, else a group's single index name or its
    /// names joined by "+".
    pub fn objective_names(&self) -> Vec<String> {
        if !self.names.is_empty() {
            return self.names.clone();
        }
        self.objectives.iter().map(|g| g.join("+")).collect()
    }
}

/// The search settings: `[pareto]` over the weight box, with what follows from them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParetoSettings {
    pub pareto: ParetoConfig,
    /// The box of the searched variables: log10 of [w_min, w_max].
    pub lo: f64,
    pub hi: f64,
    /// Polynomial-mutation probability per variable (`mutation`, 0 resolved to 1/n, n the
    /// number of variables).
    pub mutation_rate: f64,
    /// The boxes (log10) of the design variables after the 15 weights; empty for a search of
    /// the weights alone.
    pub extra: Vec<GeneBox>,
    /// The weights searched as one variable (`[ga] tie_left_right`, shared with the GA): a
    /// design holds one variable per free weight, then the extra ones.
    pub tie: WeightTie,
}

impl ParetoSettings {
    pub fn new(p: &ParetoConfig, w_min: f64, w_max: f64) -> Self {
        Self::with_extra(p, w_min, w_max, Vec::new())
    }

    /// The same with extra design variables of boxes `extra` after the weights.
    pub fn with_extra(p: &ParetoConfig, w_min: f64, w_max: f64, extra: Vec<GeneBox>) -> Self {
        assert!(
            extra.len() <= MAX_EXTRA,
            "at most {MAX_EXTRA} extra variables"
        );
        let mut s = ParetoSettings {
            pareto: p.clone(),
            lo: w_min.log10(),
            hi: w_max.log10(),
            mutation_rate: 0.0,
            extra,
            tie: WeightTie::none(),
        };
        s.mutation_rate = s.default_mutation_rate();
        s
    }

    /// The same with the weights of `tie` searched as one variable each (the default
    /// mutation probability 1/n counts the free variables).
    pub fn with_tie(mut self, tie: WeightTie) -> Self {
        self.tie = tie;
        self.mutation_rate = self.default_mutation_rate();
        self
    }

    fn default_mutation_rate(&self) -> f64 {
        if self.pareto.mutation > 0.0 {
            self.pareto.mutation
        } else {
            1.0 / self.n_genes() as f64
        }
    }

    /// Variables per design: the free log-weights (15, less one per tied pair) and the extra
    /// ones.
    pub fn n_genes(&self) -> usize {
        self.n_weight_genes() + self.extra.len()
    }

    /// Variables of the weights.
    pub fn n_weight_genes(&self) -> usize {
        self.tie.n_free()
    }

    /// The box (log10) of variable `i`.
    pub fn bounds(&self, i: usize) -> (f64, f64) {
        match i.checked_sub(self.n_weight_genes()) {
            None => (self.lo, self.hi),
            Some(j) => (self.extra[j].lo, self.extra[j].hi),
        }
    }

    /// Population × generations.
    pub fn budget(&self) -> u64 {
        self.pareto.population as u64 * self.pareto.generations as u64
    }

    /// More (or fewer) generations; refused with the reason when `[pareto]` would not validate.
    pub fn set_generations(&mut self, generations: usize) -> Result<(), GaConfigError> {
        let mut p = self.pareto.clone();
        p.generations = generations;
        p.validate()?;
        self.pareto = p;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_and_errors_that_name_the_field() {
        let p = ParetoConfig::default();
        assert_eq!((p.population, p.generations), (100, 200));
        assert_eq!(p.objective_names(), ["comfort", "motor", "road_holding"]);
        let t: toml::Value = toml::from_str::<toml::Table>(
            "objectives = [[\"zs_acc\"], [\"force\"]]\nreference = { force = 1.0 }",
        )
        .unwrap()
        .into();
        let q = ParetoConfig::from_table(Some(&t)).unwrap();
        assert_eq!(q.objective_names(), ["zs_acc", "force"]);
        let t: toml::Value = toml::from_str::<toml::Table>("population = 7")
            .unwrap()
            .into();
        let e = ParetoConfig::from_table(Some(&t)).unwrap_err().0;
        assert!(e.contains("pareto.population") && e.contains("even"), "{e}");
        let t: toml::Value = toml::from_str::<toml::Table>("reference = { comfrot = 1.0 }")
            .unwrap()
            .into();
        let e = ParetoConfig::from_table(Some(&t)).unwrap_err().0;
        assert!(e.contains("comfrot") && e.contains("comfort"), "{e}");
        let t: toml::Value = toml::from_str::<toml::Table>("objectives = [[\"zs_acc\"]]")
            .unwrap()
            .into();
        let e = ParetoConfig::from_table(Some(&t)).unwrap_err().0;
        assert!(e.contains("1 group"), "{e}");
    }
}
