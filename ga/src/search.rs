//! The genetic algorithm of the paper's §4.2, with the search improvements that make
//! it reach the optimum of Eq. 34 within the same budget:
//!
//! - binary chromosomes, `bits` per weight, the weight's log10 (default) or the paper's linear
//!   value, optionally Gray-coded; tournament selection, single-point crossover, bit-flip
//!   mutation, elitism;
//! - a memetic step: pattern search (random orthonormal polls) in the log-weight lattice from
//!   the best individual, every `ls_every` generations and with the rest of the budget at the end; its
//!   evaluations count in the budget. The optimum has several weights on the box bounds and z̈_s
//!   on its cap, which a GA reaches only by chance.
//!
//! All randomness comes from one ChaCha8 stream in the state, and every evaluation goes through
//! the `BatchEvaluator` by index, so a run is a pure function of (config, seed), whatever the
//! number of workers, and the serialised state resumes bit for bit.

use crate::batch::{BatchError, BatchEvaluator, Point, Scored};
#[cfg(test)]
use crate::settings::Encoding;
#[cfg(test)]
use crate::settings::GaConfig;
use crate::settings::GaSettings;
use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::sync::Arc;

/// One individual: a gene per free weight (15, or fewer when `[ga] tie_left_right` ties pairs
/// of them, see [`crate::tie`]), then the run's extra design variables, each an integer of
/// `bits` bits (Gray-coded if configured).
pub type Genome = Vec<u64>;

/// One line of `history.csv`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HistoryRow {
    pub generation: usize,
    pub best_h: f64,
    pub best_fitness: f64,
    pub mean_h: f64,
    pub feasible_fraction: f64,
    pub evaluations: u64,
    pub elapsed_s: f64,
}

/// Everything a run needs to continue bit for bit.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(bound = "O: Serialize + serde::de::DeserializeOwned")]
pub struct GaState<O> {
    pub settings: GaSettings,
    /// Completed generations (0 = the initial population is evaluated).
    pub generation: usize,
    pub rng: ChaCha8Rng,
    pub population: Vec<Genome>,
    pub fitness: Vec<f64>,
    /// Shared with the background checkpoint writer: handing it the state is then O(1) instead
    /// of a copy of 20 000 entries on the GA's critical path, and `Arc::make_mut` copies only
    /// if the writer still holds the previous generation when the next outcome arrives.
    pub cache: Arc<BTreeMap<Genome, O>>,
    pub evaluations: u64,
    pub history: Vec<HistoryRow>,
    pub best: Option<(Genome, O)>,
    /// Where the memetic search stopped: its centre and step (lattice units).
    pub ls: Option<(Genome, f64)>,
    /// How many individuals of the initial population were seeded.
    pub seeded: usize,
    /// Cache entries added by the step in progress (to undo an interrupted step).
    #[serde(skip)]
    pub journal: Vec<Genome>,
    /// Wall time spent in earlier sessions of this run, s (not part of the result).
    pub elapsed_s: f64,
}

impl<O: Scored> GaState<O> {
    /// A new run: the initial population drawn, nothing evaluated yet. `seeds` (e.g. the
    /// Bryson design) replace the first random individuals.
    pub fn new(settings: GaSettings, seeds: &[Point]) -> Self {
        let population_size = settings.ga.population;
        let mut rng = ChaCha8Rng::seed_from_u64(settings.ga.seed);
        let mut population = (0..settings.ga.population)
            .map(|_| random_genome(&settings, &mut rng))
            .collect::<Vec<_>>();
        for (slot, w) in population.iter_mut().zip(seeds) {
            *slot = settings.encode(w);
        }
        GaState {
            settings,
            generation: 0,
            rng,
            population,
            fitness: Vec::new(),
            cache: Arc::new(BTreeMap::new()),
            evaluations: 0,
            history: Vec::new(),
            best: None,
            ls: None,
            seeded: seeds.len().min(population_size),
            journal: Vec::new(),
            elapsed_s: 0.0,
        }
    }

