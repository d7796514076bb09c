//! NSGA-II (Deb et al. 2002) on the 15 log10 weights (and the run's extra design variables), as SPEC §12 defines it: binary
//! tournaments on (rank, crowding distance), SBX crossover and polynomial mutation in pymoo's
//! bounded forms, survival of the best half of parents + children by constrained
//! non-dominated sorting and crowding. Alongside, an archive of the feasible non-dominated
//! designs of every evaluation: the front the run reports, with its exact hypervolume.
//!
//! As in the GA, all randomness comes from one ChaCha8 stream in the state and evaluation goes
//! through the `BatchEvaluator` by index, so a run is a pure function of (config, seed) and the
//! serialised state resumes bit for bit; a step that fails leaves the state as it was.

use super::dominance::{crowding_distance, dominates, non_dominated_sort, Point};
use super::hypervolume::{contribution, hypervolume};
use super::settings::ParetoSettings;
use crate::batch::{BatchError, BatchEvaluator, Point as Design, N_WEIGHTS};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// The searched variables of a design: the log10 of its free weights (15, or one per tied
/// pair fewer, see [`crate::tie`]), then the log10 of its extra design variables.
pub type Genes = Vec<f64>;

/// What NSGA-II needs of an outcome.
pub trait MultiScored: Clone {
    /// The objectives, minimised (meaningless for a failed evaluation).
    fn objectives(&self) -> &[f64];
    /// 0 for a feasible design, > 0 for an infeasible one, +∞ for a failed evaluation.
    fn violation(&self) -> f64;
}

/// One evaluated design.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Member<O> {
    pub genes: Genes,
    pub outcome: O,
}

/// One line of a Pareto run's `history.csv`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParetoRow {
    pub generation: usize,
    /// Of the archive's front against the reference point.
    pub hypervolume: f64,
    pub front_size: usize,
    /// Feasible share of the population.
    pub feasible_fraction: f64,
    pub evaluations: u64,
    pub elapsed_s: f64,
}

/// Everything a Pareto run needs to continue bit for bit.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(bound = "O: Serialize + serde::de::DeserializeOwned")]
pub struct ParetoState<O> {
    pub settings: ParetoSettings,
    /// The hypervolume's reference point (one value per objective).
    pub reference: Vec<f64>,
    /// Completed generations (0 = the initial population is evaluated).
    pub generation: usize,
    pub rng: ChaCha8Rng,
    pub population: Vec<Member<O>>,
    /// The survival's rank and crowding distance of each member (for the tournaments).
    pub rank: Vec<usize>,
    pub crowding: Vec<f64>,
    /// Before generation 0: the designs to evaluate first.
    pub initial: Vec<Genes>,
    /// The feasible non-dominated designs of every evaluation, in order of discovery.
    pub archive: Vec<Member<O>>,
    /// The archive's hypervolume, kept up to date design by design (each new design adds its
    /// exclusive contribution; designs it dominates add nothing to remove).
    pub hypervolume: f64,
    pub evaluations: u64,
    pub history: Vec<ParetoRow>,
    pub seeded: usize,
    /// Wall time spent in earlier sessions of this run, s (not part of the result).
    pub elapsed_s: f64,
}

