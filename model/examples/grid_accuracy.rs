//! The stationary grid's accuracy and size on the GA's weight box: for N log-uniform draws from
//! [1, 1e15]^15 (ChaCha8, seed S) the evaluator's grid against 100× the nodes with plain
//! Gauss–Legendre everywhere (2400 points per decade, no Filon panels). Prints the mean node
//! count (and Filon nodes), the eight-lane solves per evaluation (two plain nodes or one Filon
//! node each), the worst, 99th-percentile and median relative RMS error of any index or force
//! per design, and the worst mean-square error of the Bryson and the best known design.
//! Run: `cargo run --release -p hmas-model --example grid_accuracy -- 1500 29`.

use hmas_model::closed_loop::ClosedLoop;
use hmas_model::compare::bryson_for;
use hmas_model::config::{Config, EvaluatorKind, ScenarioKind, N_WEIGHTS};
use hmas_model::control::REFERENCE_DESIGN;
use hmas_model::evaluator::{Evaluator, Response};
use rand::{RngExt, SeedableRng};

fn main() {
    let arg = |i: usize, default: u64| {
        std::env::args()
            .nth(i)
            .and_then(|s| s.parse().ok())
            .unwrap_or(default)
    };
    let (draws, seed) = ((arg(1, 300) as usize).max(1), arg(2, 29));
    let cfg = Config::default();
    let ev = Evaluator::new(&cfg, EvaluatorKind::Stationary, ScenarioKind::Random).unwrap();
    let Response::Stationary(grid) = &ev.nominal().response else {
        unreachable!("a stationary evaluator")
    };
    let dense = grid.dense();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let (mut errs, mut nodes, mut filon) = (Vec::new(), 0usize, 0usize);
    let mut tried = 0;
    while errs.len() < draws {
        tried += 1;
        let w: [f64; N_WEIGHTS] = std::array::from_fn(|_| 10f64.powf(15.0 * rng.random::<f64>()));
        let Ok(sol) = ev.lqr(&w) else { continue };
        let cl = ClosedLoop::new(&ev.plant, &sol.k);
        let Ok(e) = grid.grid_error(&dense, &cl) else {
            continue;
        };
        nodes += e.nodes;
        filon += e.filon;
        errs.push(e.rms);
    }
    errs.sort_by(|a, b| a.total_cmp(b));
    let mut typical = 0.0f64;
    for w in [bryson_for(&cfg).unwrap(), REFERENCE_DESIGN] {
        let cl = ClosedLoop::new(&ev.plant, &ev.lqr(&w).unwrap().k);
        typical = typical.max(grid.grid_error(&dense, &cl).unwrap().mean_square);
    }
    let n = draws as f64;
    let (nodes, filon) = (nodes as f64 / n, filon as f64 / n);
    println!(
        "{draws} stable designs of {tried} draws (seed {seed}): {nodes:.1} nodes ({filon:.1} Filon), \
         {:.1} eight-lane solves per evaluation; RMS error against the dense grid: worst {:.2e}, \
         99th percentile {:.2e}, median {:.2e}; Bryson and best design, worst mean square {typical:.2e}",
        (nodes - filon) / 2.0 + filon,
        errs[draws - 1],
        errs[(draws - 1) * 99 / 100],
        errs[draws / 2],
    );
}
