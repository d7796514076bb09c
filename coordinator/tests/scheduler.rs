//! End-to-end tests of the scheduler over its links: local worker processes (`hmas worker`,
//! the real executable) over iceoryx2, in-process threads, and both at once.

use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};

use hmas_coordinator::config::default_text;
use hmas_coordinator::scheduler::{new_run_id, Scheduler, SchedulerConfig, SchedulerError};
use hmas_ga::BatchEvaluator;
use hmas_model::config::Config;
use hmas_model::evaluator::{Evaluator, Outcome};
use hmas_proto::{hex, status, PROTOCOL_VERSION};
use hmas_transport::inproc::InProcessLink;
use hmas_transport::ipc::{IpcConfig, IpcLink, WorkerCommand};
use hmas_transport::link::{Doorbell, Link, LinkError};
use hmas_transport::wire::from_wire;

fn bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_hmas"))
}

fn worker_cmd(config: &Path) -> WorkerCommand {
    WorkerCommand::new(bin())
        .arg("worker")
        .arg("--config")
        .arg(config.as_os_str())
}

fn sched_cfg() -> SchedulerConfig {
    SchedulerConfig {
        eval_timeout: Duration::from_secs(10),
        ..SchedulerConfig::default()
    }
}

/// A scheduler over `workers` local processes started with `cmd`.
fn spawn_with(
    cmd: WorkerCommand,
    hash: [u8; 32],
    workers: usize,
    dir: &Path,
) -> Result<Scheduler, LinkError> {
    let doorbell = Arc::new(Doorbell::new());
    let run_id = new_run_id();
    let ipc = IpcConfig {
        workers,
        worker_log_dir: Some(dir.to_path_buf()),
        ..IpcConfig::default()
    };
    let link = IpcLink::start(cmd, hash, run_id, ipc, Arc::clone(&doorbell))?;
    Ok(Scheduler::new(vec![Box::new(link)], doorbell, run_id, sched_cfg()).unwrap())
}

fn spawn(path: &Path, hash: [u8; 32], workers: usize, dir: &Path) -> Result<Scheduler, LinkError> {
    spawn_with(worker_cmd(path), hash, workers, dir)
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
    Config::default()
}

/// Log-uniform weights in [1, 1e15] from a small LCG (deterministic per seed).
fn weights(n: usize, seed: u64) -> Vec<hmas_ga::Point> {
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
            hmas_ga::Point::weights(w)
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
fn check_exact(ev: &Evaluator, w: &[hmas_ga::Point], got: &[Outcome]) {
    assert_eq!(got.len(), w.len());
    for (i, (o, p)) in got.iter().zip(w).enumerate() {
        assert_eq!(
            bits(o),
            bits(&ev.evaluate_point(&p.weights, &p.extra)),
            "candidate {i}"
        );
    }
}

/// Running (a zombie counts as gone).
fn pid_alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|s| s.rsplit_once(") ").map(|(_, rest)| !rest.starts_with('Z')))
        .unwrap_or(false)
}

/// The handshake identity of a config (model and evaluation).
fn ident(cfg: &hmas_model::config::Config) -> [u8; 32] {
    hmas_model::evaluator::evaluation_identity(cfg, &Evaluator::from_config(cfg).unwrap())
}

