//! The `[ga]` section: what a user configures, its defaults (`default_ga.toml`, the single
//! source of them) and the settings derived from it and the weight box.

use crate::batch::{GeneBox, Point, WeightSet, MAX_EXTRA, N_WEIGHTS};
use crate::search::Genome;
use crate::tie::WeightTie;
use serde::{Deserialize, Serialize};

/// The commented default `[ga]` section, appended to the model's defaults by `hmas config`.
pub const DEFAULT_GA: &str = include_str!("default_ga.toml");

/// Chromosome encoding of a weight.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Encoding {
    Log10,
    Linear,
}

/// The `[ga]` section as configured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GaConfig {
    pub population: usize,
    pub generations: usize,
    pub bits: u32,
    pub encoding: Encoding,
    pub gray: bool,
    pub crossover: f64,
    pub mutation: f64,
    pub elites: usize,
    pub tournament: usize,
    pub seed: u64,
    pub seed_bryson: bool,
    pub memetic: bool,
    pub ls_every: usize,
    pub ls_budget: usize,
    pub ls_step: f64,
    pub ls_first: f64,
    /// Search each left corner's weights and their right mirrors as one variable, in the GA
    /// and the Pareto search alike (the pairs: the caller's [`WeightTie`]).
    pub tie_left_right: bool,
}

/// A `[ga]` value out of range: one line naming the field, the value and what is allowed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct GaConfigError(pub String);

impl Default for GaConfig {
    fn default() -> Self {
        let t: toml::Table = DEFAULT_GA.parse().expect("the embedded [ga] is valid TOML");
        let v = t
            .get("ga")
            .cloned()
            .expect("the embedded defaults have [ga]");
        let g: GaConfig = v.try_into().expect("the embedded [ga] is valid");
        g.validate().expect("the embedded [ga] is valid");
        g
    }
}

impl GaConfig {
    /// The `[ga]` table of a config file (`None`: the defaults). Unknown keys and bad values
    /// are errors naming the field.
    pub fn from_table(table: Option<&toml::Value>) -> Result<Self, GaConfigError> {
        let Some(v) = table else {
            return Ok(Self::default());
        };
        // Layered on the defaults: a `[ga]` table need only hold what it changes.
        let defaults: toml::Table = DEFAULT_GA.parse().expect("the embedded [ga] is valid TOML");
        let mut merged = match defaults.get("ga") {
            Some(toml::Value::Table(t)) => t.clone(),
            _ => unreachable!("the embedded defaults have [ga]"),
        };
        match v {
            toml::Value::Table(t) => {
                for (k, x) in t {
                    merged.insert(k.clone(), x.clone());
                }
            }
            other => {
                return Err(GaConfigError(format!(
                    "config field `ga` = {other}: must be a table ([ga])"
                )))
            }
        }
        let g: GaConfig =
            serde_path_to_error::deserialize(toml::Value::Table(merged)).map_err(|e| {
                let inner = e.inner().to_string();
                GaConfigError(format!(
                    "config field `ga.{}`: {}",
                    e.path(),
                    inner.split_whitespace().collect::<Vec<_>>().join(" ")
                ))
            })?;
        g.validate()?;
        Ok(g)
    }

    /// Checks every field; the message names the field, the value and the allowed range.
    /// The population is bounded so that one generation is one batch the wire can index (u32)
    /// and memory can hold.
    pub fn validate(&self) -> Result<(), GaConfigError> {
        let g = self;
        let err = |m: String| Err(GaConfigError(m));
        if g.population < 2 {
            return err(format!(
                "config field `ga.population` = {}: must be at least 2",
                g.population
            ));
        }
        if g.population > MAX_POPULATION {
            return err(format!(
                "config field `ga.population` = {}: must be at most {MAX_POPULATION}",
                g.population
            ));
        }
        if g.elites >= g.population {
            return err(format!(
                "config field `ga.elites` = {}: must be below ga.population = {}",
                g.elites, g.population
            ));
        }
        if !(2..=52).contains(&g.bits) {
            return err(format!(
                "config field `ga.bits` = {}: must be in 2..=52",
                g.bits
            ));
        }
        unit_interval("ga.crossover", g.crossover)?;
        if !(g.ls_step.is_finite() && g.ls_step > 0.0) {
            return err(format!(
                "config field `ga.ls_step` = {}: must be a finite number > 0 (decades)",
                g.ls_step
            ));
        }
        unit_interval("ga.ls_first", g.ls_first)?;
        if g.generations < 1 {
            return err("config field `ga.generations` = 0: must be at least 1".into());
        }
        if (g.population as u64)
            .checked_mul(g.generations as u64)
            .is_none()
        {
            return err(format!(
                "config fields `ga.population` × `ga.generations` = {} × {}: the evaluation \
                 budget overflows",
                g.population, g.generations
            ));
        }
        unit_interval("ga.mutation", g.mutation)?;
        if g.tournament < 1 || g.tournament > g.population {
            return err(format!(
                "config field `ga.tournament` = {}: must be in 1..=ga.population",
                g.tournament
            ));
        }
        Ok(())
    }
}