impl<O: MultiScored> ParetoState<O> {
    /// A new run: the initial population drawn uniformly in the box, `seeds` (weight sets,
    /// e.g. Bryson's) in front; `reference` is the hypervolume's reference point.
    pub fn new(settings: ParetoSettings, reference: Vec<f64>, seeds: &[Design]) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(settings.pareto.seed);
        let n = settings.n_genes();
        let mut initial: Vec<Genes> = (0..settings.pareto.population)
            .map(|_| {
                (0..n)
                    .map(|i| {
                        let (lo, hi) = settings.bounds(i);
                        lo + rng.random::<f64>() * (hi - lo)
                    })
                    .collect()
            })
            .collect();
        let nw = settings.n_weight_genes();
        for (slot, p) in initial.iter_mut().zip(seeds) {
            // A tied pair of a seed that is not symmetric starts at the mean of its two log10
            // weights (a symmetric one keeps its value).
            let log_w: [f64; N_WEIGHTS] =
                std::array::from_fn(|i| p.weights[i].log10().clamp(settings.lo, settings.hi));
            let weights = settings
                .tie
                .reduce(&log_w, |a, b| if a == b { a } else { 0.5 * (a + b) });
            *slot = (0..n)
                .map(|i| {
                    let (lo, hi) = settings.bounds(i);
                    match i.checked_sub(nw) {
                        None => weights[i],
                        // An extra variable the seed does not give starts at its box's middle.
                        Some(j) if p.extra[j] > 0.0 && p.extra[j].is_finite() => {
                            p.extra[j].log10().clamp(lo, hi)
                        }
                        Some(_) => 0.5 * (lo + hi),
                    }
                })
                .collect();
        }
        ParetoState {
            seeded: seeds.len().min(initial.len()),
            settings,
            reference,
            generation: 0,
            rng,
            population: Vec::new(),
            rank: Vec::new(),
            crowding: Vec::new(),
            initial,
            archive: Vec::new(),
            hypervolume: 0.0,
            evaluations: 0,
            history: Vec::new(),
            elapsed_s: 0.0,
        }
    }

    /// The design of genes `g`: 10^genes, each inside its box; a tied weight is a copy of
    /// its free mirror's value.
    pub fn point(&self, g: &Genes) -> Design {
        let value = |i: usize| {
            let (lo, hi) = self.settings.bounds(i);
            libm::pow(10.0, g[i]).clamp(libm::pow(10.0, lo), libm::pow(10.0, hi))
        };
        let nw = self.settings.n_weight_genes();
        let free: Vec<f64> = (0..nw).map(value).collect();
        let mut p = Design::weights(self.settings.tie.expand(&free));
        for j in 0..self.settings.extra.len() {
            p.extra[j] = value(nw + j);
        }
        p
    }

    pub fn finished(&self) -> bool {
        !self.population.is_empty() && self.generation + 1 >= self.settings.pareto.generations
    }

    /// The archive's objective vectors.
    pub fn front(&self) -> Vec<Vec<f64>> {
        self.archive
            .iter()
            .map(|m| m.outcome.objectives().to_vec())
            .collect()
    }

    /// The archive's hypervolume computed afresh (the state keeps it incrementally in
    /// `hypervolume`; with three objectives or fewer `check` compares the two).
    pub fn exact_hypervolume(&self) -> f64 {
        hypervolume(&self.front(), &self.reference)
    }

    /// Whether a state read from outside (a checkpoint) is one this code could have made; the
    /// message names the first inconsistency.
    pub fn check(&self) -> Result<(), String> {
        let s = &self.settings;
        s.pareto.validate().map_err(|e| e.to_string())?;
        let bad = |what: String| Err(format!("inconsistent state: {what}"));
        let n = s.pareto.population;
        let m = s.pareto.objectives.len();
        let in_box = |g: &Genes| {
            g.len() == s.n_genes()
                && g.iter().enumerate().all(|(i, x)| {
                    let (lo, hi) = s.bounds(i);
                    x.is_finite() && *x >= lo && *x <= hi
                })
        };
        if !(s.lo.is_finite() && s.hi.is_finite() && s.hi > s.lo) {
            return bad(format!("variable box [{}, {}]", s.lo, s.hi));
        }
        if s.extra.len() > crate::batch::MAX_EXTRA || !s.extra.iter().all(|b| b.is_valid()) {
            return bad(format!("{} extra variable boxes", s.extra.len()));
        }
        if let Err(e) = s.tie.validate() {
            return bad(e);
        }
        if self.reference.len() != m || self.reference.iter().any(|r| !r.is_finite()) {
            return bad(format!(
                "a reference point of {} values for {m} objectives",
                self.reference.len()
            ));
        }
        if self.population.is_empty() {
            if self.initial.len() != n || !self.initial.iter().all(in_box) {
                return bad("the initial designs".into());
            }
            if !self.history.is_empty() || !self.archive.is_empty() {
                return bad("history or archive before the first generation".into());
            }
        } else if self.population.len() != n
            || self.rank.len() != n
            || self.crowding.len() != n
            || !self.population.iter().all(|p| in_box(&p.genes))
        {
            return bad(format!("a population of {} for {n}", self.population.len()));
        }
        let objectives_ok = |o: &O| o.objectives().len() == m;
        if !self.population.iter().all(|p| objectives_ok(&p.outcome)) {
            return bad(format!("a member without {m} objectives"));
        }
        for (i, a) in self.archive.iter().enumerate() {
            let fine = in_box(&a.genes)
                && objectives_ok(&a.outcome)
                && a.outcome.violation() == 0.0
                && a.outcome.objectives().iter().all(|x| x.is_finite());
            if !fine {
                return bad(format!("archive design {i}"));
            }
        }
        if !(self.hypervolume.is_finite() && self.hypervolume >= 0.0) {
            return bad(format!("hypervolume {}", self.hypervolume));
        }
        if m <= 3 {
            let exact = self.exact_hypervolume();
            if (exact - self.hypervolume).abs() > 1e-9 * exact.max(1e-300) {
                return bad(format!(
                    "hypervolume {} for an archive whose hypervolume is {exact}",
                    self.hypervolume
                ));
            }
        }
        if (self.archive.len() as u64) > self.evaluations {
            return bad("more archived designs than evaluations".into());
        }
        if !self.population.is_empty() && self.history.len() != self.generation + 1 {
            return bad(format!(
                "{} history rows at generation {}",
                self.history.len(),
                self.generation
            ));
        }
        if self.seeded > n || !(self.elapsed_s.is_finite() && self.elapsed_s >= 0.0) {
            return bad("seeded count or elapsed time".into());
        }
        Ok(())
    }

    /// One step: generation 0 evaluates the initial population, every later call breeds,
    /// evaluates and selects one generation. A transaction: on error the state is unchanged.
    pub fn step(
        &mut self,
        eval: &mut dyn BatchEvaluator<O>,
        elapsed_s: f64,
    ) -> Result<(), BatchError> {
        let saved = self.clone();
        let r = self.step_inner(eval, elapsed_s);
        if r.is_err() {
            *self = saved;
        }
        r
    }

    fn step_inner(
        &mut self,
        eval: &mut dyn BatchEvaluator<O>,
        elapsed_s: f64,
    ) -> Result<(), BatchError> {
        if self.population.is_empty() {
            let genes = std::mem::take(&mut self.initial);
            let members = self.evaluate(genes, &[], eval, 0)?;
            let (rank, crowding) = ranks(&members);
            self.population = members;
            self.rank = rank;
            self.crowding = crowding;
        } else {
            let gen = self.generation + 1;
            let children = self.offspring();
            let parents = self.population.clone();
            let kids = self.evaluate(children, &parents, eval, gen as u32)?;
            let mut all = parents;
            all.extend(kids);
            let (chosen, rank, crowding) = survival(&all, self.settings.pareto.population);
            self.population = chosen.into_iter().map(|i| all[i].clone()).collect();
            self.rank = rank;
            self.crowding = crowding;
            self.generation = gen;
        }
        self.record(elapsed_s);
        Ok(())
    }

    /// Outcomes of `genes`: a design equal to one of `known` (or to an earlier one of the
    /// batch) reuses its outcome; the others are evaluated in one batch and archived.
    fn evaluate(
        &mut self,
        genes: Vec<Genes>,
        known: &[Member<O>],
        eval: &mut dyn BatchEvaluator<O>,
        generation: u32,
    ) -> Result<Vec<Member<O>>, BatchError> {
        let same = |a: &Genes, b: &Genes| a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
        let mut todo: Vec<Genes> = Vec::new();
        for g in &genes {
            if !known.iter().any(|k| same(&k.genes, g)) && !todo.iter().any(|t| same(t, g)) {
                todo.push(g.clone());
            }
        }
        let points: Vec<Design> = todo.iter().map(|g| self.point(g)).collect();
        let out = if points.is_empty() {
            Vec::new()
        } else {
            eval.evaluate_batch(generation, &points)?
        };
        if out.len() != todo.len() {
            return Err(BatchError::Failed(format!(
                "evaluator returned {} outcomes for {} candidates",
                out.len(),
                todo.len()
            )));
        }
        self.evaluations += todo.len() as u64;
        let fresh: Vec<Member<O>> = todo
            .into_iter()
            .zip(out)
            .map(|(genes, outcome)| Member { genes, outcome })
            .collect();
        for m in &fresh {
            self.archive_add(m);
        }
        Ok(genes
            .iter()
            .map(|g| {
                known
                    .iter()
                    .chain(&fresh)
                    .find(|k| same(&k.genes, g))
                    .expect("evaluated")
                    .clone()
            })
            .collect())
    }

    /// Adds a design to the archive if it is feasible and no archived design dominates or
    /// equals it; removes the ones it dominates.
    fn archive_add(&mut self, m: &Member<O>) {
        let o = m.outcome.objectives();
        if m.outcome.violation() != 0.0
            || o.len() != self.reference.len()
            || !o.iter().all(|x| x.is_finite())
        {
            return;
        }
        if self.archive.iter().any(|a| {
            let ao = a.outcome.objectives();
            dominates(ao, o) || ao == o
        }) {
            return;
        }
        let archived = self.archive.iter().map(|a| a.outcome.objectives());
        self.hypervolume += contribution(o, archived, &self.reference);
        self.archive
            .retain(|a| !dominates(o, a.outcome.objectives()));
        self.archive.push(m.clone());
    }

    /// Binary tournament on (rank, crowding distance); a tie goes to the first drawn.
    fn tournament(&mut self) -> usize {
        let n = self.population.len();
        let a = self.rng.random_range(0..n);
        let b = self.rng.random_range(0..n);
        let better = self.rank[b] < self.rank[a]
            || (self.rank[b] == self.rank[a] && self.crowding[b] > self.crowding[a]);
        if better {
            b
        } else {
            a
        }
    }

    fn offspring(&mut self) -> Vec<Genes> {
        let n = self.settings.pareto.population;
        let mut kids = Vec::with_capacity(n);
        while kids.len() < n {
            let (a, b) = (self.tournament(), self.tournament());
            let (mut c1, mut c2) = (
                self.population[a].genes.clone(),
                self.population[b].genes.clone(),
            );
            if self.rng.random::<f64>() < self.settings.pareto.crossover {
                sbx(&self.settings, &mut c1, &mut c2, &mut self.rng);
            }
            polynomial_mutation(&self.settings, &mut c1, &mut self.rng);
            polynomial_mutation(&self.settings, &mut c2, &mut self.rng);
            kids.push(c1);
            if kids.len() < n {
                kids.push(c2);
            }
        }
        kids
    }

    fn record(&mut self, elapsed_s: f64) {
        let feasible = self
            .population
            .iter()
            .filter(|p| p.outcome.violation() == 0.0)
            .count();
        self.history.push(ParetoRow {
            generation: self.generation,
            hypervolume: self.hypervolume,
            front_size: self.archive.len(),
            feasible_fraction: feasible as f64 / self.population.len() as f64,
            evaluations: self.evaluations,
            elapsed_s,
        });
    }
}

