//! End-to-end tests of the iceoryx2 pool with the real `hmas-worker` binary.
//!
//! Needs the binary: `cargo build --release --workspace --bins` first (it is located with
//! `pool::worker_binary()`, i.e. next to this test executable, or `$HMAS_WORKER_BIN`).

use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use hmas::config::{Config, DEFAULT_CONFIG};
use hmas::evaluator::{Evaluator, Outcome};
use hmas_coordinator::batch::BatchEvaluator;
use hmas_coordinator::pool::{worker_binary, Pool, PoolConfig, PoolError, WorkerCommand};
use hmas_proto::{hex, status, PROTOCOL_VERSION};

fn bin() -> PathBuf {
    worker_binary().unwrap_or_else(|e| {
        panic!("{e}\n(these tests need `cargo build --release --workspace --bins` first)")
    })
}

/// A fresh directory for one test.
fn test_dir(test: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("hmas-pool-test-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Write `text` as `<dir>/<name>` and return its path.
fn write_config(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn default_config() -> Config {
    Config::from_toml_str(DEFAULT_CONFIG).unwrap()
}

fn opts(dir: &Path) -> PoolConfig {
    PoolConfig {
        eval_timeout: Duration::from_secs(10),
        worker_log_dir: Some(dir.to_path_buf()),
        ..PoolConfig::default()
    }
}

fn opts_workers(dir: &Path, workers: usize) -> PoolConfig {
    PoolConfig {
        workers,
        ..opts(dir)
    }
}

/// Log-uniform weights in [1, 1e15] from a small LCG (deterministic per seed).
fn weights(n: usize, seed: u64) -> Vec<[f64; 15]> {
    let mut x = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
    (0..n)
        .map(|_| {
            let mut w = [0.0; 15];
            for v in &mut w {
                x = x
                    .wrapping_mul(6_364_136_223_846_793_005)
                    .wrapping_add(1_442_695_040_888_963_407);
                #[allow(clippy::cast_precision_loss)]
                let u = (x >> 11) as f64 / (1u64 << 53) as f64;
                *v = 10f64.powf(15.0 * u);
            }
            w
        })
        .collect()
}

fn bits(o: &Outcome) -> (u32, bool, Vec<u64>) {
    let f = o
        .rms
        .iter()
        .chain(&o.ratios)
        .chain(&o.force_rms)
        .chain([&o.h, &o.violation, &o.fitness])
        .map(|x| x.to_bits())
        .collect();
    (o.status as u32, o.feasible, f)
}

/// `got[i]` must be bit-identical to the in-process evaluation of `w[i]`.
fn check_exact(ev: &Evaluator, w: &[[f64; 15]], got: &[Outcome]) {
    assert_eq!(got.len(), w.len());
    for (i, (o, w)) in got.iter().zip(w).enumerate() {
        assert_eq!(bits(o), bits(&ev.evaluate(w)), "candidate {i}");
    }
}

/// Running (a zombie counts as gone).
fn pid_alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|s| s.rsplit_once(") ").map(|(_, rest)| !rest.starts_with('Z')))
        .unwrap_or(false)
}

fn bit_identical(test: &str, workers: usize) {
    let dir = test_dir(test);
    let cfg = default_config();
    let path = write_config(&dir, "hmas.toml", DEFAULT_CONFIG);
    let ev = Evaluator::from_config(&cfg).unwrap();
    let mut pool = Pool::spawn(&path, cfg.model_hash(), workers, opts(&dir)).unwrap();
    let pids: Vec<u32> = pool.worker_pids().into_iter().map(Option::unwrap).collect();
    assert_eq!(pids.len(), workers);

    // through the GA's trait
    let w = weights(40, 1);
    let got = pool.evaluate_batch(0, &w).unwrap();
    check_exact(&ev, &w, &got);
    assert!(
        got.iter().any(|o| o.status as u32 == status::OK),
        "some candidates evaluate fine"
    );

    // wire level: ordered by index, every worker took part
    let w = weights(40, 2);
    let wire = pool.evaluate_batch_wire(1, &w).unwrap();
    let mut used = std::collections::BTreeSet::new();
    for (i, o) in wire.iter().enumerate() {
        assert_eq!((o.generation, o.index as usize), (1, i));
        assert_eq!(o.run_id, pool.run_id());
        used.insert(o.worker_id);
    }
    assert_eq!(used.len(), workers, "every worker took part");
    let got: Vec<Outcome> = wire.iter().map(hmas::wire::from_wire).collect();
    check_exact(&ev, &w, &got);

    // empty batch
    assert!(pool.evaluate_batch(2, &[]).unwrap().is_empty());
    assert_eq!(pool.stats().respawns, 0);
    eprintln!("{}: {:?}", pool.describe(), pool.stats());
    pool.shutdown();
    assert!(
        pids.iter().all(|&p| !pid_alive(p)),
        "workers exited on shutdown"
    );
    assert!(matches!(
        pool.evaluate_batch_wire(3, &w),
        Err(PoolError::ShutDown)
    ));
}

#[test]
fn one_worker_bit_identical_to_in_process() {
    bit_identical("one", 1);
}

#[test]
fn two_workers_bit_identical_to_in_process() {
    bit_identical("two", 2);
}

#[test]
fn kill_9_mid_batch_gives_identical_results_and_respawns() {
    let dir = test_dir("kill");
    let cfg = default_config();
    let path = write_config(&dir, "hmas.toml", DEFAULT_CONFIG);
    let ev = Evaluator::from_config(&cfg).unwrap();
    let mut pool = Pool::spawn(&path, cfg.model_hash(), 2, opts(&dir)).unwrap();
    let victim = pool.worker_pids()[0].unwrap();
    let done = pool.completed_counter();
    let killer = std::thread::spawn(move || {
        let t0 = Instant::now();
        while done.load(Ordering::Relaxed) < 20 {
            assert!(t0.elapsed() < Duration::from_secs(20), "no progress");
            std::thread::sleep(Duration::from_micros(200));
        }
        let at = done.load(Ordering::Relaxed);
        let st = std::process::Command::new("kill")
            .args(["-9", &victim.to_string()])
            .status()
            .unwrap();
        assert!(st.success());
        at
    });
    let w = weights(300, 7);
    let t0 = Instant::now();
    let got = pool.evaluate_batch(0, &w).unwrap();
    let killed_at = killer.join().unwrap();
    let stats = pool.stats();
    eprintln!(
        "kill batch took {:?}, killed after {killed_at} results, stats {stats:?}",
        t0.elapsed()
    );
    assert!(killed_at < 300, "the kill happened mid-batch");
    check_exact(&ev, &w, &got);
    assert_eq!(stats.deaths, 1);
    assert_eq!(stats.respawns, 1);
    assert_eq!(stats.lost_candidates, 0);
    assert!(stats.redispatched >= 1, "the victim had work in flight");
    let new_pid = pool.worker_pids()[0].unwrap();
    assert_ne!(new_pid, victim);
    // the respawned worker takes part in the next batch
    let w = weights(30, 8);
    let wire = pool.evaluate_batch_wire(1, &w).unwrap();
    assert!(wire.iter().any(|o| o.worker_id == 0));
    let got: Vec<Outcome> = wire.iter().map(hmas::wire::from_wire).collect();
    check_exact(&ev, &w, &got);
}

/// The pool must fail with `Refused` naming every string of `must_name`; the worker logs in
/// `dir` must say so too.
fn expect_refused(result: Result<Pool, PoolError>, dir: &Path, must_name: &[String]) {
    let err = match result {
        Ok(_) => panic!("pool accepted a mismatching worker"),
        Err(e) => e,
    };
    let msg = err.to_string();
    eprintln!("coordinator: {msg}");
    assert!(matches!(err, PoolError::Refused { .. }), "{err:?}");
    for s in must_name {
        assert!(
            msg.contains(s.as_str()),
            "coordinator message {msg:?} lacks {s:?}"
        );
    }
    let logs: String = (0..2)
        .filter_map(|i| std::fs::read_to_string(dir.join(format!("worker-{i}.log"))).ok())
        .collect();
    eprintln!("workers:\n{logs}");
    assert!(logs.contains("refused"), "worker logs: {logs:?}");
    for s in must_name {
        assert!(logs.contains(s.as_str()), "worker log lacks {s:?}");
    }
}

#[test]
fn worker_with_another_config_is_refused() {
    let dir = test_dir("hash");
    let good = default_config();
    let changed = DEFAULT_CONFIG.replacen("m_s = 710.0", "m_s = 711.0", 1);
    assert_ne!(changed, DEFAULT_CONFIG, "default config has m_s = 710.0");
    let bad = Config::from_toml_str(&changed).unwrap();
    assert_ne!(good.model_hash(), bad.model_hash());
    let path = write_config(&dir, "other.toml", &changed);
    expect_refused(
        Pool::spawn(&path, good.model_hash(), 2, opts(&dir)),
        &dir,
        &[
            "config hash mismatch".into(),
            hex(&good.model_hash()),
            hex(&bad.model_hash()),
        ],
    );
}

#[test]
fn worker_with_another_protocol_version_is_refused() {
    let dir = test_dir("version");
    let cfg = default_config();
    let path = write_config(&dir, "hmas.toml", DEFAULT_CONFIG);
    let worker = WorkerCommand::hmas_worker(bin(), &path)
        .arg("--protocol-version")
        .arg("999");
    expect_refused(
        Pool::new(worker, cfg.model_hash(), opts_workers(&dir, 2)),
        &dir,
        &[
            "protocol version mismatch".into(),
            format!("coordinator {PROTOCOL_VERSION}"),
            "worker 999".into(),
        ],
    );
}

#[test]
fn worker_with_a_bad_config_file_exits_2_with_a_message() {
    let dir = test_dir("badconfig");
    let missing = dir.join("missing.toml");
    let out = std::process::Command::new(bin())
        .arg("--config")
        .arg(&missing)
        .args(["--prefix", "hmas/none", "--worker-id", "0"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "stderr: {err}");
    assert!(err.contains("missing.toml"), "stderr: {err}");
    let broken = write_config(&dir, "broken.toml", "[vehicle]\nm_s = -1.0\n");
    let out = std::process::Command::new(bin())
        .arg("--config")
        .arg(&broken)
        .args(["--prefix", "hmas/none", "--worker-id", "0"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "stderr: {err}");
    eprintln!("{err}");
}

/// Throughput of the pool vs in-process, printed (run alone:
/// `cargo test --release -p hmas-coordinator --test pool -- --ignored --nocapture`).
#[test]
#[ignore = "timing report, run alone"]
fn throughput_report() {
    let dir = test_dir("bench");
    let cfg = default_config();
    let path = write_config(&dir, "hmas.toml", DEFAULT_CONFIG);
    let ev = Evaluator::from_config(&cfg).unwrap();
    let w = weights(1000, 99);
    let t0 = Instant::now();
    let local: Vec<Outcome> = w.iter().map(|w| ev.evaluate(w)).collect();
    #[allow(clippy::cast_precision_loss)]
    let rate = |n: usize, t: Duration| n as f64 / t.as_secs_f64();
    println!(
        "in-process, 1 thread: {:.0} evals/s",
        rate(w.len(), t0.elapsed())
    );
    for workers in [1, 2] {
        let mut pool = Pool::spawn(&path, cfg.model_hash(), workers, opts(&dir)).unwrap();
        pool.evaluate_batch(0, &w[..50]).unwrap(); // warm-up
        let t0 = Instant::now();
        let got = pool.evaluate_batch(1, &w).unwrap();
        println!(
            "pool, {workers} worker(s): {:.0} evals/s",
            rate(w.len(), t0.elapsed())
        );
        check_exact(&ev, &w[..10], &got[..10]);
        assert_eq!(got.len(), local.len());
    }
    let t0 = Instant::now();
    let again: Vec<Outcome> = w.iter().map(|w| ev.evaluate(w)).collect();
    println!(
        "in-process, 1 thread (again): {:.0} evals/s",
        rate(w.len(), t0.elapsed())
    );
    assert_eq!(again.len(), local.len());
}
