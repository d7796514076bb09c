//! The cost of the margin constraint: one thread, the same log-uniform weight sets, the default
//! evaluation with and without `[fitness] min_disk_margin`.
//!
//!     cargo run --release -p hmas-model --example margin_cost [-- N]

use hmas_model::config::Config;
use hmas_model::evaluator::Evaluator;
use rand::{RngExt, SeedableRng};

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(300);
    let cfg = Config::default();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let sets: Vec<[f64; 15]> = (0..n)
        .map(|_| std::array::from_fn(|_| 10f64.powf(rng.random_range(0.0..15.0))))
        .collect();
    let plain = Evaluator::from_config(&cfg).unwrap();
    let mut with = cfg.clone();
    with.fitness.min_disk_margin = 2.0 / 3.0;
    let margin = Evaluator::from_config(&with).unwrap();
    {
        let c = &plain.conditions[0];
        let modal = hmas_model::margins::Modal::new(&c.plant.a, &c.plant.b_u).unwrap();
        let mut acc = [0.0; 5];
        for w in &sets {
            let Ok(sol) = plain.lqr(w) else { continue };
            let sys = hmas_model::margins::state_feedback(&c.plant.a, &c.plant.b_u, &sol.k);
            let s = hmas_model::margins::profile_stages(sys, Some(&modal));
            for i in 0..5 {
                acc[i] += s[i] / n as f64;
            }
        }
        use std::sync::atomic::Ordering::Relaxed;
        println!(
            "sigmas {} opts {}",
            hmas_model::margins::cplx::SIGMAS.load(Relaxed) / n,
            hmas_model::margins::cplx::OPTS.load(Relaxed) / n
        );
        println!(
            "stages (ms): eig {:.3} residues {:.3} sweep {:.3} multiloop {:.3}; points {:.0}",
            acc[0] * 1e3,
            acc[1] * 1e3,
            acc[2] * 1e3,
            acc[3] * 1e3,
            acc[4]
        );
    }
    for _round in 0..2 {
        for (name, ev) in [("plain", &plain), ("min_disk_margin", &margin)] {
            let t = std::time::Instant::now();
            let mut ok = 0;
            let mut met = 0;
            for w in &sets {
                let o = ev.evaluate(w);
                ok += usize::from(o.status == hmas_model::evaluator::Status::Ok);
                met += usize::from(o.margin >= 2.0 / 3.0);
            }
            let per = t.elapsed().as_secs_f64() / n as f64;
            println!(
                "{name:>16}: {:.3} ms per evaluation ({ok} ok, {met} with α ≥ 2/3)",
                per * 1e3
            );
        }
    }
}

#[allow(dead_code)]
fn stages() {}