fn points<O: MultiScored>(members: &[Member<O>]) -> Vec<Point<'_>> {
    members
        .iter()
        .map(|m| Point {
            objectives: m.outcome.objectives(),
            violation: m.outcome.violation(),
        })
        .collect()
}

/// Rank and crowding of each member among `members`.
fn ranks<O: MultiScored>(members: &[Member<O>]) -> (Vec<usize>, Vec<f64>) {
    let p = points(members);
    let mut rank = vec![0; p.len()];
    let mut crowd = vec![0.0; p.len()];
    for (r, front) in non_dominated_sort(&p).iter().enumerate() {
        let d = crowding_distance(&p, front);
        for (k, &i) in front.iter().enumerate() {
            rank[i] = r;
            crowd[i] = d[k];
        }
    }
    (rank, crowd)
}

/// NSGA-II's survival: whole fronts while they fit, then the last front's most isolated
/// members (crowding distance, descending; ties by index). Returns the chosen indices with
/// their rank and crowding distance (computed on the whole front, as Deb and pymoo do).
fn survival<O: MultiScored>(all: &[Member<O>], n: usize) -> (Vec<usize>, Vec<usize>, Vec<f64>) {
    let p = points(all);
    let mut chosen = Vec::with_capacity(n);
    let mut rank = Vec::with_capacity(n);
    let mut crowd = Vec::with_capacity(n);
    for (r, front) in non_dominated_sort(&p).iter().enumerate() {
        if chosen.len() >= n {
            break;
        }
        let d = crowding_distance(&p, front);
        let mut order: Vec<usize> = (0..front.len()).collect();
        if chosen.len() + front.len() > n {
            order.sort_by(|&a, &b| d[b].total_cmp(&d[a]).then(a.cmp(&b)));
            order.truncate(n - chosen.len());
        }
        for k in order {
            chosen.push(front[k]);
            rank.push(r);
            crowd.push(d[k]);
        }
    }
    (chosen, rank, crowd)
}