fn unit_interval(name: &str, v: f64) -> Result<(), GaConfigError> {
    if v.is_finite() && (0.0..=1.0).contains(&v) {
        Ok(())
    } else {
        Err(GaConfigError(format!(
            "config field `{name}` = {v}: must be a probability in [0, 1]"
        )))
    }
}

/// The largest population accepted.
pub const MAX_POPULATION: usize = 1_000_000;

/// Search settings: the `[ga]` section as configured, plus what follows from it and from the
/// weight box of `[fitness]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GaSettings {
    pub ga: GaConfig,
    /// Per-bit mutation probability (`ga.mutation`, with 0 resolved to 1/L).
    pub mutation_rate: f64,
    pub w_min: f64,
    pub w_max: f64,
    /// Total evaluation budget (population × generations).
    pub budget: u64,
    /// The boxes of the design variables after the 15 weights (at most [`MAX_EXTRA`]), always
    /// log10-coded; empty for a search of the weights alone.
    pub extra: Vec<GeneBox>,
    /// The weights searched as one gene ([`GaSettings::with_tie`]); a genome holds one gene
    /// per free weight, then the extra ones.
    pub tie: WeightTie,
}

impl GaSettings {
    /// The settings of `ga` over the weight box [w_min, w_max] (the fitness's `w_min`/`w_max`).
    pub fn new(ga: &GaConfig, w_min: f64, w_max: f64) -> Self {
        Self::with_extra(ga, w_min, w_max, Vec::new())
    }

    /// The same with extra design variables of boxes `extra` after the weights (at most
    /// [`MAX_EXTRA`]; the default mutation rate 1/L counts their bits too).
    pub fn with_extra(ga: &GaConfig, w_min: f64, w_max: f64, extra: Vec<GeneBox>) -> Self {
        assert!(extra.len() <= MAX_EXTRA, "at most {MAX_EXTRA} extra genes");
        let g = ga;
        let mut s = GaSettings {
            ga: g.clone(),
            mutation_rate: 0.0,
            w_min,
            w_max,
            budget: (g.population as u64).saturating_mul(g.generations as u64),
            extra,
            tie: WeightTie::none(),
        };
        s.mutation_rate = s.default_mutation_rate();
        s
    }

    /// The same with the weights of `tie` searched as one gene each (the default mutation
    /// rate 1/L counts the genes of the shorter chromosome).
    pub fn with_tie(mut self, tie: WeightTie) -> Self {
        self.tie = tie;
        self.mutation_rate = self.default_mutation_rate();
        self
    }

    /// `ga.mutation`, or 1/L for 0 (L: the chromosome's bits).
    fn default_mutation_rate(&self) -> f64 {
        if self.ga.mutation > 0.0 {
            self.ga.mutation
        } else {
            1.0 / (self.ga.bits as f64 * self.n_genes() as f64)
        }
    }

    /// Genes per genome: the free weights and the extra design variables.
    pub fn n_genes(&self) -> usize {
        self.n_weight_genes() + self.extra.len()
    }

    /// Genes of the weights: 15, less one per tied pair.
    pub fn n_weight_genes(&self) -> usize {
        self.tie.n_free()
    }

    /// More (or fewer) generations, with the budget that goes with them; refused with the
    /// reason when the `[ga]` section would not validate with them (e.g. 0, or a budget that
    /// overflows).
    pub fn set_generations(&mut self, generations: usize) -> Result<(), GaConfigError> {
        let mut ga = self.ga.clone();
        ga.generations = generations;
        ga.validate()?;
        self.ga = ga;
        self.budget = (self.ga.population as u64) * generations as u64;
        Ok(())
    }

    pub(crate) fn max_gene(&self) -> u64 {
        (1u64 << self.ga.bits) - 1
    }

