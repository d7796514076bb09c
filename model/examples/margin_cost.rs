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
    let mut lqg = cfg.clone();
    lqg.control.controller = hmas_model::config::ControlLaw::Lqg;
    lqg.sensing.process_noise = 1.0;
    lqg.sensing.input_noise = 100.0;
    let lqg_plain = Evaluator::from_config(&lqg).unwrap();
    lqg.fitness.min_disk_margin = 2.0 / 3.0;
    let lqg_margin = Evaluator::from_config(&lqg).unwrap();
    for _round in 0..2 {
        for (name, ev) in [
            ("plain", &plain),
            ("min_disk_margin", &margin),
            ("lqg", &lqg_plain),
            ("lqg + margin", &lqg_margin),
        ] {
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
