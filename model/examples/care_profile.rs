//! Runs the benchmark's CARE solve (22 states, 4 inputs, Bryson weights) a given number of
//! times, for instruction-count profiling: `valgrind --tool=callgrind target/release/examples/care_profile 20`.

use hmas_model::compare::bryson_for;
use hmas_model::config::{Config, EvaluatorKind, ScenarioKind};
use hmas_model::evaluator::Evaluator;
use std::hint::black_box;

fn main() {
    let reps: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(20);
    if std::env::var_os("CARE_SEQ").is_some() {
        faer::set_global_parallelism(faer::Par::Seq);
    }
    let cfg = Config::default();
    let st = Evaluator::new(&cfg, EvaluatorKind::Stationary, ScenarioKind::Random).unwrap();
    let w = bryson_for(&cfg).unwrap();
    let (q, r, n) = st.design.weighting(&w);
    let plant = &st.plant;
    // Batches of 50 solves: the median and the fastest batch (the VM is noisy).
    let mut steps = 0;
    let mut dsteps = 0;
    let mut res = 0.0;
    let mut batches = Vec::new();
    let mut done = 0;
    while done < reps {
        let len = 50.min(reps - done);
        let t0 = std::time::Instant::now();
        for _ in 0..len {
            let s = hmas_model::riccati::care(
                black_box(plant.a.as_ref()),
                plant.b_u.as_ref(),
                q.as_ref(),
                r.as_ref(),
                Some(n.as_ref()),
            )
            .unwrap();
            steps = s.newton_steps;
            dsteps = s.doubling_steps;
            res = s.residual;
        }
        batches.push(t0.elapsed().as_secs_f64() * 1e6 / len as f64);
        done += len;
    }
    batches.sort_by(|a, b| a.total_cmp(b));
    println!(
        "{reps} solves: median {:.1} µs, fastest batch {:.1} µs; doubling steps {dsteps}, newton steps {steps}, residual {res:.3e}",
        batches[batches.len() / 2],
        batches[0]
    );
}