    /// Done when the generations are done or the budget cannot pay for another generation
    /// (memetic evaluations count in the budget, so they can end a run early).
    pub fn finished(&self) -> bool {
        let s = &self.settings;
        !self.fitness.is_empty()
            && (self.generation + 1 >= s.ga.generations
                || self.evaluations + (s.ga.population - s.ga.elites) as u64 > s.budget)
    }

    /// Whether a state read from outside (a checkpoint) is one this code could have made:
    /// sizes, gene ranges, counters and the best individual, field by field. A state that
    /// fails would panic or mislead the GA later; the message names the first inconsistency.
    pub fn check(&self) -> Result<(), String> {
        let s = &self.settings;
        s.ga.validate().map_err(|e| e.to_string())?;
        let max = s.max_gene();
        let n = s.n_genes();
        let genome_ok = |g: &Genome| g.len() == n && g.iter().all(|x| *x <= max);
        let bad = |what: String| Err(format!("inconsistent state: {what}"));
        if !(s.w_min.is_finite() && s.w_min > 0.0 && s.w_max.is_finite() && s.w_max > s.w_min) {
            return bad(format!("weight box [{}, {}]", s.w_min, s.w_max));
        }
        if s.extra.len() > crate::batch::MAX_EXTRA || !s.extra.iter().all(|b| b.is_valid()) {
            return bad(format!("{} extra gene boxes", s.extra.len()));
        }
        if let Err(e) = s.tie.validate() {
            return bad(e);
        }
        if s.ga.tie_left_right != s.tie.is_tied() {
            return bad(format!(
                "tie_left_right = {} with {} tied pairs",
                s.ga.tie_left_right,
                s.tie.pairs().len()
            ));
        }
        if !(0.0..=1.0).contains(&s.mutation_rate) {
            return bad(format!("mutation rate {}", s.mutation_rate));
        }
        if s.budget != (s.ga.population as u64) * s.ga.generations as u64 {
            return bad(format!(
                "budget {} for {} × {}",
                s.budget, s.ga.population, s.ga.generations
            ));
        }
        if self.population.len() != s.ga.population {
            return bad(format!(
                "{} individuals for a population of {}",
                self.population.len(),
                s.ga.population
            ));
        }
        if let Some(g) = self.population.iter().find(|g| !genome_ok(g)) {
            return bad(format!(
                "an individual with {} genes (expected {n}, each at most {max})",
                g.len()
            ));
        }
        if !self.fitness.is_empty() && self.fitness.len() != self.population.len() {
            return bad(format!(
                "{} fitness values for {} individuals",
                self.fitness.len(),
                self.population.len()
            ));
        }
        if self.fitness.iter().any(|f| f.is_nan()) {
            return bad("a NaN fitness".into());
        }
        if self.cache.keys().any(|g| !genome_ok(g)) {
            return bad("a cached genome of the wrong length or range".into());
        }
        if (self.cache.len() as u64) > self.evaluations {
            return bad(format!(
                "{} cached outcomes but {} evaluations",
                self.cache.len(),
                self.evaluations
            ));
        }
        if self.fitness.is_empty() != self.history.is_empty()
            || (!self.history.is_empty() && self.history.len() != self.generation + 1)
        {
            return bad(format!(
                "{} history rows at generation {}",
                self.history.len(),
                self.generation
            ));
        }
        match &self.best {
            Some((g, _)) if !genome_ok(g) || !self.cache.contains_key(g) => {
                return bad("the best individual is not among the evaluated ones".into())
            }
            None if !self.fitness.is_empty() => return bad("no best individual".into()),
            _ => {}
        }
        if let Some((g, step)) = &self.ls {
            if !(genome_ok(g) && step.is_finite() && *step >= 0.0) {
                return bad("the pattern search's centre or step".into());
            }
        }
        if self.seeded > self.population.len()
            || !(self.elapsed_s.is_finite() && self.elapsed_s >= 0.0)
        {
            return bad("seeded count or elapsed time".into());
        }
        Ok(())
    }

