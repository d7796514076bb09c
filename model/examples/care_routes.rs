//! The two CARE routes on the GA's weight box: for N log-uniform draws from [1, 1e15]^15
//! (seed 7) each CARE is solved by the doubling route (with the Schur fallback, the default)
//! and by the Hamiltonian Schur route alone; prints how often doubling fell back, the mean
//! doubling steps, the Newton–Kleinman steps each route needed, the largest relative K
//! difference between them and the mean solve time.
//! Run: `cargo run --release -p hmas-worker --example care_routes 300`.

use hmas_model::config::{Config, EvaluatorKind, ScenarioKind, N_WEIGHTS};
use hmas_model::evaluator::Evaluator;
use hmas_model::riccati::{care_with, CareOptions, CareRoute};
use rand::{RngExt, SeedableRng};
use std::time::Instant;

fn main() {
    faer::set_global_parallelism(faer::Par::Seq);
    let draws: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(300);
    let cfg = Config::default();
    let st = Evaluator::new(&cfg, EvaluatorKind::Stationary, ScenarioKind::Random).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let (mut fallback, mut disagree, mut worst_dk) = (0, 0, 0.0f64);
    let (mut newton_schur, mut newton_doubling, mut doubling_steps) = (0, 0, 0);
    let (mut t_schur, mut t_doubling) = (0.0, 0.0);
    for _ in 0..draws {
        let w: [f64; N_WEIGHTS] = std::array::from_fn(|_| 10f64.powf(15.0 * rng.random::<f64>()));
        let (q, r, nn) = st.design.weighting(&w);
        let solve = |doubling| {
            let t = Instant::now();
            let s = care_with(
                st.plant.a.as_ref(),
                st.plant.b_u.as_ref(),
                q.as_ref(),
                r.as_ref(),
                Some(nn.as_ref()),
                CareOptions {
                    doubling,
                    ..Default::default()
                },
            );
            (s, t.elapsed().as_secs_f64())
        };
        let (schur, ts) = solve(false);
        let (fast, td) = solve(true);
        t_schur += ts;
        t_doubling += td;
        match (schur, fast) {
            (Ok(a), Ok(b)) => {
                worst_dk = worst_dk.max((&a.k - &b.k).norm_l2() / a.k.norm_l2());
                newton_schur += a.newton_steps;
                newton_doubling += b.newton_steps;
                doubling_steps += b.doubling_steps;
                fallback += usize::from(b.route == CareRoute::Schur);
            }
            (Err(a), Err(b)) if a.code() == b.code() => {}
            (a, b) => {
                disagree += 1;
                eprintln!(
                    "routes disagree: schur {:?} / doubling {:?}",
                    a.err(),
                    b.err()
                );
            }
        }
    }
    println!("{draws} draws from the weight box:");
    println!(
        "  doubling fell back to Schur: {fallback}; routes disagreeing on success: {disagree}"
    );
    println!(
        "  mean doubling steps {:.2}; Newton–Kleinman steps in all: Schur route {newton_schur}, doubling route {newton_doubling}",
        doubling_steps as f64 / draws as f64
    );
    println!("  largest relative K difference {worst_dk:.2e}");
    println!(
        "  mean solve time: Schur route {:.0} µs, doubling route {:.0} µs",
        t_schur / draws as f64 * 1e6,
        t_doubling / draws as f64 * 1e6
    );
}