/// Simulated binary crossover, bounded, as pymoo's `SBX` (per variable with probability 0.5,
/// the two children's values exchanged with probability 0.5).
fn sbx(s: &ParetoSettings, a: &mut Genes, b: &mut Genes, rng: &mut ChaCha8Rng) {
    let eta = s.pareto.eta_c;
    for i in 0..a.len() {
        let (xl, xu) = s.bounds(i);
        if rng.random::<f64>() >= 0.5 || (a[i] - b[i]).abs() <= 1e-14 {
            continue;
        }
        let (y1, y2) = (a[i].min(b[i]), a[i].max(b[i]));
        let delta = y2 - y1;
        let u: f64 = rng.random();
        let betaq = |beta: f64| {
            let alpha = 2.0 - libm::pow(beta, -(eta + 1.0));
            if u <= 1.0 / alpha {
                libm::pow(u * alpha, 1.0 / (eta + 1.0))
            } else {
                libm::pow(1.0 / (2.0 - u * alpha), 1.0 / (eta + 1.0))
            }
        };
        let mut c1 = 0.5 * ((y1 + y2) - betaq(1.0 + 2.0 * (y1 - xl) / delta) * delta);
        let mut c2 = 0.5 * ((y1 + y2) + betaq(1.0 + 2.0 * (xu - y2) / delta) * delta);
        if rng.random::<f64>() < 0.5 {
            std::mem::swap(&mut c1, &mut c2);
        }
        a[i] = c1.clamp(xl, xu);
        b[i] = c2.clamp(xl, xu);
    }
}