    /// The best point so far: its weights and extra design variables.
    pub fn best_point(&self) -> Option<Point> {
        self.best.as_ref().map(|(g, _)| self.settings.decode(g))
    }

    /// Os of genomes, from the cache or evaluated in one batch (first occurrences in
    /// order), counting each new evaluation once.
    fn evaluate(
        &mut self,
        genomes: &[Genome],
        eval: &mut dyn BatchEvaluator<O>,
        generation: u32,
    ) -> Result<Vec<O>, BatchError> {
        let mut todo: Vec<Genome> = Vec::new();
        for g in genomes {
            if !self.cache.contains_key(g) && !todo.contains(g) {
                todo.push(g.clone());
            }
        }
        if !todo.is_empty() {
            let points: Vec<Point> = todo.iter().map(|g| self.settings.decode(g)).collect();
            let out = eval.evaluate_batch(generation, &points)?;
            if out.len() != todo.len() {
                return Err(BatchError::Failed(format!(
                    "evaluator returned {} outcomes for {} candidates",
                    out.len(),
                    todo.len()
                )));
            }
            self.evaluations += todo.len() as u64;
            for (g, o) in todo.into_iter().zip(out) {
                self.consider_best(&g, &o);
                self.journal.push(g.clone());
                Arc::make_mut(&mut self.cache).insert(g, o);
            }
        }
        Ok(genomes.iter().map(|g| self.cache[g].clone()).collect())
    }

    fn consider_best(&mut self, g: &Genome, o: &O) {
        let better = match &self.best {
            None => true,
            Some((bg, bo)) => o.fitness() < bo.fitness() || (o.fitness() == bo.fitness() && g < bg),
        };
        if better {
            self.best = Some((g.clone(), o.clone()));
        }
    }

    /// Runs one step: generation 0 evaluates the initial population; every later call breeds
    /// and evaluates one generation (and the memetic step when due). Pure apart from `eval`.
    ///
    /// A step is a transaction: if evaluation fails (an interrupt), the state is left exactly as
    /// before the call — random numbers drawn, evaluations counted and cache entries added by the
    /// partial step are all undone — so a checkpoint of it resumes bit for bit.
    pub fn step(
        &mut self,
        eval: &mut dyn BatchEvaluator<O>,
        elapsed_s: f64,
    ) -> Result<(), BatchError> {
        let saved = (
            self.generation,
            self.rng.clone(),
            self.population.clone(),
            self.fitness.clone(),
            self.evaluations,
            self.history.len(),
            self.best.clone(),
            self.ls.clone(),
        );
        self.journal.clear();
        let result = self.step_inner(eval, elapsed_s);
        if result.is_err() {
            (
                self.generation,
                self.rng,
                self.population,
                self.fitness,
                self.evaluations,
                _,
                self.best,
                self.ls,
            ) = saved;
            self.history.truncate(saved.5);
            for g in self.journal.drain(..) {
                Arc::make_mut(&mut self.cache).remove(&g);
            }
        }
        result
    }

