//! Evaluations per second through each backend of the GA's `BatchEvaluator`, on the real
//! fitness (CARE + stationary RMS) and the same 1 200 log-uniform weight sets in batches of 100:
//! in-process threads vs the iceoryx2 pool with 1 and 2 worker processes.
//! Run: `cargo build --release && cargo bench -p hmas-coordinator --bench throughput`.

use hmas::config::{Config, DEFAULT_CONFIG};
use hmas::evaluator::Evaluator;
use hmas_coordinator::batch::{BatchEvaluator, InProcess, WeightSet};
use hmas_coordinator::pool::{Pool, PoolConfig};
use rand::{RngExt, SeedableRng};
use std::sync::Arc;
use std::time::Instant;

fn rate(be: &mut dyn BatchEvaluator, sets: &[WeightSet]) -> f64 {
    // Warm-up batch, then the timed ones.
    be.evaluate_batch(0, &sets[..100]).unwrap();
    let t = Instant::now();
    for (g, chunk) in sets.chunks(100).enumerate() {
        let out = be.evaluate_batch(g as u32 + 1, chunk).unwrap();
        assert_eq!(out.len(), chunk.len());
    }
    sets.len() as f64 / t.elapsed().as_secs_f64()
}

fn main() {
    if std::env::args().any(|a| a == "--list") {
        return;
    }
    let cfg = Config::default();
    let ev = Arc::new(Evaluator::from_config(&cfg).unwrap());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let sets: Vec<WeightSet> = (0..1200)
        .map(|_| std::array::from_fn(|_| 10f64.powf(15.0 * rng.random::<f64>())))
        .collect();
    let dir = std::env::temp_dir().join(format!("hmas-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cfg_path = dir.join("config.toml");
    std::fs::write(&cfg_path, DEFAULT_CONFIG).unwrap();

    let mut rows = Vec::new();
    for threads in [1, 2] {
        let mut be = InProcess::new(ev.clone(), threads);
        rows.push((be.describe(), rate(&mut be, &sets)));
    }
    for workers in [1, 2] {
        let mut pool = Pool::spawn(&cfg_path, cfg.model_hash(), workers, PoolConfig::default())
            .expect("pool (build the worker first: cargo build --release)");
        rows.push((pool.describe(), rate(&mut pool, &sets)));
    }
    println!("| backend | evaluations/s |");
    println!("|---|---|");
    for (name, r) in &rows {
        println!("| {name} | {r:.0} |");
    }
    println!();
    println!(
        "pool overhead, 1 worker vs 1 in-process thread: {:+.1} %",
        100.0 * (rows[0].1 / rows[2].1 - 1.0)
    );
    println!(
        "pool scaling, 2 workers vs 1: {:.2}×",
        rows[3].1 / rows[2].1
    );
    let _ = std::fs::remove_dir_all(&dir);
}