/// Polynomial mutation, bounded, as pymoo's `PM`.
fn polynomial_mutation(s: &ParetoSettings, x: &mut Genes, rng: &mut ChaCha8Rng) {
    let eta = s.pareto.eta_m;
    let pow = 1.0 / (eta + 1.0);
    for (i, v) in x.iter_mut().enumerate() {
        let (xl, xu) = s.bounds(i);
        if rng.random::<f64>() >= s.mutation_rate {
            continue;
        }
        let (d1, d2) = ((*v - xl) / (xu - xl), (xu - *v) / (xu - xl));
        let u: f64 = rng.random();
        let dq = if u <= 0.5 {
            let val = 2.0 * u + (1.0 - 2.0 * u) * libm::pow(1.0 - d1, eta + 1.0);
            libm::pow(val, pow) - 1.0
        } else {
            let val = 2.0 * (1.0 - u) + 2.0 * (u - 0.5) * libm::pow(1.0 - d2, eta + 1.0);
            1.0 - libm::pow(val, pow)
        };
        *v = (*v + dq * (xu - xl)).clamp(xl, xu);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pareto::settings::ParetoConfig;

    /// A stand-in outcome.
    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    struct Two {
        f: Vec<f64>,
        cv: f64,
    }
    impl MultiScored for Two {
        fn objectives(&self) -> &[f64] {
            &self.f
        }
        fn violation(&self) -> f64 {
            self.cv
        }
    }

    /// A ZDT1-like problem on the first two variables (scaled to [0, 1]), with a constraint
    /// that cuts off part of the front; known front f2 = 1 − √f1 where feasible.
    struct Zdt;
    impl BatchEvaluator<Two> for Zdt {
        fn evaluate_batch(&mut self, _g: u32, w: &[Design]) -> Result<Vec<Two>, BatchError> {
            Ok(w.iter()
                .map(|p| {
                    let x: Vec<f64> = p.weights.iter().map(|v| v.log10() / 15.0).collect();
                    let g = 1.0 + 9.0 * x[1..].iter().sum::<f64>() / 14.0;
                    let f1 = x[0];
                    let f2 = g * (1.0 - (f1 / g).sqrt());
                    Two {
                        f: vec![f1, f2],
                        cv: (0.1 - f1).max(0.0),
                    }
                })
                .collect())
        }
        fn describe(&self) -> String {
            "zdt".into()
        }
    }

    struct FailAt(usize, usize);
    impl BatchEvaluator<Two> for FailAt {
        fn evaluate_batch(&mut self, g: u32, w: &[Design]) -> Result<Vec<Two>, BatchError> {
            self.1 += 1;
            if self.1 == self.0 {
                return Err(BatchError::Interrupted);
            }
            Zdt.evaluate_batch(g, w)
        }
        fn describe(&self) -> String {
            "fail".into()
        }
    }

    fn settings(generations: usize) -> ParetoSettings {
        let c = ParetoConfig {
            population: 40,
            generations,
            objectives: vec![vec!["a".into()], vec!["b".into()]],
            names: vec![],
            ..ParetoConfig::default()
        };
        ParetoSettings::new(&c, 1.0, 1e15)
    }

    fn run(s: ParetoSettings) -> ParetoState<Two> {
        let mut st = ParetoState::new(s, vec![1.1, 1.1], &[]);
        while !st.finished() {
            st.step(&mut Zdt, 0.0).unwrap();
        }
        st
    }

    #[test]
    fn converges_toward_the_known_front_and_keeps_a_valid_archive() {
        let st = run(settings(120));
        st.check().unwrap();
        // The true front's hypervolume against (1.1, 1.1): f1 in [0.1, 1] under
        // 1.1 − (1 − √f1), plus the strip f1 in [1, 1.1] under the design (1, 0).
        let exact = 0.9 * 0.1 + 2.0 / 3.0 * (1.0 - 0.1f64.powf(1.5)) + 0.1 * 1.1;
        let hv = st.hypervolume;
        assert!((hv - st.exact_hypervolume()).abs() < 1e-12 * hv);
        assert!(
            hv > 0.97 * exact && hv <= exact * (1.0 + 1e-9),
            "{hv} vs {exact}"
        );
        // The archive is mutually non-dominated and feasible; the history's hypervolume
        // never decreases (the archive only gains).
        for a in &st.archive {
            assert_eq!(a.outcome.cv, 0.0);
            for b in &st.archive {
                assert!(!dominates(&a.outcome.f, &b.outcome.f));
            }
        }
        assert!(st
            .history
            .windows(2)
            .all(|w| w[1].hypervolume >= w[0].hypervolume));
        assert_eq!(st.history.len(), 120);
        assert!(st.evaluations <= 40 * 120);
    }

    #[test]
    fn resumes_bit_for_bit_and_an_interrupted_step_changes_nothing() {
        let a = run(settings(30));
        let mut b = ParetoState::new(settings(30), vec![1.1, 1.1], &[]);
        let mut failing = FailAt(7, 0);
        let mut interrupted = false;
        while !b.finished() {
            let before = bincode::serde::encode_to_vec(&b, bincode::config::standard()).unwrap();
            if b.step(&mut failing, 0.0).is_err() {
                let after = bincode::serde::encode_to_vec(&b, bincode::config::standard()).unwrap();
                assert_eq!(before, after);
                interrupted = true;
            }
            if b.generation == 11 {
                let (c, _): (ParetoState<Two>, usize) =
                    bincode::serde::decode_from_slice(&before, bincode::config::standard())
                        .unwrap();
                c.check().unwrap();
            }
        }
        assert!(interrupted);
        let bytes = |s: &ParetoState<Two>| {
            bincode::serde::encode_to_vec(s, bincode::config::standard()).unwrap()
        };
        assert_eq!(bytes(&a), bytes(&b));
    }

    #[test]
    fn operators_stay_in_the_box() {
        let s = settings(2);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..2000 {
            let mut a: Genes = (0..15).map(|_| rng.random::<f64>() * 15.0).collect();
            let mut b: Genes = (0..15).map(|_| rng.random::<f64>() * 15.0).collect();
            sbx(&s, &mut a, &mut b, &mut rng);
            polynomial_mutation(&s, &mut a, &mut rng);
            assert!(a.iter().chain(&b).all(|x| (0.0..=15.0).contains(x)));
        }
    }

    /// With the tie every design NSGA-II evaluates (random, seeded asymmetric, SBX, polynomial
    /// mutation, clamped to the box) keeps w_left == w_right bit for bit, and a tied run resumes
    /// bit for bit.
    #[test]
    fn a_tied_search_evaluates_only_tied_weights_and_resumes_bit_for_bit() {
        let tie = crate::tie::WeightTie::new(&[(1, 2), (3, 4), (5, 6), (7, 8), (11, 12), (13, 14)])
            .unwrap();
        struct Check(crate::tie::WeightTie, u64);
        impl BatchEvaluator<Two> for Check {
            fn evaluate_batch(&mut self, g: u32, w: &[Design]) -> Result<Vec<Two>, BatchError> {
                assert!(w.iter().all(|p| self.0.holds(&p.weights)), "untied design");
                self.1 += w.len() as u64;
                Zdt.evaluate_batch(g, w)
            }
            fn describe(&self) -> String {
                "check".into()
            }
        }
        let s = settings(30).with_tie(tie.clone());
        assert_eq!((s.n_genes(), s.mutation_rate), (9, 1.0 / 9.0));
        let mut seed = Design::weights([1e3; 15]);
        seed.weights[4] = 1e7;
        let mut a = ParetoState::new(s.clone(), vec![1.1, 1.1], &[seed]);
        a.check().unwrap();
        assert_eq!(a.initial[0].len(), 9);
        // Variable 2 is e3/e4 (weights 3 and 4): the mean of log10 1e3 and 1e7.
        assert!((a.initial[0][2] - 5.0).abs() < 1e-12, "{:?}", a.initial[0]);
        let mut rec = Check(tie.clone(), 0);
        let mut mid = None;
        while !a.finished() {
            a.step(&mut rec, 0.0).unwrap();
            if a.generation == 11 {
                mid = Some(bincode::serde::encode_to_vec(&a, bincode::config::standard()).unwrap());
            }
        }
        a.check().unwrap();
        assert_eq!(rec.1, a.evaluations);
        assert!(a
            .archive
            .iter()
            .all(|m| tie.holds(&a.point(&m.genes).weights)));
        let (mut c, _): (ParetoState<Two>, usize) =
            bincode::serde::decode_from_slice(&mid.unwrap(), bincode::config::standard()).unwrap();
        while !c.finished() {
            c.step(&mut rec, 0.0).unwrap();
        }
        let bytes = |s: &ParetoState<Two>| {
            bincode::serde::encode_to_vec(s, bincode::config::standard()).unwrap()
        };
        assert_eq!(bytes(&a), bytes(&c));
    }
}