    fn step_inner(
        &mut self,
        eval: &mut dyn BatchEvaluator<O>,
        elapsed_s: f64,
    ) -> Result<(), BatchError> {
        let s = self.settings.clone();
        if self.fitness.is_empty() {
            let pop = self.population.clone();
            let out = self.evaluate(&pop, eval, 0)?;
            self.fitness = out.iter().map(|o| o.fitness()).collect();
            // A seeded design (Bryson's) is refined first: it is often infeasible, so the GA
            // alone would discard the basin it points to.
            if s.ga.memetic && self.seeded > 0 && s.ga.ls_first > 0.0 {
                let from = (self.population[0].clone(), out[0].clone());
                let share = (s.ga.ls_first * s.budget as f64) as u64;
                let budget = share.min(s.budget.saturating_sub(self.evaluations));
                self.local_search(eval, budget, 0, Some(from))?;
            }
        } else {
            let gen = self.generation + 1;
            let order = self.ranking();
            let mut next: Vec<Genome> = order
                .iter()
                .take(s.ga.elites)
                .map(|&i| self.population[i].clone())
                .collect();
            let mut children = Vec::new();
            while next.len() + children.len() < s.ga.population {
                let a = self.tournament();
                let b = self.tournament();
                let (mut c1, mut c2) = (self.population[a].clone(), self.population[b].clone());
                if self.rng.random::<f64>() < s.ga.crossover {
                    crossover(&s, &mut c1, &mut c2, &mut self.rng);
                }
                mutate(&s, &mut c1, &mut self.rng);
                mutate(&s, &mut c2, &mut self.rng);
                children.push(c1);
                if next.len() + children.len() < s.ga.population {
                    children.push(c2);
                }
            }
            next.extend(children);
            let out = self.evaluate(&next, eval, gen as u32)?;
            self.population = next;
            self.fitness = out.iter().map(|o| o.fitness()).collect();
            self.generation = gen;
            if s.ga.memetic {
                let remaining = s.budget.saturating_sub(self.evaluations);
                if self.finished() {
                    self.local_search(eval, remaining, gen as u32, None)?;
                } else if s.ga.ls_every > 0 && gen.is_multiple_of(s.ga.ls_every) {
                    self.local_search(
                        eval,
                        (s.ga.ls_budget as u64).min(remaining),
                        gen as u32,
                        None,
                    )?;
                }
            }
        }
        self.record(elapsed_s);
        Ok(())
    }

    /// Indices of the population, best first (ties by index: deterministic).
    fn ranking(&self) -> Vec<usize> {
        let mut idx: Vec<usize> = (0..self.population.len()).collect();
        idx.sort_by(|&a, &b| self.fitness[a].total_cmp(&self.fitness[b]).then(a.cmp(&b)));
        idx
    }

    fn tournament(&mut self) -> usize {
        let n = self.population.len();
        let mut best = self.rng.random_range(0..n);
        for _ in 1..self.settings.ga.tournament {
            let c = self.rng.random_range(0..n);
            if self.fitness[c] < self.fitness[best]
                || (self.fitness[c] == self.fitness[best] && c < best)
            {
                best = c;
            }
        }
        best
    }

    /// Pattern search from the best individual in the log-weight lattice, polling ± the
    /// columns of a fresh random orthonormal basis at each iteration (a MADS-type poll): unlike
    /// a coordinate (compass) search it does not stall where the optimum sits on a constraint
    /// that no single weight can follow (z̈_s at its cap). The step doubles on success and
    /// halves on failure, and carries over to the next memetic step; the best point replaces
    /// the worst individual.
    fn local_search(
        &mut self,
        eval: &mut dyn BatchEvaluator<O>,
        budget: u64,
        generation: u32,
        from: Option<(Genome, O)>,
    ) -> Result<(), BatchError> {
        let s = self.settings.clone();
        let Some((best_g, best_o)) = from.or_else(|| self.best.clone()) else {
            return Ok(());
        };
        let spd = s.steps_per_decade();
        let max = s.max_gene() as f64;
        // Continue from where the last memetic step stopped, unless the GA found a new best.
        let (mut center, mut center_o, mut step) = match &self.ls {
            Some((g, st)) if *g == best_g => (best_g.clone(), best_o.clone(), *st),
            _ => (best_g.clone(), best_o.clone(), s.ga.ls_step * spd),
        };
        let start = self.evaluations;
        while step >= 1.0 {
            let basis = random_orthonormal(s.n_genes(), &mut self.rng);
            let x: Vec<f64> = center.iter().map(|&g| s.value(g) as f64).collect();
            let mut polls: Vec<Genome> = Vec::new();
            for dir in &basis {
                for sign in [1.0, -1.0] {
                    let g: Genome = (0..s.n_genes())
                        .map(|i| {
                            s.gene((x[i] + sign * step * dir[i]).round().clamp(0.0, max) as u64)
                        })
                        .collect();
                    if g != center && !polls.contains(&g) {
                        polls.push(g);
                    }
                }
            }
            let fresh = polls
                .iter()
                .filter(|g| !self.cache.contains_key(*g))
                .count() as u64;
            if self.evaluations - start + fresh > budget {
                break;
            }
            let out = self.evaluate(&polls, eval, generation)?;
            let mut best: Option<usize> = None;
            for (k, o) in out.iter().enumerate() {
                if o.fitness() < center_o.fitness()
                    && best.is_none_or(|b| o.fitness() < out[b].fitness())
                {
                    best = Some(k);
                }
            }
            match best {
                Some(k) => {
                    center = polls[k].clone();
                    center_o = out[k].clone();
                    step = (step * 2.0).min(s.ga.ls_step * spd * 4.0);
                }
                None => step *= 0.5,
            }
        }
        self.ls = Some((center.clone(), step.max(1.0)));
        if let Some(worst) = self.ranking().last().copied() {
            if !self.population.contains(&center) {
                self.population[worst] = center;
                self.fitness[worst] = center_o.fitness();
            }
        }
        Ok(())
    }