fn bit_identical(test: &str, workers: usize) {
    let dir = test_dir(test);
    let cfg = default_config();
    let path = write_config(&dir, "hmas.toml", &default_text());
    let ev = Evaluator::from_config(&cfg).unwrap();
    let mut pool = spawn(&path, ident(&cfg), workers, &dir).unwrap();
    let pids: Vec<u32> = pool.worker_pids().into_iter().map(Option::unwrap).collect();
    assert_eq!(pids.len(), workers);

    // through the GA's trait
    let w = weights(40, 1);
    let got: Vec<Outcome> = pool
        .evaluate_batch(0, &w)
        .unwrap()
        .iter()
        .map(|o| o.0)
        .collect();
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
    let got: Vec<Outcome> = wire.iter().map(from_wire).collect();
    check_exact(&ev, &w, &got);

    // empty batch
    assert!(pool.evaluate_batch(2, &[]).unwrap().is_empty());
    assert_eq!(pool.stats().links.respawns, 0);
    eprintln!("{}: {:?}", pool.describe(), pool.stats());
    pool.shutdown();
    assert!(
        pids.iter().all(|&p| !pid_alive(p)),
        "workers exited on shutdown"
    );
    assert!(matches!(
        pool.evaluate_batch_wire(3, &w),
        Err(SchedulerError::ShutDown)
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
    let path = write_config(&dir, "hmas.toml", &default_text());
    let ev = Evaluator::from_config(&cfg).unwrap();
    let mut pool = spawn(&path, ident(&cfg), 2, &dir).unwrap();
    // Enough work that the victim still holds some when the kill lands: with 300 sets each
    // worker's share finished in ~0.1 s and the kill could arrive after the batch.
    let w = weights(3000, 7);
    let mut batch = 0;
    // A kill that lands while the victim holds no candidate (still starting, or between
    // answers on a loaded machine whose coordinator has not refilled it yet) tests no
    // re-dispatch: then the scenario runs again with the respawned worker as the victim, at
    // most five times. Every kill's batch must still be exact and lose nothing.
    let mut kills = 0;
    let mut victim = 0;
    while kills < 5 {
        victim = pool.worker_pids()[0].unwrap();
        // The victim up and answering before the batch the kill lands in. Batches of 8,
        // below the killer's 20.
        let warm = weights(8, 6);
        loop {
            let wire = pool.evaluate_batch_wire(batch, &warm).unwrap();
            batch += 1;
            if wire.iter().any(|o| o.worker_id == 0) {
                break;
            }
            assert!(batch < 200, "worker 0 never answered a warm-up batch");
        }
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
        let t0 = Instant::now();
        let got: Vec<Outcome> = pool
            .evaluate_batch(batch, &w)
            .unwrap()
            .iter()
            .map(|o| o.0)
            .collect();
        batch += 1;
        kills += 1;
        let killed_at = killer.join().unwrap();
        let stats = pool.stats();
        eprintln!(
            "kill {kills}: batch took {:?}, killed after {killed_at} results, stats {stats:?}",
            t0.elapsed()
        );
        assert!(killed_at < w.len() as _, "the kill happened mid-batch");
        check_exact(&ev, &w, &got);
        assert_eq!(stats.links.deaths, kills);
        assert_eq!(stats.links.respawns, kills);
        assert_eq!(stats.lost_candidates, 0);
        if stats.redispatched >= 1 {
            break;
        }
    }
    assert!(
        pool.stats().redispatched >= 1,
        "the victim had work in flight in one of {kills} kills"
    );
    let new_pid = pool.worker_pids()[0].unwrap();
    assert_ne!(new_pid, victim);
    // the respawned worker takes part in the next batch
    let w = weights(30, 8);
    let wire = pool.evaluate_batch_wire(batch, &w).unwrap();
    assert!(wire.iter().any(|o| o.worker_id == 0));
    let got: Vec<Outcome> = wire.iter().map(from_wire).collect();
    check_exact(&ev, &w, &got);
}

/// The pool must fail with `Refused` naming every string of `must_name`; the worker logs in
/// `dir` must say so too.
fn expect_refused(result: Result<Scheduler, LinkError>, dir: &Path, must_name: &[String]) {
    let err = match result {
        Ok(_) => panic!("pool accepted a mismatching worker"),
        Err(e) => e,
    };
    let msg = err.to_string();
    eprintln!("coordinator: {msg}");
    assert!(msg.contains("refused"), "{err:?}");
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
    let changed = default_text().replacen("m_s = 710.0", "m_s = 711.0", 1);
    assert_ne!(changed, default_text(), "default config has m_s = 710.0");
    let bad = hmas_coordinator::config::RunConfig::from_toml_str(&changed)
        .unwrap()
        .model;
    assert_ne!(good.model_hash(), bad.model_hash());
    let path = write_config(&dir, "other.toml", &changed);
    expect_refused(
        spawn(&path, ident(&good), 2, &dir),
        &dir,
        &[
            "config hash mismatch".into(),
            hex(&ident(&good)),
            hex(&ident(&bad)),
        ],
    );
}

#[test]
fn worker_with_another_protocol_version_is_refused() {
    let dir = test_dir("version");
    let cfg = default_config();
    let path = write_config(&dir, "hmas.toml", &default_text());
    let worker = worker_cmd(&path).arg("--protocol-version").arg("999");
    expect_refused(
        spawn_with(worker, ident(&cfg), 2, &dir),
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
        .args(["worker", "--config"])
        .arg(&missing)
        .args(["--prefix", "hmas/none", "--worker-id", "0"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "stderr: {err}");
    assert!(err.contains("missing.toml"), "stderr: {err}");
    let broken = write_config(&dir, "broken.toml", "[vehicle]\nm_s = -1.0\n");
    let out = std::process::Command::new(bin())
        .args(["worker", "--config"])
        .arg(&broken)
        .args(["--prefix", "hmas/none", "--worker-id", "0"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "stderr: {err}");
    eprintln!("{err}");
}

/// The in-process link behind the same scheduler: bit-identical to direct evaluation, and a
/// mixed run (threads and processes together) too.
#[test]
fn in_process_and_mixed_links_are_bit_identical() {
    let dir = test_dir("mixed");
    let cfg = default_config();
    let ev = Arc::new(Evaluator::from_config(&cfg).unwrap());
    let doorbell = Arc::new(Doorbell::new());
    let run_id = new_run_id();
    let inproc = InProcessLink::new(Arc::clone(&ev), 2, Arc::clone(&doorbell)).unwrap();
    let mut s = Scheduler::new(
        vec![Box::new(inproc)],
        Arc::clone(&doorbell),
        run_id,
        sched_cfg(),
    )
    .unwrap();
    let w = weights(30, 3);
    let wire = s.evaluate_batch_wire(0, &w).unwrap();
    check_exact(&ev, &w, &wire.iter().map(from_wire).collect::<Vec<_>>());
    drop(s);

    let path = write_config(&dir, "hmas.toml", &default_text());
    let doorbell = Arc::new(Doorbell::new());
    let run_id = new_run_id();
    let ipc = IpcLink::start(
        worker_cmd(&path),
        ident(&cfg),
        run_id,
        IpcConfig {
            workers: 1,
            worker_log_dir: Some(dir.clone()),
            ..IpcConfig::default()
        },
        Arc::clone(&doorbell),
    )
    .unwrap();
    let inproc = InProcessLink::new(Arc::clone(&ev), 1, Arc::clone(&doorbell)).unwrap();
    let links: Vec<Box<dyn Link>> = vec![Box::new(inproc), Box::new(ipc)];
    let mut s = Scheduler::new(links, doorbell, run_id, sched_cfg()).unwrap();
    let w = weights(60, 4);
    let wire = s.evaluate_batch_wire(0, &w).unwrap();
    check_exact(&ev, &w, &wire.iter().map(from_wire).collect::<Vec<_>>());
    assert!(s.describe().contains("in-process") && s.describe().contains("iceoryx2"));
    let summary = s.answered_summary();
    assert!(
        summary.contains("in-process 0:") && summary.contains("local 0:"),
        "both links took part: {summary}"
    );
}

/// The coordinator's own evaluation, as `hmas run` gives the scheduler.
struct OwnChecker(Arc<Evaluator>);

impl hmas_coordinator::scheduler::Checker for OwnChecker {
    fn consistent(&self, _: &hmas_proto::Outcome) -> Result<(), String> {
        Ok(())
    }
    fn evaluate(&self, p: &hmas_ga::Point) -> hmas_proto::Outcome {
        hmas_transport::wire::to_wire(&self.0.evaluate_point(&p.weights, &p.extra))
    }
}

/// A remote client that answers every candidate with a wrong batch id and, each time it is
/// evicted, registers again at once under a new id (the account ban is the NATS link's; this
/// link has none).
struct Rejoiner {
    doorbell: Arc<Doorbell>,
    next_id: u32,
    current: Option<u32>,
    answers: Vec<hmas_transport::link::LinkEvent>,
    registrations: u32,
}

impl Link for Rejoiner {
    fn describe(&self) -> String {
        "a re-registering bad answerer".into()
    }
    fn kind(&self) -> &'static str {
        "remote"
    }
    fn poll(&mut self, events: &mut Vec<hmas_transport::link::LinkEvent>) -> Result<(), LinkError> {
        if self.current.is_none() {
            self.current = Some(self.next_id);
            self.registrations += 1;
            events.push(hmas_transport::link::LinkEvent::Ready {
                worker: self.next_id,
                capacity: 2,
                running: 1,
            });
            self.next_id += 1;
        }
        events.append(&mut self.answers);
        Ok(())
    }
    fn send(&mut self, worker: u32, c: &hmas_proto::Candidate) -> Result<(), LinkError> {
        let mut o = hmas_proto::Outcome::empty_for(c);
        o.generation = c.generation.wrapping_add(7);
        self.answers
            .push(hmas_transport::link::LinkEvent::Answer { worker, outcome: o });
        self.doorbell.ring();
        Ok(())
    }
    fn evict(&mut self, _: u32, _: &str) -> Result<(), LinkError> {
        self.current = None;
        self.doorbell.ring();
        Ok(())
    }
    fn shutdown(&mut self, _: Duration) {}
}

/// No candidate is lost to a client that keeps coming back with bad answers: each one whose
/// attempts run out is evaluated by the coordinator, bit-identical to in-process, and counted.
#[test]
fn candidates_out_of_attempts_are_evaluated_by_the_coordinator() {
    let ev = Arc::new(Evaluator::from_config(&default_config()).unwrap());
    let doorbell = Arc::new(Doorbell::new());
    let rogue = Rejoiner {
        doorbell: Arc::clone(&doorbell),
        next_id: 1000,
        current: None,
        answers: Vec::new(),
        registrations: 0,
    };
    let mut s = Scheduler::new(vec![Box::new(rogue)], doorbell, new_run_id(), sched_cfg()).unwrap();
    s.set_checker(
        Arc::new(OwnChecker(Arc::clone(&ev))),
        hmas_coordinator::scheduler::VerifyPolicy::default(),
    );
    let w = weights(8, 11);
    let wire = s.evaluate_batch_wire(0, &w).unwrap();
    assert!(wire.iter().all(|o| o.status != status::WORKER_LOST));
    check_exact(&ev, &w, &wire.iter().map(from_wire).collect::<Vec<_>>());
    let st = s.stats();
    assert_eq!((st.lost_candidates, st.rescued), (0, 8), "{st:?}");
    // Eight candidates, three bad answers each before the coordinator takes it.
    assert_eq!(st.ignored_answers, 24, "{st:?}");
    assert!(st.strike_evictions >= 1, "{st:?}");
    assert!(s
        .integrity_log()
        .iter()
        .any(|l| l.contains("evaluated by the coordinator after 3 failed attempts")));
}
