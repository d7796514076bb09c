//! Evaluations per second through each backend of the GA's `BatchEvaluator`, on the real
//! fitness (CARE + stationary RMS) and the same 1 200 log-uniform weight sets in batches of 100:
//! in-process threads vs the iceoryx2 pool with 1 and 2 worker processes vs 1 and 2 remote
//! workers over a NATS server on loopback (when `nats-server` is installed). Then the
//! per-candidate round-trip overhead of each transport in strict ping-pong (one candidate in
//! flight): mean of (send-to-answer time − evaluation time inside the worker).
//! Last, `hmas evaluate --threads 1` (a whole process, JSON in and out) on 2 000 log-uniform
//! weight sets against the GA's in-process path (one thread) on the same sets.
//! Run: `cargo bench -p hmas-coordinator --bench throughput`.

use hmas_coordinator::config::{default_text, RunConfig};
use hmas_coordinator::evaluated::Evaluated;
use hmas_coordinator::scheduler::{new_run_id, Scheduler, SchedulerConfig};
use hmas_ga::{BatchEvaluator, Point, WeightSet};
use hmas_model::evaluator::Evaluator;
use hmas_transport::inproc::InProcessLink;
use hmas_transport::ipc::{IpcConfig, IpcLink, WorkerCommand};
use hmas_transport::link::{Doorbell, Link};
use hmas_transport::nats::{NatsAuth, NatsLink, RemoteConfig};
use rand::{RngExt, SeedableRng};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::time::Instant;

const HMAS: &str = env!("CARGO_BIN_EXE_hmas");

fn one_link(link: impl FnOnce(Arc<Doorbell>, u64) -> Box<dyn Link>) -> Scheduler {
    let doorbell = Arc::new(Doorbell::new());
    let run_id = new_run_id();
    let l = link(Arc::clone(&doorbell), run_id);
    Scheduler::new(vec![l], doorbell, run_id, SchedulerConfig::default()).unwrap()
}

fn in_process(ev: &Arc<Evaluator>, threads: usize) -> Scheduler {
    one_link(|d, _| Box::new(InProcessLink::new(Arc::clone(ev), threads, d).unwrap()))
}

fn local(cfg_path: &Path, hash: [u8; 32], workers: usize, max_in_flight: usize) -> Scheduler {
    one_link(|d, run_id| {
        let cmd = WorkerCommand::new(HMAS)
            .arg("worker")
            .arg("--config")
            .arg(cfg_path.as_os_str());
        let ipc = IpcConfig {
            workers,
            max_in_flight,
            ..IpcConfig::default()
        };
        Box::new(IpcLink::start(cmd, hash, run_id, ipc, d).unwrap())
    })
}

fn rate(be: &mut dyn BatchEvaluator<Evaluated>, sets: &[Point]) -> f64 {
    // Warm-up batch, then the timed ones.
    be.evaluate_batch(0, &sets[..100]).unwrap();
    let t = Instant::now();
    for (g, chunk) in sets.chunks(100).enumerate() {
        let out = be.evaluate_batch(g as u32 + 1, chunk).unwrap();
        assert_eq!(out.len(), chunk.len());
    }
    sets.len() as f64 / t.elapsed().as_secs_f64()
}

const TOKEN: &str = "bench-token";