    fn record(&mut self, elapsed_s: f64) {
        let outs: Vec<&O> = self.population.iter().map(|g| &self.cache[g]).collect();
        let feasible: Vec<&&O> = outs.iter().filter(|o| o.feasible()).collect();
        let mean_h = if feasible.is_empty() {
            f64::NAN
        } else {
            feasible.iter().map(|o| o.h()).sum::<f64>() / feasible.len() as f64
        };
        let best = self.best.as_ref().map(|b| b.1.clone()).expect("evaluated");
        self.history.push(HistoryRow {
            generation: self.generation,
            best_h: best.h(),
            best_fitness: best.fitness(),
            mean_h,
            feasible_fraction: feasible.len() as f64 / outs.len() as f64,
            evaluations: self.evaluations,
            elapsed_s,
        });
    }
}

/// n orthonormal directions: Gram–Schmidt on Gaussian vectors (Box–Muller from the GA stream).
fn random_orthonormal(n: usize, rng: &mut ChaCha8Rng) -> Vec<Vec<f64>> {
    let mut basis: Vec<Vec<f64>> = Vec::with_capacity(n);
    while basis.len() < n {
        let mut v: Vec<f64> = (0..n)
            .map(|_| {
                let u: f64 = rng.random::<f64>().max(f64::MIN_POSITIVE);
                let t: f64 = rng.random();
                (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * t).cos()
            })
            .collect();
        for b in &basis {
            let d: f64 = v.iter().zip(b).map(|(a, c)| a * c).sum();
            for (vi, bi) in v.iter_mut().zip(b) {
                *vi -= d * bi;
            }
        }
        let norm = v.iter().map(|a| a * a).sum::<f64>().sqrt();
        if norm > 1e-8 {
            basis.push(v.into_iter().map(|a| a / norm).collect());
        }
    }
    basis
}

fn random_genome(s: &GaSettings, rng: &mut ChaCha8Rng) -> Genome {
    (0..s.n_genes())
        .map(|_| rng.next_u64() & s.max_gene())
        .collect()
}

fn get_bit(g: &Genome, bits: u32, pos: usize) -> bool {
    let (gi, bi) = (pos / bits as usize, pos % bits as usize);
    (g[gi] >> bi) & 1 == 1
}

fn flip_bit(g: &mut Genome, bits: u32, pos: usize) {
    let (gi, bi) = (pos / bits as usize, pos % bits as usize);
    g[gi] ^= 1 << bi;
}

/// Single-point crossover on the concatenated bit string.
fn crossover(s: &GaSettings, a: &mut Genome, b: &mut Genome, rng: &mut ChaCha8Rng) {
    let len = s.ga.bits as usize * s.n_genes();
    let point = rng.random_range(1..len);
    for pos in point..len {
        if get_bit(a, s.ga.bits, pos) != get_bit(b, s.ga.bits, pos) {
            flip_bit(a, s.ga.bits, pos);
            flip_bit(b, s.ga.bits, pos);
        }
    }
}

