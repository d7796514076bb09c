//! Benchmarks of the physics core (one core): the Riccati solve alone, one stationary
//! evaluation, one 20 s time-domain evaluation at 1 ms, and the whole fitness call, full-state
//! and LQG.
//! Run: `cargo bench -p hmas-model --bench core`.

use criterion::{criterion_group, criterion_main, Criterion};
use hmas_model::closed_loop::ClosedLoop;
use hmas_model::compare::bryson_for;
use hmas_model::config::{Config, EvaluatorKind, ScenarioKind};
use hmas_model::evaluator::Evaluator;
use std::hint::black_box;

fn benches(c: &mut Criterion) {
    let cfg = Config::default();
    let st = Evaluator::new(&cfg, EvaluatorKind::Stationary, ScenarioKind::Random).unwrap();
    let td = Evaluator::new(&cfg, EvaluatorKind::Time, ScenarioKind::Random).unwrap();
    let w = bryson_for(&cfg).unwrap();
    let sol = st.lqr(&w).unwrap();
    let (q, r, n) = st.design.weighting(&w);
    let plant = &st.plant;
    c.bench_function("care (22 states, 4 inputs, Bryson weights)", |b| {
        b.iter(|| {
            hmas_model::riccati::care(
                plant.a.as_ref(),
                plant.b_u.as_ref(),
                q.as_ref(),
                r.as_ref(),
                Some(n.as_ref()),
            )
            .unwrap()
        })
    });
    let cl = ClosedLoop::new(plant, &sol.k);
    c.bench_function("stationary RMS (one closed loop)", |b| {
        b.iter(|| st.nominal().response.rms(black_box(&cl)).unwrap())
    });
    c.bench_function("time-domain RMS (20 s at 1 ms)", |b| {
        b.iter(|| td.nominal().response.rms(black_box(&cl)).unwrap())
    });
    c.bench_function("fitness evaluate (CARE + stationary)", |b| {
        b.iter(|| st.evaluate(black_box(&w)))
    });
    // The same fitness with the gain acting on the Kalman filter's estimate (default sensors):
    // a 48-state loop, the road part by the same integral and the noise part by a Lyapunov
    // equation. Target: at most 3× the full-state evaluation above.
    let lqg = st.with_law(hmas_model::config::ControlLaw::Lqg).unwrap();
    c.bench_function(
        "fitness evaluate LQG (CARE + 48-state stationary + noise)",
        |b| b.iter(|| lqg.evaluate(black_box(&w))),
    );
}

criterion_group! {
    name = core;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(4));
    targets = benches
}
criterion_main!(core);