/// nats-server on a free loopback port with token authentication, if installed.
fn nats_server() -> Option<(Child, String)> {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .ok()?
        .local_addr()
        .ok()?
        .port();
    let child = Command::new("nats-server")
        .args(["-a", "127.0.0.1", "-p", &port.to_string(), "--auth", TOKEN])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .ok()?;
    let t0 = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        if t0.elapsed().as_secs() > 5 {
            return None;
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    Some((child, format!("nats://127.0.0.1:{port}")))
}

fn token() -> NatsAuth {
    NatsAuth {
        token: Some(TOKEN.into()),
        ..NatsAuth::default()
    }
}

/// `n` remote workers with one thread each, and a scheduler that uses only them.
fn remote_pool(
    url: &str,
    n: usize,
    prefetch: usize,
    cfg_toml: &str,
    hash: [u8; 32],
) -> (Scheduler, Vec<Child>) {
    let workers: Vec<Child> = (0..n)
        .map(|_| {
            Command::new(HMAS)
                .args(["worker", "--nats", url, "--threads", "1", "--once"])
                .env("HMAS_NATS_TOKEN", TOKEN)
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .unwrap()
        })
        .collect();
    let remote = RemoteConfig {
        prefetch,
        ..RemoteConfig::new(url, token(), cfg_toml.to_owned())
    };
    let mut pool =
        one_link(|d, run_id| Box::new(NatsLink::start(remote, hash, run_id, d).unwrap()));
    // Wait until all have joined.
    let t0 = Instant::now();
    while pool.ready_workers().len() < n {
        assert!(t0.elapsed().as_secs() < 20, "remote workers did not join");
        pool.poll_links().unwrap();
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    (pool, workers)
}

/// Share of the wall time a pool spends evaluating (Σ evaluation time measured inside the
/// workers / wall time / workers) and the mean evaluation time inside a worker: tells whether a
/// pool's overhead is idle time or slower evaluations.
fn busy(pool: &mut Scheduler, sets: &[Point], workers: usize) -> (f64, f64) {
    pool.evaluate_batch_wire(0, &sets[..100]).unwrap();
    let t = Instant::now();
    let mut eval = 0.0;
    for (g, chunk) in sets.chunks(100).enumerate() {
        let out = pool.evaluate_batch_wire(g as u32 + 1, chunk).unwrap();
        eval += out.iter().map(|o| o.eval_ns as f64 * 1e-9).sum::<f64>();
    }
    let wall = t.elapsed().as_secs_f64();
    (eval / wall / workers as f64, eval / sets.len() as f64 * 1e6)
}

/// Mean transport overhead per candidate in ping-pong: round trip minus evaluation time.
fn overhead_us(pool: &mut Scheduler, sets: &[Point]) -> (f64, f64) {
    let mut rt = 0.0;
    let mut eval = 0.0;
    for (g, chunk) in sets.chunks(100).enumerate() {
        let out = pool.evaluate_batch_wire(g as u32 + 1, chunk).unwrap();
        eval += out.iter().map(|o| o.eval_ns as f64 * 1e-3).sum::<f64>();
        rt += pool
            .last_batch_round_trips()
            .iter()
            .map(|d| d.as_secs_f64() * 1e6)
            .sum::<f64>();
    }
    let n = sets.len() as f64;
    ((rt - eval) / n, rt / n)
}

fn main() {
    if std::env::args().any(|a| a == "--list") {
        return;
    }
    // As in `hmas`: parallel across candidates, sequential inside one.
    faer::set_global_parallelism(faer::Par::Seq);
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let run_cfg = RunConfig::default();
    let cfg = run_cfg.model.clone();
    let ev = Arc::new(Evaluator::from_config(&cfg).unwrap());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let sets: Vec<Point> = (0..1200)
        .map(|_| {
            Point::weights(std::array::from_fn(|_| {
                10f64.powf(15.0 * rng.random::<f64>())
            }))
        })
        .collect();
    let dir = std::env::temp_dir().join(format!("hmas-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cfg_path = dir.join("config.toml");
    std::fs::write(&cfg_path, default_text()).unwrap();

    // The handshake identity the workers must present.
    let identity = hmas_model::evaluator::evaluation_identity(&cfg, &ev);
    let mut rows = Vec::new();
    for threads in [1, 2] {
        let mut be = in_process(&ev, threads);
        rows.push((be.describe(), rate(&mut be, &sets)));
    }
    let mut busy_rows = Vec::new();
    let mut paired = Vec::new();
    for workers in [1, 2] {
        let mut pool = local(&cfg_path, identity, workers, 4);
        rows.push((pool.describe(), rate(&mut pool, &sets)));
        busy_rows.push((workers, busy(&mut pool, &sets, workers)));
        if workers == 1 {
            // This VM's speed drifts by 10–30 % between one table row and the next, so the
            // overhead is also measured in 12 short paired rounds on the same 400 candidates,
            // in ABBA order (in-process first in even rounds, pool first in odd ones) so that a
            // steady drift cancels; the median of the ratios is the figure to quote.
            let mut inproc = in_process(&ev, 1);
            for round in 0..12 {
                let (a, b) = if round % 2 == 0 {
                    let a = rate(&mut inproc, &sets[..400]);
                    (a, rate(&mut pool, &sets[..400]))
                } else {
                    let b = rate(&mut pool, &sets[..400]);
                    (rate(&mut inproc, &sets[..400]), b)
                };
                paired.push(a / b - 1.0);
            }
        }
    }
    let nats = nats_server();
    let cfg_toml = run_cfg.to_toml_string();
    if let Some((_, url)) = &nats {
        for n in [1, 2] {
            let (mut pool, mut kids) = remote_pool(url, n, 2, &cfg_toml, identity);
            rows.push((
                format!("NATS, {n} remote worker(s) × 1 thread, 2 queued per thread"),
                rate(&mut pool, &sets),
            ));
            pool.shutdown();
            kids.iter_mut().for_each(|k| {
                let _ = k.wait();
            });
        }
    } else {
        eprintln!("nats-server not found: NATS rows skipped (apt-get install nats-server)");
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
    paired.sort_by(f64::total_cmp);
    let q = |f: f64| 100.0 * paired[((paired.len() - 1) as f64 * f).round() as usize];
    println!(
        "pool overhead in {} paired ABBA rounds (1 thread vs 1 worker, 400 candidates each): median {:+.1} %, quartiles {:+.1} … {:+.1} %, range {:+.1} … {:+.1} %",
        paired.len(),
        q(0.5),
        q(0.25),
        q(0.75),
        q(0.0),
        q(1.0)
    );
    for (w, (share, mean_us)) in &busy_rows {
        println!(
            "{w} pool worker(s): evaluating {:.1} % of the wall time, {mean_us:.0} µs per evaluation inside the worker (in-process, 1 thread: {:.0} µs per evaluation all in)",
            100.0 * share,
            1e6 / rows[0].1
        );
    }
    if rows.len() >= 6 {
        println!(
            "NATS vs iceoryx2: 1 worker {:.2}×, 2 workers {:.2}×",
            rows[4].1 / rows[2].1,
            rows[5].1 / rows[3].1
        );
    }
    println!();
    println!(
        "| transport, one candidate in flight | mean round trip (µs) | of which transport (µs) |"
    );
    println!("|---|---|---|");
    let ping = &sets[..600];
    let mut pool = local(&cfg_path, identity, 1, 1);
    let (o, r) = overhead_us(&mut pool, ping);
    println!("| iceoryx2, 1 local worker | {r:.0} | {o:.0} |");
    drop(pool);
    if let Some((mut server, url)) = nats {
        let (mut pool, mut kids) = remote_pool(&url, 1, 1, &cfg_toml, identity);
        let (o, r) = overhead_us(&mut pool, ping);
        println!("| NATS (loopback), 1 remote worker | {r:.0} | {o:.0} |");
        pool.shutdown();
        kids.iter_mut().for_each(|k| {
            let _ = k.wait();
        });
        let _ = server.kill();
        let _ = server.wait();
    }
    evaluate_command(&ev, &dir);
    let _ = std::fs::remove_dir_all(&dir);
}

/// `hmas evaluate --threads 1` on 2 000 log-uniform weight sets (the whole process: startup,
/// JSON in and out) against the GA's in-process path with one thread on the same sets,
/// alternating three times.
fn evaluate_command(ev: &Arc<Evaluator>, dir: &Path) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let sets: Vec<WeightSet> = (0..2000)
        .map(|_| std::array::from_fn(|_| 10f64.powf(15.0 * rng.random::<f64>())))
        .collect();
    let points: Vec<Point> = sets.iter().map(|w| Point::weights(*w)).collect();
    let input = dir.join("sets.jsonl");
    let text: String = sets
        .iter()
        .map(|w| format!("{{\"q\": {:?}, \"r\": {:?}}}\n", &w[..11], &w[11..]))
        .collect();
    std::fs::write(&input, text).unwrap();
    println!();
    println!("| round | `hmas evaluate --threads 1` (evaluations/s) | GA in-process path, 1 thread (evaluations/s) | ratio |");
    println!("|---|---|---|---|");
    for round in 1..=3 {
        let t = Instant::now();
        let o = Command::new(HMAS)
            .args(["evaluate", "--threads", "1", "--input"])
            .arg(&input)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .output()
            .unwrap();
        let cmd = sets.len() as f64 / t.elapsed().as_secs_f64();
        assert!(o.status.success());
        assert_eq!(
            String::from_utf8_lossy(&o.stdout).lines().count(),
            sets.len()
        );
        let mut be = in_process(ev, 1);
        let t = Instant::now();
        for (g, chunk) in points.chunks(100).enumerate() {
            be.evaluate_batch(g as u32, chunk).unwrap();
        }
        let ga = sets.len() as f64 / t.elapsed().as_secs_f64();
        println!("| {round} | {cmd:.0} | {ga:.0} | {:.3} |", cmd / ga);
    }
}