fn mutate(s: &GaSettings, g: &mut Genome, rng: &mut ChaCha8Rng) {
    let len = s.ga.bits as usize * s.n_genes();
    for pos in 0..len {
        if rng.random::<f64>() < s.mutation_rate {
            flip_bit(g, s.ga.bits, pos);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::batch::GeneBox;
    use crate::settings::gray_decode;
    use crate::tie::WeightTie;

    /// The GA's whole view of an outcome, for stand-in fitness functions.
    #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
    struct Outcome {
        h: f64,
        fitness: f64,
        feasible: bool,
    }
    impl Scored for Outcome {
        fn fitness(&self) -> f64 {
            self.fitness
        }
        fn h(&self) -> f64 {
            self.h
        }
        fn feasible(&self) -> bool {
            self.feasible
        }
    }

    /// A cheap stand-in fitness: distance of log10 weights from a target with some on the bounds.
    struct Sphere;
    impl BatchEvaluator<Outcome> for Sphere {
        fn evaluate_batch(&mut self, _g: u32, w: &[Point]) -> Result<Vec<Outcome>, BatchError> {
            Ok(w.iter()
                .map(|p| {
                    // Extra variables (when the run has them) have their optimum at 10^0.5.
                    let h: f64 = p
                        .weights
                        .iter()
                        .enumerate()
                        .map(|(i, x)| (x.log10() - (i % 4) as f64 * 5.0).powi(2))
                        .chain(
                            p.extra
                                .iter()
                                .filter(|x| !x.is_nan())
                                .map(|x| (x.log10() - 0.5).powi(2)),
                        )
                        .sum();
                    Outcome {
                        h,
                        feasible: true,
                        fitness: h,
                    }
                })
                .collect())
        }
        fn describe(&self) -> String {
            "sphere".into()
        }
    }

    fn settings() -> GaSettings {
        let ga = GaConfig {
            population: 30,
            generations: 40,
            ..GaConfig::default()
        };
        GaSettings::new(&ga, 1.0, 1e15)
    }

    #[test]
    fn encode_inverts_decode() {
        for gray in [false, true] {
            let mut s = settings();
            s.ga.gray = gray;
            let g: Genome = (0..15).map(|i| s.gene(i * 4000 + 7)).collect();
            assert_eq!(s.encode(&s.decode(&g)), g);
        }
        let s = with_extra();
        let g: Genome = (0..17).map(|i| s.gene(i * 4000 + 7)).collect();
        let p = s.decode(&g);
        assert!(p.extra.iter().all(|x| (1e-3..=1e3).contains(x)), "{p:?}");
        assert_eq!(s.encode(&p), g);
    }

    fn with_extra() -> GaSettings {
        let mut s = settings();
        s = GaSettings::with_extra(
            &s.ga,
            s.w_min,
            s.w_max,
            vec![GeneBox::of_values(1e-3, 1e3); 2],
        );
        s
    }

    /// Extra design variables are searched like the weights, and a run with them resumes
    /// bit for bit.
    #[test]
    fn extra_genes_are_searched_and_checked() {
        let s = with_extra();
        let mut a = GaState::new(s.clone(), &[]);
        a.check().unwrap();
        while !a.finished() {
            a.step(&mut Sphere, 0.0).unwrap();
        }
        a.check().unwrap();
        let best = a.best_point().unwrap();
        for x in best.extra {
            assert!((x.log10() - 0.5).abs() < 0.5, "{best:?}");
        }
        // A genome of the wrong length (a checkpoint of another run) is refused.
        let mut bad = a.clone();
        bad.population[0].pop();
        assert!(bad.check().unwrap_err().contains("16 genes (expected 17"));
    }

    /// Fails the n-th batch it sees, like an interrupt in the middle of a generation.
    struct FailAt(usize, usize);
    impl BatchEvaluator<Outcome> for FailAt {
        fn evaluate_batch(&mut self, g: u32, w: &[Point]) -> Result<Vec<Outcome>, BatchError> {
            self.1 += 1;
            if self.1 == self.0 {
                return Err(BatchError::Interrupted);
            }
            Sphere.evaluate_batch(g, w)
        }
        fn describe(&self) -> String {
            "fail".into()
        }
    }

    #[test]
    fn an_interrupted_step_changes_nothing() {
        let s = settings();
        let mut a = GaState::new(s.clone(), &[]);
        for _ in 0..12 {
            a.step(&mut Sphere, 0.0).unwrap();
        }
        // Interrupt the memetic step of generation 20 after some of its batches have succeeded.
        let mut b = a.clone();
        let mut failing = FailAt(12, 0);
        let mut interrupted = false;
        while !b.finished() {
            let before = bincode::serde::encode_to_vec(&b, bincode::config::standard()).unwrap();
            let cache_len = b.cache.len();
            if b.step(&mut failing, 0.0).is_err() {
                let after = bincode::serde::encode_to_vec(&b, bincode::config::standard()).unwrap();
                assert_eq!(before, after, "state changed by an interrupted step");
                assert_eq!(b.cache.len(), cache_len);
                interrupted = true;
            }
        }
        assert!(interrupted);
        while !a.finished() {
            a.step(&mut Sphere, 0.0).unwrap();
        }
        assert_eq!(a.best.as_ref().unwrap().0, b.best.as_ref().unwrap().0);
        assert_eq!(a.evaluations, b.evaluations);
        assert_eq!(a.history, b.history);
    }

    #[test]
    fn gray_code_round_trips() {
        for v in [0u64, 1, 2, 3, 1000, 65535] {
            assert_eq!(gray_decode(v ^ (v >> 1)), v);
        }
    }

    #[test]
    fn decoding_spans_the_box() {
        let s = settings();
        assert_eq!(s.decode_gene(0), 1.0);
        assert!((s.decode_gene(s.max_gene()) / 1e15 - 1.0).abs() < 1e-12);
        let mut lin = s.clone();
        lin.ga.encoding = Encoding::Linear;
        // The paper's linear encoding: the lower half of the genes is already ≥ 5e14.
        assert!(lin.decode_gene(s.max_gene() / 2) > 4.9e14);
    }

    #[test]
    fn runs_are_deterministic_and_resume_bit_for_bit() {
        let s = settings();
        let mut a = GaState::new(s.clone(), &[]);
        while !a.finished() {
            a.step(&mut Sphere, 0.0).unwrap();
        }
        // Same seed, and a run interrupted at generation 17 and resumed from its serialised state.
        let mut b = GaState::new(s.clone(), &[]);
        while b.generation < 17 || b.fitness.is_empty() {
            b.step(&mut Sphere, 0.0).unwrap();
        }
        let bytes = bincode::serde::encode_to_vec(&b, bincode::config::standard()).unwrap();
        let (mut c, _): (GaState<Outcome>, usize) =
            bincode::serde::decode_from_slice(&bytes, bincode::config::standard()).unwrap();
        while !c.finished() {
            c.step(&mut Sphere, 0.0).unwrap();
        }
        assert_eq!(a.best.as_ref().unwrap().0, c.best.as_ref().unwrap().0);
        assert_eq!(a.best.unwrap().1.h.to_bits(), c.best.unwrap().1.h.to_bits());
        assert_eq!(a.evaluations, c.evaluations);
        assert_eq!(a.history, c.history);
        assert!(a.evaluations <= s.budget);
    }

    /// The left/right pairs of the hmas weights (e1/e2, e3/e4, fd1/fd2, fd3/fd4, r1/r2, r3/r4).
    pub(crate) fn left_right() -> WeightTie {
        WeightTie::new(&[(1, 2), (3, 4), (5, 6), (7, 8), (11, 12), (13, 14)]).unwrap()
    }

    /// Records every point it evaluates and fails the batch on one that breaks the tie.
    struct TieCheck(Vec<Point>, WeightTie);
    impl BatchEvaluator<Outcome> for TieCheck {
        fn evaluate_batch(&mut self, g: u32, w: &[Point]) -> Result<Vec<Outcome>, BatchError> {
            if let Some(p) = w.iter().find(|p| !self.1.holds(&p.weights)) {
                return Err(BatchError::Failed(format!("untied {:?}", p.weights)));
            }
            self.0.extend_from_slice(w);
            Sphere.evaluate_batch(g, w)
        }
        fn describe(&self) -> String {
            "tie check".into()
        }
    }

    /// With the tie, every point the GA evaluates (initial population, an asymmetric seed,
    /// crossover, mutation, the pattern search's clamped polls) keeps w_left == w_right bit
    /// for bit, in plain and Gray coding, with an extra gene; the run resumes bit for bit.
    #[test]
    fn a_tied_run_evaluates_only_tied_weights_and_resumes_bit_for_bit() {
        for gray in [false, true] {
            let mut ga = settings().ga;
            ga.gray = gray;
            ga.tie_left_right = true;
            let s = GaSettings::with_extra(&ga, 1.0, 1e15, vec![GeneBox::of_values(1e-3, 1e3)])
                .with_tie(left_right());
            assert_eq!(s.n_genes(), 10);
            assert_eq!(s.mutation_rate, 1.0 / (16.0 * 10.0));
            // An asymmetric seed (e1 1e3, e2 1e5) enters at the middle of its pair, 1e4.
            let mut seed = Point::weights([1e3; 15]);
            seed.weights[2] = 1e5;
            let mut a = GaState::new(s.clone(), &[seed]);
            a.check().unwrap();
            let p0 = s.decode(&a.population[0]).weights;
            assert_eq!(p0[1].to_bits(), p0[2].to_bits());
            assert!((p0[1].log10() - 4.0).abs() < 1e-3, "{}", p0[1]);
            assert_eq!(s.encode(&s.decode(&a.population[0])), a.population[0]);
            let mut rec = TieCheck(Vec::new(), left_right());
            let mut mid = None;
            while !a.finished() {
                a.step(&mut rec, 0.0).unwrap();
                if a.generation == 13 {
                    mid = Some(
                        bincode::serde::encode_to_vec(&a, bincode::config::standard()).unwrap(),
                    );
                }
            }
            a.check().unwrap();
            assert_eq!(rec.0.len() as u64, a.evaluations);
            assert!(a.evaluations > 500, "{}", a.evaluations);
            let best = a.best_point().unwrap();
            assert!(left_right().holds(&best.weights), "{best:?}");
            // Resumed from generation 13: the same run.
            let (mut c, _): (GaState<Outcome>, usize) =
                bincode::serde::decode_from_slice(&mid.unwrap(), bincode::config::standard())
                    .unwrap();
            c.check().unwrap();
            while !c.finished() {
                c.step(&mut rec, 0.0).unwrap();
            }
            assert_eq!(a.best.as_ref().unwrap().0, c.best.as_ref().unwrap().0);
            assert_eq!(a.history, c.history);
            // A state whose settings claim the tie without pairs (or the reverse) is refused.
            let mut odd = a.clone();
            odd.settings.ga.tie_left_right = false;
            assert!(odd.check().unwrap_err().contains("tie_left_right"));
        }
    }

    #[test]
    fn memetic_search_beats_the_plain_ga_on_a_bounded_optimum() {
        let mut plain = settings();
        plain.ga.memetic = false;
        let mut memetic = settings();
        memetic.ga.memetic = true;
        let run = |s: GaSettings| {
            let mut st = GaState::new(s, &[]);
            while !st.finished() {
                st.step(&mut Sphere, 0.0).unwrap();
            }
            (st.best.unwrap().1.h, st.evaluations)
        };
        let (hp, _) = run(plain);
        let (hm, em) = run(memetic.clone());
        assert!(hm < hp, "memetic {hm} vs plain {hp}");
        assert!(hm < 0.5 * hp, "memetic {hm} vs plain {hp}");
        assert!(em <= memetic.budget);
    }
}
