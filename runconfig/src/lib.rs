//! A run's configuration file: the model's sections (`hmas_model::config::Config`) and the
//! searches' `[ga]` (`hmas_ga::GaConfig`) and `[pareto]` (`hmas_ga::pareto::ParetoConfig`) in
//! one TOML document, each part parsed and validated by its owner.

use std::path::Path;

use anyhow::{anyhow, Result};
use hmas_ga::pareto::{ParetoConfig, ParetoSettings, DEFAULT_PARETO};
use hmas_ga::{GaConfig, DEFAULT_GA};
use hmas_model::config::{Config, DEFAULT_CONFIG};
use hmas_model::model::{CONTROL_NAMES, OUTPUT_NAMES};
use hmas_model::objectives::ObjectiveSpec;

pub use hmas_model::config::SEARCH_SECTIONS;

#[derive(Debug, Clone, PartialEq)]
pub struct RunConfig {
    pub model: Config,
    pub ga: GaConfig,
    pub pareto: ParetoConfig,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self::from_toml_str(&default_text()).expect("the embedded defaults are valid")
    }
}

/// The complete commented default file (`hmas config`).
pub fn default_text() -> String {
    format!("{DEFAULT_CONFIG}\n{DEFAULT_GA}\n{DEFAULT_PARETO}")
}

/// The model's TOML with every key spelled out: the model's own serialisation leaves out the
/// output-feedback keys at their defaults (so that a config that does not use them hashes as
/// before), and a printed file that claims to be complete must show them.
fn complete_model_text(m: &Config) -> String {
    let mut text = m.to_toml_string();
    let insert_after = |text: &mut String, header: &str, line: String| {
        if let Some(i) = text.find(header) {
            text.insert_str(i + header.len(), &line);
        }
    };
    if !text.contains("\ncontroller = ") {
        let line = format!("controller = \"{}\"\n", m.control.controller.name());
        insert_after(&mut text, "[control]\n", line);
    }
    if !text.contains("\nmin_disk_margin = ") {
        let line = format!("min_disk_margin = {:?}\n", m.fitness.min_disk_margin);
        insert_after(&mut text, "[fitness]\n", line);
    }
    if !text.contains("[sensing]\n") {
        #[derive(serde::Serialize)]
        struct S<'a> {
            sensing: &'a hmas_model::config::SensingCfg,
        }
        let s = toml::to_string(&S {
            sensing: &m.sensing,
        })
        .expect("sensing serialises");
        text.push('\n');
        text.push_str(&s);
    }
    if !text.contains("\ninput_noise = ") {
        let line = format!("input_noise = {:?}\n", m.sensing.input_noise);
        insert_after(&mut text, "[sensing]\n", line);
    }
    text
}

/// The names of the 15 weights: q_1..q_11 by the index they weigh (`OUTPUT_NAMES`), then
/// r_1..r_4 by the force (`CONTROL_NAMES`).
pub fn weight_names() -> Vec<&'static str> {
    OUTPUT_NAMES.iter().chain(&CONTROL_NAMES).copied().collect()
}

/// The weights that mirror each other across the car's centre plane, as (left, right) weight
/// indices: every index or force of corner 1 (front left) with the same one of corner 2 (front
/// right), corner 3 (rear left) with corner 4 (rear right) (docs/model.md §1), read from the
/// names: e1/e2, e3/e4, fd1/fd2, fd3/fd4, r1/r2 (F_u1/F_u2), r3/r4 (F_u3/F_u4). Heave, roll
/// and pitch acceleration have no mirror (roll changes sign, which a squared weight does not
/// see). The unit tests check that the plant maps onto itself under this mirror.
pub fn left_right_pairs() -> Vec<(usize, usize)> {
    let names = weight_names();
    let mut pairs = Vec::new();
    for (i, n) in names.iter().enumerate() {
        for (left, right) in [('1', '2'), ('3', '4')] {
            if let Some(stem) = n.strip_suffix(left) {
                let mirror = format!("{stem}{right}");
                let j = names
                    .iter()
                    .position(|m| *m == mirror)
                    .expect("every corner's index has its mirror");
                pairs.push((i, j));
            }
        }
    }
    pairs
}

impl RunConfig {
    /// Parses and validates a whole file; a file without `[ga]` takes the default search.
    pub fn from_toml_str(text: &str) -> Result<Self> {
        let (model, rest) =
            Config::from_toml_sections(text, SEARCH_SECTIONS).map_err(|e| anyhow!("{e}"))?;
        let ga = GaConfig::from_table(rest.get("ga")).map_err(|e| anyhow!("{e}"))?;
        let pareto = ParetoConfig::from_table(rest.get("pareto")).map_err(|e| anyhow!("{e}"))?;
        let run = Self { model, ga, pareto };
        run.objective_spec()?;
        Ok(run)
    }

