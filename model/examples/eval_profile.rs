//! Splits the fitness call into its CARE and stationary parts over a fixed set of candidates
//! (`control::REFERENCE_DESIGN`, Bryson's, and log-uniform draws from the weight box), for
//! profiling: `cargo run --release -p hmas-worker --example eval_profile [N]`.
//! `DUMP=1` prints every candidate's H (to compare two builds); `PPD=n` overrides the
//! stationary grid density; `FILON=θ` the Filon threshold (timing only: the passive reference
//! keeps the default, so H is then not comparable); `BEST=1` prints the reference design's
//! RMS; `BANDS=1` its stationary quadrature error per frequency band against a 100× denser
//! plain grid; `NEWTON=1` what the Newton–Kleinman refinement changes (residual, K, H).

use hmas_model::closed_loop::ClosedLoop;
use hmas_model::compare::bryson_for;
use hmas_model::config::{Config, EvaluatorKind, ScenarioKind, N_WEIGHTS};
use hmas_model::evaluator::{Evaluator, Response};
use std::time::Instant;

fn main() {
    faer::set_global_parallelism(faer::Par::Seq);
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(200);
    let mut cfg = Config::default();
    if let Some(p) = std::env::var("PPD").ok().and_then(|s| s.parse().ok()) {
        cfg.evaluator.points_per_decade = p;
    }
    let filon_env: Option<f64> = std::env::var("FILON").ok().and_then(|s| s.parse().ok());
    let mut st = Evaluator::new(&cfg, EvaluatorKind::Stationary, ScenarioKind::Random).unwrap();
    if let (Some(t), Response::Stationary(s)) = (
        filon_env,
        &mut std::sync::Arc::make_mut(&mut st.conditions)[0].response,
    ) {
        s.filon_above = t;
    }
    let best = hmas_model::control::REFERENCE_DESIGN;
    if std::env::var_os("BANDS").is_some() {
        let sol = st.lqr(&best).unwrap();
        let cl = ClosedLoop::new(&st.plant, &sol.k);
        let Response::Stationary(base) = &st.nominal().response else {
            unreachable!()
        };
        let poles = cl.poles().unwrap();
        for (fa, fb) in [
            (0.01, 0.1),
            (0.1, 1.0),
            (1.0, 3.0),
            (3.0, 10.0),
            (10.0, 30.0),
            (30.0, 100.0),
            (100.0, 1000.0),
        ] {
            // The reference: 100× the nodes, every panel plain Gauss–Legendre (no Filon rule).
            let mk = |ppd, filon_above| hmas_model::stationary::Stationary {
                f_min: fa,
                f_max: fb,
                points_per_decade: ppd,
                filon_above,
                ..base.clone()
            };
            let a = mk(24, base.filon_above).rms(&cl).unwrap();
            let b = mk(2400, f64::INFINITY).rms(&cl).unwrap();
            let (na, nb) = (
                mk(24, base.filon_above).quadrature(&poles).len(),
                mk(2400, f64::INFINITY).quadrature(&poles).len(),
            );
            let err: Vec<String> = (0..11)
                .map(|j| {
                    format!(
                        "{:.0e}",
                        (a.y[j] * a.y[j] - b.y[j] * b.y[j])
                            / (st.nominal().passive.y[j] * st.nominal().passive.y[j])
                    )
                })
                .collect();
            println!(
                "{fa:>6}-{fb:<6} nodes {na:>4} (ref {nb:>5}): {}",
                err.join(" ")
            );
        }
        let mut p: Vec<_> = poles
            .iter()
            .filter(|p| p.1 >= 0.0)
            .map(|p| (p.1 / std::f64::consts::TAU, -p.0 / std::f64::consts::TAU))
            .collect();
        p.sort_by(|a, b| a.0.total_cmp(&b.0));
        for (fd, s) in p {
            println!("pole f_d {fd:.3} Hz sigma {s:.3} Hz");
        }
        return;
    }
    if std::env::var_os("BEST").is_some() {
        let sol = st.lqr(&best).unwrap();
        let m = st
            .nominal()
            .response
            .measure(&st.plant, &ClosedLoop::new(&st.plant, &sol.k), false)
            .unwrap();
        let o = st.score(&m);
        println!("H {:.12} passive {:?}", o.h, st.nominal().passive.y);
        println!("rms {:?}", m.rms.y);
        return;
    }
    let mut cands = vec![best, bryson_for(&cfg).unwrap()];
    let mut s: u64 = 0x9E37_79B9_7F4A_7C15;
    while cands.len() < n {
        let w: [f64; N_WEIGHTS] = std::array::from_fn(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            10f64.powf(15.0 * ((s >> 11) as f64 / (1u64 << 53) as f64))
        });
        cands.push(w);
    }
    if std::env::var_os("NEWTON").is_some() {
        // What the Newton–Kleinman refinement changes: residual before/after, K and H.
        let mut rows = Vec::new();
        for w in &cands {
            let (q, r, nn) = st.design.weighting(w);
            let run = |max_newton| {
                hmas_model::riccati::care_with(
                    st.plant.a.as_ref(),
                    st.plant.b_u.as_ref(),
                    q.as_ref(),
                    r.as_ref(),
                    Some(nn.as_ref()),
                    hmas_model::riccati::CareOptions {
                        max_newton,
                        tolerance: 1.0,
                        refine_above_floor: 0.0,
                        ..Default::default()
                    },
                )
            };
            let (Ok(s0), Ok(s1)) = (run(0), run(3)) else {
                continue;
            };
            let dk = (&s1.k - &s0.k).norm_l2() / s1.k.norm_l2();
            let h = |k: &faer::Mat<f64>| {
                st.measure_gain(k, false)
                    .map(|m| st.score(&m).h)
                    .unwrap_or(f64::NAN)
            };
            let (h0, h1) = (h(&s0.k), h(&s1.k));
            rows.push((
                s0.residual / s0.residual_floor,
                s1.residual / s1.residual_floor,
                dk,
                (h0 - h1).abs() / h1,
                s1.newton_steps,
            ));
        }
        rows.sort_by(|a, b| b.0.total_cmp(&a.0));
        for r in rows.iter().take(12) {
            println!(
                "res0/floor {:9.2e}  res1/floor {:9.2e}  dK {:9.2e}  dH {:9.2e}  steps {}",
                r.0, r.1, r.2, r.3, r.4
            );
        }
        for (lo, hi) in [(0.0, 10.0), (10.0, 30.0), (30.0, 100.0), (100.0, 1000.0)] {
            let b: Vec<_> = rows.iter().filter(|r| r.0 > lo && r.0 <= hi).collect();
            let m = |f: fn(&(f64, f64, f64, f64, usize)) -> f64| {
                b.iter().map(|r| f(r)).fold(0.0, f64::max)
            };
            println!(
                "res0/floor in ({lo}, {hi}]: {} cases, max dK {:.1e}, max dH {:.1e}",
                b.len(),
                m(|r| r.2),
                m(|r| r.3)
            );
        }
        let over = |t: f64| rows.iter().filter(|r| r.0 > t).count();
        println!(
            "{} solved; res0 > 10×floor: {}, > 100×floor: {}, > 1000×floor: {}; max dH {:.2e}",
            rows.len(),
            over(10.0),
            over(100.0),
            over(1000.0),
            rows.iter().map(|r| r.3).fold(0.0, f64::max)
        );
        return;
    }
    let (mut t_care, mut t_st, mut nodes, mut ok, mut h_sum) = (0.0, 0.0, 0usize, 0usize, 0.0);
    let dump = std::env::var_os("DUMP").is_some();
    let reps = if dump { 1 } else { 5 };
    for _ in 0..reps {
        for w in &cands {
            let t0 = Instant::now();
            let sol = match st.lqr(w) {
                Ok(s) => s,
                Err(_) => continue,
            };
            let t1 = Instant::now();
            let cl = ClosedLoop::new(&st.plant, &sol.k);
            let r = st.nominal().response.measure(&st.plant, &cl, false);
            let t2 = Instant::now();
            t_care += (t1 - t0).as_secs_f64();
            t_st += (t2 - t1).as_secs_f64();
            if let (Ok(r), Response::Stationary(sp)) = (r, &st.nominal().response) {
                ok += 1;
                nodes += sp.quadrature(&sol.closed_loop_poles).len();
                let h = st.score(&r).h;
                h_sum += h;
                if dump {
                    println!("{h:.17e}");
                }
            }
        }
    }
    let k = ok as f64;
    println!(
        "{} candidates x {reps}: CARE {:.1} µs, stationary {:.1} µs, {:.0} nodes/candidate; mean H {:.9}",
        cands.len(),
        t_care / k * 1e6,
        t_st / k * 1e6,
        nodes as f64 / k,
        h_sum / k
    );
}