    /// The weight of a gene.
    pub fn decode_gene(&self, gene: u64) -> f64 {
        let v = if self.ga.gray {
            gray_decode(gene)
        } else {
            gene
        };
        let x = v as f64 / self.max_gene() as f64;
        match self.ga.encoding {
            Encoding::Log10 => {
                let (a, b) = (self.w_min.log10(), self.w_max.log10());
                10f64.powf(a + x * (b - a)).clamp(self.w_min, self.w_max)
            }
            Encoding::Linear => self.w_min + x * (self.w_max - self.w_min),
        }
    }

    /// The value of extra gene `j` (log10-coded in its box).
    fn decode_extra(&self, j: usize, gene: u64) -> f64 {
        let b = self.extra[j];
        let x = self.value(gene) as f64 / self.max_gene() as f64;
        10f64
            .powf(b.lo + x * (b.hi - b.lo))
            .clamp(10f64.powf(b.lo), 10f64.powf(b.hi))
    }

    /// The point of a genome: each weight decoded from its gene (a tied weight is a copy of
    /// its free mirror's value), then the extra variables.
    pub fn decode(&self, g: &Genome) -> Point {
        let n = self.n_weight_genes();
        let free: Vec<f64> = g[..n].iter().map(|&x| self.decode_gene(x)).collect();
        let mut p = Point::weights(self.tie.expand(&free));
        for j in 0..self.extra.len() {
            p.extra[j] = self.decode_extra(j, g[n + j]);
        }
        p
    }

    /// The genome nearest to a point (values clamped to their boxes; an extra variable that
    /// is NaN starts at the middle of its box).
    pub fn encode(&self, p: &Point) -> Genome {
        let mut g = self.encode_weights(&p.weights);
        for (j, b) in self.extra.iter().enumerate() {
            let t = match p.extra[j] {
                x if x > 0.0 && x.is_finite() => {
                    ((x.log10() - b.lo) / (b.hi - b.lo)).clamp(0.0, 1.0)
                }
                _ => 0.5,
            };
            g.push(self.gene((t * self.max_gene() as f64).round() as u64));
        }
        g
    }

    /// The genes of a weight set (weights clamped to the box). A tied pair's gene is the
    /// midpoint of the two weights' lattice values (rounded up), so a symmetric seed keeps its
    /// value and an asymmetric one meets in the middle.
    fn encode_weights(&self, w: &WeightSet) -> Genome {
        let values: [u64; N_WEIGHTS] = std::array::from_fn(|i| {
            let x = w[i].clamp(self.w_min, self.w_max);
            let t = match self.ga.encoding {
                Encoding::Log10 => {
                    (x.log10() - self.w_min.log10()) / (self.w_max.log10() - self.w_min.log10())
                }
                Encoding::Linear => (x - self.w_min) / (self.w_max - self.w_min),
            };
            (t * self.max_gene() as f64).round() as u64
        });
        self.tie
            .reduce(&values, |a, b| a / 2 + b / 2 + (a % 2 + b % 2).div_ceil(2))
            .into_iter()
            .map(|v| self.gene(v))
            .collect()
    }

    /// Lattice coordinate (plain binary value) of a gene, and back.
    pub(crate) fn value(&self, gene: u64) -> u64 {
        if self.ga.gray {
            gray_decode(gene)
        } else {
            gene
        }
    }
    pub(crate) fn gene(&self, value: u64) -> u64 {
        if self.ga.gray {
            value ^ (value >> 1)
        } else {
            value
        }
    }

    /// Lattice steps per decade of weight (log encoding) or per unit of the encoded range.
    pub(crate) fn steps_per_decade(&self) -> f64 {
        match self.ga.encoding {
            Encoding::Log10 => self.max_gene() as f64 / (self.w_max.log10() - self.w_min.log10()),
            Encoding::Linear => self.max_gene() as f64 / 15.0,
        }
    }
}

pub fn gray_decode(mut g: u64) -> u64 {
    let mut shift = 1;
    while shift < 64 {
        g ^= g >> shift;
        shift <<= 1;
    }
    g
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_papers_population_and_generations() {
        let g = GaConfig::default();
        assert_eq!((g.population, g.generations), (100, 200));
    }

    #[test]
    fn bad_values_name_the_field() {
        let t: toml::Table = DEFAULT_GA
            .replace("elites = 5", "elites = 100")
            .parse()
            .unwrap();
        let e = GaConfig::from_table(t.get("ga")).unwrap_err().0;
        assert!(e.contains("ga.elites") && e.contains("100"), "{e}");
        let t: toml::Table = DEFAULT_GA
            .replace("gray = false", "gray = false\ngrey = 1")
            .parse()
            .unwrap();
        let e = GaConfig::from_table(t.get("ga")).unwrap_err().0;
        assert!(e.contains("grey"), "{e}");
    }
}