    /// Reads a config file; the error names the file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| anyhow!("cannot read config {}: {e}", path.display()))?;
        Self::from_toml_str(&text).map_err(|e| anyhow!("{}: {e}", path.display()))
    }

    /// The embedded defaults, or the file at `path`.
    pub fn load_or_default(path: Option<&Path>) -> Result<Self> {
        path.map_or_else(|| Ok(Self::default()), Self::load)
    }

    /// The TOML text (without comments), e.g. for a run directory.
    pub fn to_toml_string(&self) -> String {
        #[derive(serde::Serialize)]
        struct Search<'a> {
            ga: &'a GaConfig,
            pareto: &'a ParetoConfig,
        }
        let search = Search {
            ga: &self.ga,
            pareto: &self.pareto,
        };
        format!(
            "{}\n{}",
            complete_model_text(&self.model),
            toml::to_string(&search).expect("the search sections always serialise")
        )
    }

    /// Refuses values outside a passenger car's plausible ranges (most often a unit slip)
    /// unless `allow`, naming every such field, its value, unit and range.
    pub fn check_plausible(&self, allow: bool) -> Result<()> {
        let bad = self.model.implausible();
        if bad.is_empty() || allow {
            for b in &bad {
                eprintln!("hmas: warning: {b}");
            }
            return Ok(());
        }
        Err(anyhow!(
            "the configuration looks implausible for a passenger car:\n  {}\nfix the value \
             (every quantity is SI, see `hmas config`), or pass --allow-implausible if it is meant",
            bad.join("\n  ")
        ))
    }

    /// The search settings: `[ga]` over the fitness's weight box and the boxes of the tuned
    /// filter knobs, with the weights tied by `[ga] tie_left_right`.
    pub fn ga_settings(&self) -> hmas_ga::GaSettings {
        let f = &self.model.fitness;
        hmas_ga::GaSettings::with_extra(&self.ga, f.w_min, f.w_max, self.tuned_boxes())
            .with_tie(self.weight_tie())
    }

    /// The Pareto search's settings: `[pareto]` over the same boxes, with the same tie.
    pub fn pareto_settings(&self) -> ParetoSettings {
        let f = &self.model.fitness;
        ParetoSettings::with_extra(&self.pareto, f.w_min, f.w_max, self.tuned_boxes())
            .with_tie(self.weight_tie())
    }

    /// The weights both searches keep equal: [`left_right_pairs`] with `[ga] tie_left_right`,
    /// none without.
    pub fn weight_tie(&self) -> hmas_ga::WeightTie {
        if self.ga.tie_left_right {
            hmas_ga::WeightTie::new(&left_right_pairs()).expect("the mirror pairs are valid")
        } else {
            hmas_ga::WeightTie::none()
        }
    }

    /// One box per `[sensing] tune` knob, in its order (the extra design variables).
    fn tuned_boxes(&self) -> Vec<hmas_ga::GeneBox> {
        let s = &self.model.sensing;
        s.tune
            .iter()
            .map(|k| {
                let [lo, hi] = s.tune_bounds.of(*k);
                hmas_ga::GeneBox::of_values(lo, hi)
            })
            .collect()
    }

    /// The seed point of weights `w`: the configured values of the tuned knobs beside them.
    pub fn seed_point(&self, w: hmas_ga::WeightSet) -> hmas_ga::Point {
        let mut p = hmas_ga::Point::weights(w);
        for (j, k) in self.model.sensing.tune.iter().enumerate() {
            p.extra[j] = self.model.sensing.knob(*k);
        }
        p
    }

    /// `[pareto]`'s objectives resolved against the model's indices and caps.
    pub fn objective_spec(&self) -> Result<ObjectiveSpec> {
        let p = &self.pareto;
        ObjectiveSpec::resolve(
            &p.objectives,
            &p.objective_names(),
            &p.reference,
            &self.model.fitness,
        )
        .map_err(|e| anyhow!("{e}"))
    }

    pub fn validate(&self) -> Result<()> {
        self.model.validate().map_err(|e| anyhow!("{e}"))?;
        self.ga.validate().map_err(|e| anyhow!("{e}"))?;
        self.pareto.validate().map_err(|e| anyhow!("{e}"))?;
        self.objective_spec().map(|_| ())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_printed_defaults_round_trip() {
        let c = RunConfig::default();
        assert_eq!(RunConfig::from_toml_str(&c.to_toml_string()).unwrap(), c);
        assert_eq!(c.ga.population, 100);
        assert_eq!(c.model.vehicle.m_s, 710.0);
    }

    #[test]
    fn a_partial_file_changes_only_what_it_says() {
        let c = RunConfig::from_toml_str("[vehicle]\nm_s = 1500.0\n[ga]\nseed = 7\n").unwrap();
        let d = RunConfig::default();
        assert_eq!(c.model.vehicle.m_s, 1500.0);
        assert_eq!(c.ga.seed, 7);
        assert_eq!(c.ga.population, d.ga.population);
        assert_eq!(c.model.road, d.model.road);
        // The resolved file is complete: parsing it again gives the same configuration.
        assert_eq!(RunConfig::from_toml_str(&c.to_toml_string()).unwrap(), c);
        let e = RunConfig::from_toml_str("[ga]\npopulaton = 10\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("populaton"), "{e}");
    }

    #[test]
    fn errors_name_the_section_that_owns_the_field() {
        let bad = default_text().replace("elites = 5", "elites = 500");
        let e = RunConfig::from_toml_str(&bad).unwrap_err().to_string();
        assert!(e.contains("ga.elites"), "{e}");
        let bad = default_text().replace("m_t = 34.4", "m_t = 34.4\nm_tt = 1.0");
        let e = RunConfig::from_toml_str(&bad).unwrap_err().to_string();
        assert!(e.contains("m_tt"), "{e}");
    }

    #[test]
    fn the_left_right_pairs_are_the_plants_mirror() {
        let pairs = left_right_pairs();
        assert_eq!(
            pairs,
            [(1, 2), (3, 4), (5, 6), (7, 8), (11, 12), (13, 14)],
            "e1/e2 e3/e4 fd1/fd2 fd3/fd4 r1/r2 r3/r4"
        );
        // The mirror (left ↔ right, roll φ → −φ) maps the default car's plant onto itself, so
        // tied weights (Q, R invariant under it) are the symmetric design problem.
        let run = RunConfig::default();
        let p = hmas_model::model::Plant::from_config(&run.model).unwrap();
        // Degrees of freedom: z_s φ θ z_t1..4 z_ms1..4; the velocities follow the same map.
        let dof: [(usize, f64); 11] = [
            (0, 1.0),
            (1, -1.0),
            (2, 1.0),
            (4, 1.0),
            (3, 1.0),
            (6, 1.0),
            (5, 1.0),
            (8, 1.0),
            (7, 1.0),
            (10, 1.0),
            (9, 1.0),
        ];
        let x: Vec<(usize, f64)> = dof
            .iter()
            .copied()
            .chain(dof.iter().map(|&(i, s)| (i + 11, s)))
            .collect();
        // Forces and outputs: the mirror the pairs give, roll acceleration's sign flipped.
        let mirror = |k: usize| {
            pairs
                .iter()
                .find_map(|&(a, b)| (a == k).then_some(b).or((b == k).then_some(a)))
                .unwrap_or(k)
        };
        let u: Vec<(usize, f64)> = (11..15).map(|k| (mirror(k) - 11, 1.0)).collect();
        let y: Vec<(usize, f64)> = (0..11)
            .map(|j| {
                let sign = if OUTPUT_NAMES[j] == "roll_acc" {
                    -1.0
                } else {
                    1.0
                };
                (mirror(j), sign)
            })
            .collect();
        let same =
            |m: &faer::Mat<f64>, rows: &[(usize, f64)], cols: &[(usize, f64)], what: &str| {
                let scale = (0..m.nrows())
                    .flat_map(|i| (0..m.ncols()).map(move |j| (i, j)))
                    .map(|(i, j)| m[(i, j)].abs())
                    .fold(0.0, f64::max);
                for (i, &(ri, rs)) in rows.iter().enumerate() {
                    for (j, &(cj, cs)) in cols.iter().enumerate() {
                        let d = (m[(ri, cj)] * rs * cs - m[(i, j)]).abs();
                        assert!(d <= 1e-12 * scale, "{what}[{i},{j}] is not mirrored: {d}");
                    }
                }
            };
        same(&p.a, &x, &x, "A");
        same(&p.b_u, &x, &u, "B_u");
        same(&p.c, &y, &x, "C");
        same(&p.d_u, &y, &u, "D_u");
        // The road heights and UMF residuals of the four corners (q_1..4, F_h1..4).
        let w: Vec<(usize, f64)> = [1, 0, 3, 2, 5, 4, 7, 6].map(|i| (i, 1.0)).to_vec();
        same(&p.b_w, &x, &w, "B_w");
        same(&p.d_w, &y, &w, "D_w");
    }
}
