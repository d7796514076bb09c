//! Weights the searches keep equal: `[ga] tie_left_right` makes each weight of a left corner
//! and the weight of its right mirror one design variable (which weights mirror which is the
//! caller's business: the coordinator derives the pairs from the model's index names).
//!
//! The tie is built into the genome rather than restored after each variation: a tied search
//! has fewer variables (15 − pairs), and a point is made from its variables by
//! [`WeightTie::expand`], which copies each free weight into its mirror. So every variation
//! (the initial population, crossover, mutation, the pattern search's polls and their
//! rounding and clamping to the box, NSGA-II's SBX and polynomial mutation) acts on the free
//! variables only, and every evaluated weight set satisfies `w[left] == w[right]` bit for bit
//! by construction: there is no repair step that a new operator could forget. It also keeps
//! the search honest about its size (the default mutation rates count the free variables), and
//! two genomes never decode to the same tied point, so the caches see no duplicates.

use crate::batch::{WeightSet, N_WEIGHTS};
use serde::{Deserialize, Serialize};

/// Which of the 15 weights are searched and which copy another. Each pair `(free, copy)` has
/// `free < copy`; a weight is in at most one pair. Empty: every weight is its own variable.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct WeightTie {
    pairs: Vec<(usize, usize)>,
}

impl WeightTie {
    /// No tie: the 15 weights are 15 variables.
    pub fn none() -> Self {
        Self::default()
    }

    /// The tie of `pairs` (weight indices); refused when an index is out of range, a pair is
    /// not ordered or a weight appears twice.
    pub fn new(pairs: &[(usize, usize)]) -> Result<Self, String> {
        let t = WeightTie {
            pairs: pairs.to_vec(),
        };
        t.validate()?;
        Ok(t)
    }

    /// Whether the pairs are ones [`WeightTie::new`] accepts (also for a state read back from
    /// a checkpoint).
    pub fn validate(&self) -> Result<(), String> {
        let mut seen = [false; N_WEIGHTS];
        for &(a, b) in &self.pairs {
            if !(a < b && b < N_WEIGHTS) {
                return Err(format!(
                    "tied weights ({a}, {b}): need free < copy < {N_WEIGHTS}"
                ));
            }
            for i in [a, b] {
                if std::mem::replace(&mut seen[i], true) {
                    return Err(format!("weight {i} is tied twice"));
                }
            }
        }
        Ok(())
    }

    pub fn pairs(&self) -> &[(usize, usize)] {
        &self.pairs
    }

    pub fn is_tied(&self) -> bool {
        !self.pairs.is_empty()
    }

    /// Searched weight variables: 15 less one per pair.
    pub fn n_free(&self) -> usize {
        N_WEIGHTS - self.pairs.len()
    }

    /// The weight index of each variable, ascending (the copies left out).
    pub fn free(&self) -> Vec<usize> {
        (0..N_WEIGHTS)
            .filter(|i| !self.pairs.iter().any(|p| p.1 == *i))
            .collect()
    }

    /// For each of the 15 weights, the variable it takes its value from.
    pub fn source(&self) -> [usize; N_WEIGHTS] {
        let free = self.free();
        std::array::from_fn(|i| {
            let w = self.pairs.iter().find(|p| p.1 == i).map_or(i, |p| p.0);
            free.iter().position(|f| *f == w).expect("a free weight")
        })
    }

    /// The 15 weights of the variables `vars` (at least [`WeightTie::n_free`] of them; the
    /// rest are not weights): each copy is its free weight's value, bit for bit.
    pub fn expand(&self, vars: &[f64]) -> WeightSet {
        let src = self.source();
        std::array::from_fn(|i| vars[src[i]])
    }

    /// The variables of 15 values, each pair merged by `merge(free, copy)` (e.g. the mean of
    /// two lattice coordinates): how a seed that is not symmetric enters a tied search.
    pub fn reduce<T: Copy>(&self, values: &[T; N_WEIGHTS], merge: impl Fn(T, T) -> T) -> Vec<T> {
        self.free()
            .into_iter()
            .map(|i| match self.pairs.iter().find(|p| p.0 == i) {
                Some(&(a, b)) => merge(values[a], values[b]),
                None => values[i],
            })
            .collect()
    }

    /// Whether `w` keeps the tie bit for bit.
    pub fn holds(&self, w: &WeightSet) -> bool {
        self.pairs
            .iter()
            .all(|&(a, b)| w[a].to_bits() == w[b].to_bits())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn expand_copies_and_reduce_merges() {
        let t = WeightTie::new(&[(1, 2), (3, 4), (11, 12)]).unwrap();
        assert_eq!(t.n_free(), 12);
        assert_eq!(t.free(), [0, 1, 3, 5, 6, 7, 8, 9, 10, 11, 13, 14]);
        let vars: Vec<f64> = (0..12).map(|k| k as f64 + 0.5).collect();
        let w = t.expand(&vars);
        assert!(t.holds(&w));
        assert_eq!((w[1], w[2], w[12], w[14]), (1.5, 1.5, 9.5, 11.5));
        assert_eq!(t.reduce(&w, |a, _| a), vars);
        let v: [f64; 15] = std::array::from_fn(|i| i as f64);
        let r = t.reduce(&v, |a, b| 0.5 * (a + b));
        assert_eq!((r[1], r[2], r[9]), (1.5, 3.5, 11.5));
        let none = WeightTie::none();
        assert_eq!(none.expand(&v), v);
        assert!(WeightTie::new(&[(2, 1)]).is_err());
        assert!(WeightTie::new(&[(1, 2), (2, 3)]).is_err());
        assert!(WeightTie::new(&[(1, 15)]).is_err());
    }
}
