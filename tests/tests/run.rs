//! `hmas run` / `resume` / `export` with real processes: determinism across worker counts,
//! a worker killed mid-run, the coordinator killed and resumed, damaged checkpoints.

use hmas_tests::{bin, finished, hmas, stderr, temp_dir};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const SMALL: [&str; 4] = ["--population", "16", "--generations", "12"];

fn run_to(dir: &Path, workers: &str, extra: &[&str]) -> String {
    let mut args = vec!["run", "--out", dir.to_str().unwrap(), "--workers", workers];
    args.extend_from_slice(extra);
    let o = hmas(&args);
    assert!(finished(&o), "hmas run failed: {}", stderr(&o));
    std::fs::read_to_string(dir.join("best.json")).expect("best.json")
}

#[test]
fn same_seed_same_best_for_0_1_2_workers() {
    let base = temp_dir("workers");
    let b0 = run_to(&base.join("w0"), "0", &SMALL);
    let b1 = run_to(&base.join("w1"), "1", &SMALL);
    let b2 = run_to(&base.join("w2"), "2", &SMALL);
    assert_eq!(b0, b1, "1 worker differs from in-process");
    assert_eq!(b0, b2, "2 workers differ from in-process");
    let v: serde_json::Value = serde_json::from_str(&b0).unwrap();
    assert!(v["h"].as_f64().unwrap() < 11.0);
    // The run's report links its figures, which exist.
    let md = std::fs::read_to_string(base.join("w0/report.md")).unwrap();
    assert!(md.contains("LQR (GA)") && md.contains("## Configuration"));
    for link in md
        .lines()
        .filter_map(|l| l.strip_prefix("!["))
        .filter_map(|l| l.split("](").nth(1))
    {
        let f = base.join("w0").join(link.trim_end_matches(')'));
        assert!(f.exists(), "{}", f.display());
    }
    assert!(md.contains("plots/convergence_h.png") && md.contains("plots/random_zs_acc_psd.png"));
    assert_eq!(v["k"].as_array().unwrap().len(), 4);
    // Another seed gives another result.
    let mut other = SMALL.to_vec();
    other.extend_from_slice(&["--seed", "7"]);
    assert_ne!(b0, run_to(&base.join("s7"), "0", &other));
    // history.csv has one row per generation (at most 12: memetic evaluations count in the
    // 16 × 12 budget and can end the run a generation early) and never exceeds the budget.
    let h = std::fs::read_to_string(base.join("w2/history.csv")).unwrap();
    assert!(h.starts_with("generation,best_h,mean_h,feasible_fraction,evaluations,elapsed_s"));
    let rows: Vec<&str> = h.lines().skip(1).collect();
    assert!((8..=12).contains(&rows.len()), "{} rows", rows.len());
    let evals: u64 = rows
        .last()
        .unwrap()
        .split(',')
        .nth(4)
        .unwrap()
        .parse()
        .unwrap();
    assert!(evals <= 16 * 12, "{evals} evaluations");
}

fn children(pid: u32) -> Vec<u32> {
    let path = format!("/proc/{pid}/task/{pid}/children");
    std::fs::read_to_string(path)
        .unwrap_or_default()
        .split_whitespace()
        .filter_map(|s| s.parse().ok())
        .collect()
}

fn generations_done(dir: &Path) -> usize {
    std::fs::read_to_string(dir.join("history.csv"))
        .map(|s| s.lines().count().saturating_sub(1))
        .unwrap_or(0)
}

const MEDIUM: [&str; 4] = ["--population", "30", "--generations", "40"];

/// Waits until `dir` has `gens` finished generations, then sends `signal` to the process.
fn signal_after(child: &std::process::Child, dir: &Path, gens: usize, signal: &str) {
    let t0 = Instant::now();
    while generations_done(dir) < gens && t0.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(2));
    }
    Command::new("kill")
        .args([signal, &child.id().to_string()])
        .status()
        .unwrap();
}

/// `hmas run` of the MEDIUM size in the background.
fn spawn_run(dir: &Path, workers: &str) -> std::process::Child {
    Command::new(bin("hmas"))
        .args(["run", "--out", dir.to_str().unwrap(), "--workers", workers])
        .args(MEDIUM)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

#[test]
fn killed_worker_changes_nothing() {
    let base = temp_dir("killworker");
    let reference = run_to(&base.join("ref"), "0", &MEDIUM);
    let dir = base.join("kill");
    let mut child = spawn_run(&dir, "2");
    let t0 = Instant::now();
    let mut killed = false;
    while t0.elapsed() < Duration::from_secs(60) {
        if let Some(status) = child.try_wait().unwrap() {
            assert!(status.success());
            break;
        }
        if !killed && generations_done(&dir) >= 3 {
            let kids = children(child.id());
            if let Some(w) = kids.first() {
                Command::new("kill")
                    .args(["-9", &w.to_string()])
                    .status()
                    .unwrap();
                killed = true;
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let status = child.wait().unwrap();
    assert!(status.success());
    assert!(killed, "no worker was killed: the run ended too early");
    let after = std::fs::read_to_string(dir.join("best.json")).unwrap();
    assert_eq!(after, reference);
}

#[test]
fn killed_coordinator_resumes_to_the_same_result() {
    let base = temp_dir("killcoord");
    let reference = run_to(&base.join("ref"), "0", &MEDIUM);
    let dir = base.join("kill");
    let mut child = spawn_run(&dir, "1");
    signal_after(&child, &dir, 5, "-9");
    let _ = child.wait();
    let done = generations_done(&dir);
    assert!((5..40).contains(&done), "killed after {done} generations");
    let o = hmas(&["resume", dir.to_str().unwrap(), "--workers", "1"]);
    assert!(o.status.success(), "resume failed: {}", stderr(&o));
    let after = std::fs::read_to_string(dir.join("best.json")).unwrap();
    assert_eq!(after, reference);
    // Export reads the finished run.
    let out = base.join("k.m");
    let o = hmas(&[
        "export",
        dir.to_str().unwrap(),
        "--format",
        "m",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let m = std::fs::read_to_string(out).unwrap();
    for block in [
        "A = [",
        "B_u = [",
        "Q_c = [",
        "R_c = [",
        "N_c = [",
        "rms = [",
        "force_rms = [",
        "K = [",
        "Qy = diag(q);",
    ] {
        assert!(m.contains(block), "{block} missing from the .m export");
    }
}

#[test]
fn damaged_checkpoints_are_refused_and_left_alone() {
    let base = temp_dir("damaged");
    let dir = base.join("run");
    run_to(&dir, "0", &["--population", "8", "--generations", "3"]);
    let ck = dir.join("checkpoint.bin");
    let good = std::fs::read(&ck).unwrap();

    let mut flipped = good.clone();
    let mid = good.len() / 2;
    flipped[mid] ^= 0x55;
    std::fs::write(&ck, &flipped).unwrap();
    let o = hmas(&["resume", dir.to_str().unwrap(), "--generations", "5"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("corrupt"), "{}", stderr(&o));
    assert_eq!(
        std::fs::read(&ck).unwrap(),
        flipped,
        "a corrupt checkpoint must not be overwritten"
    );

    std::fs::write(&ck, &good[..good.len() - 100]).unwrap();
    let o = hmas(&["resume", dir.to_str().unwrap(), "--generations", "5"]);
    assert!(stderr(&o).contains("truncated"), "{}", stderr(&o));

    std::fs::write(&ck, b"{\"not\": \"a checkpoint\"}").unwrap();
    let o = hmas(&["export", dir.to_str().unwrap()]);
    assert!(
        !o.status.success() && stderr(&o).contains("not an hmas checkpoint"),
        "{}",
        stderr(&o)
    );

    // A config edited after the fact no longer matches the checkpoint.
    std::fs::write(&ck, &good).unwrap();
    let cfg = dir.join("config.toml");
    let text = std::fs::read_to_string(&cfg).unwrap();
    std::fs::write(&cfg, text.replacen("m_s = 710.0", "m_s = 720.0", 1)).unwrap();
    let o = hmas(&["resume", dir.to_str().unwrap(), "--generations", "5"]);
    assert!(
        !o.status.success() && stderr(&o).contains("differs"),
        "{}",
        stderr(&o)
    );
    assert_eq!(std::fs::read(&ck).unwrap(), good);

    // Resuming a finished run with more generations extends it.
    std::fs::write(&cfg, text).unwrap();
    let o = hmas(&[
        "resume",
        dir.to_str().unwrap(),
        "--generations",
        "5",
        "--workers",
        "0",
    ]);
    assert!(finished(&o), "{}", stderr(&o));
    assert_eq!(generations_done(&dir), 5);
    // A new run into a directory that holds one is refused.
    let o = hmas(&["run", "--out", dir.to_str().unwrap()]);
    assert!(!o.status.success() && stderr(&o).contains("hmas resume"));
}

#[test]
fn ctrl_c_keeps_the_last_generation_and_resumes_identically() {
    interrupted_run_resumes_identically("ctrlc", "-INT");
}

/// systemd, Kubernetes, `docker stop` and `timeout` stop with SIGTERM: the same clean path.
#[test]
fn sigterm_keeps_the_last_generation_and_resumes_identically() {
    interrupted_run_resumes_identically("sigterm", "-TERM");
}

fn interrupted_run_resumes_identically(tag: &str, signal: &str) {
    let base = temp_dir(tag);
    let reference = run_to(&base.join("ref"), "0", &MEDIUM);
    let dir = base.join("int");
    let mut child = spawn_run(&dir, "2");
    signal_after(&child, &dir, 4, signal);
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(130), "interrupted runs exit with 130");
    // No worker process of this run is left behind.
    std::thread::sleep(Duration::from_millis(300));
    let needle = dir.join("config.toml").to_string_lossy().into_owned();
    let left: Vec<String> = std::fs::read_dir("/proc")
        .unwrap()
        .filter_map(|e| std::fs::read(e.ok()?.path().join("cmdline")).ok())
        .map(|c| String::from_utf8_lossy(&c).replace('\0', " "))
        .filter(|c| c.contains("hmas worker") && c.contains(&needle))
        .collect();
    assert!(left.is_empty(), "workers left: {left:?}");
    let done = generations_done(&dir);
    assert!((4..40).contains(&done), "{done}");
    let o = hmas(&["resume", dir.to_str().unwrap(), "--workers", "2"]);
    assert!(o.status.success(), "resume failed: {}", stderr(&o));
    assert_eq!(
        std::fs::read_to_string(dir.join("best.json")).unwrap(),
        reference
    );
}

#[test]
fn hung_worker_is_replaced_and_changes_nothing() {
    use std::os::unix::fs::PermissionsExt;
    let base = temp_dir("hung");
    let reference = run_to(&base.join("ref"), "0", &MEDIUM);
    // The first start of worker 0 hangs (alive, silent) after 40 evaluations; its replacement
    // and worker 1 behave.
    let script = base.join("hmas-worker-hangs-once");
    std::fs::write(
        &script,
        format!(
            "#!/bin/sh\nif [ \"$HMAS_IPC_WORKER_ID\" = 0 ] && mkdir '{}' 2>/dev/null; then\n  \
             exec '{}' \"$@\" --hang-after 40\nfi\nexec '{}' \"$@\"\n",
            base.join("hung-once").display(),
            bin("hmas").display(),
            bin("hmas").display()
        ),
    )
    .unwrap();
    std::fs::set_permissions(&script, std::fs::Permissions::from_mode(0o755)).unwrap();
    let dir = base.join("run");
    let o = Command::new(bin("hmas"))
        .args(["run", "--out", dir.to_str().unwrap(), "--workers", "2"])
        .args(["--eval-timeout", "1"])
        .args(MEDIUM)
        .env("HMAS_WORKER_BIN", &script)
        .output()
        .unwrap();
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    assert!(
        base.join("hung-once").exists(),
        "the hanging worker never started"
    );
    assert_eq!(err.matches("hung (no answer for 1s)").count(), 1, "{err}");
    assert_eq!(
        std::fs::read_to_string(dir.join("best.json")).unwrap(),
        reference
    );
}

/// The default GA (the README's first command) keeps every key of the recorded `best.json`
/// files byte for byte, for seeds 1 and 2. They were recorded with the portable elementary
/// functions (`hmas_model::math`), so they hold on any x86-64 machine; the files recorded before
/// with the C library's CPU-chosen variants had the same weights, K, generations and evaluation
/// counts, and RMS values that differed in the last bits only (≤ 1e-13 relative).
#[test]
fn default_runs_reproduce_the_golden_best_json() {
    let base = temp_dir("golden");
    for seed in ["1", "2"] {
        let dir = base.join(seed);
        let o = hmas(&["run", "--seed", seed, "--out", dir.to_str().unwrap()]);
        assert!(o.status.success(), "hmas run --seed {seed}: {}", stderr(&o));
        let golden: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(
                Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("golden/best-seed-{seed}.json")),
            )
            .unwrap(),
        )
        .unwrap();
        let now: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("best.json")).unwrap()).unwrap();
        let golden = golden.as_object().unwrap();
        assert!(golden.len() >= 14, "{golden:?}");
        for (k, v) in golden {
            assert_eq!(
                serde_json::to_string(v).unwrap(),
                serde_json::to_string(&now[k]).unwrap(),
                "seed {seed}: best.json key `{k}` changed"
            );
        }
    }
}

/// A failure after the search (here the Bryson design of an implausible car that the user
/// insisted on) never loses the search: best.json, history.csv and report.md are written, the
/// report says what failed and names the implausible parameter, and the exit code is 1.
#[test]
fn a_failure_after_the_search_keeps_its_result_and_says_what_failed() {
    let dir = temp_dir("after-search");
    let cfg = dir.join("long.toml");
    std::fs::write(
        &cfg,
        "[vehicle]\nl_f = 1200.0\n[ga]\npopulation = 6\ngenerations = 3\n",
    )
    .unwrap();
    let run = dir.join("run");
    let o = hmas(&[
        "run",
        "--allow-implausible",
        "--workers",
        "0",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("the search finished"), "{err}");
    let best: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("best.json")).unwrap()).unwrap();
    assert!(best["h"].as_f64().unwrap().is_finite());
    assert_eq!(best["weights"]["q"].as_array().unwrap().len(), 11);
    let history = std::fs::read_to_string(run.join("history.csv")).unwrap();
    assert_eq!(history.lines().count(), 4, "{history}");
    let md = std::fs::read_to_string(run.join("report.md")).unwrap();
    assert!(md.contains("## What failed"), "{md}");
    assert!(md.contains("LQR without GA: Riccati"), "{md}");
    assert!(md.contains("`vehicle.l_f` = 1200 m"), "{md}");
    assert!(md.contains("## Best weights"), "{md}");
}

/// Two writers never share a run directory: a second `resume` while one runs is refused with
/// the holder's pid, and the checkpoint the first one writes stays whole.
#[test]
fn a_second_resume_is_refused_while_a_run_holds_the_directory() {
    let base = temp_dir("lock");
    let dir = base.join("run");
    let mut child = spawn_run(&dir, "0");
    let t0 = Instant::now();
    while generations_done(&dir) < 2 && t0.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(2));
    }
    let o = hmas(&["resume", dir.to_str().unwrap(), "--workers", "0"]);
    let err = stderr(&o);
    let still_running = child.try_wait().unwrap().is_none();
    assert_eq!(o.status.code(), Some(1), "{err}");
    if still_running {
        assert!(
            err.contains(&format!("in use by pid {}", child.id())),
            "{err}"
        );
    }
    let o = hmas(&["run", "--out", dir.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(child.wait().unwrap().success());
    // The run finished on its own, its checkpoint whole: a resume now reads it, and with
    // nothing left to do leaves the finished run's files as they are.
    let report = std::fs::read(dir.join("report.md")).unwrap();
    let o = hmas(&["resume", dir.to_str().unwrap(), "--workers", "0"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("nothing to do"), "{}", stderr(&o));
    assert_eq!(std::fs::read(dir.join("report.md")).unwrap(), report);
    let left: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(left.is_empty(), "temp files left: {left:?}");
}

/// A `hmas worker` wrapper that answers wrongly (`--lie MODE`) when it is worker slot `slot`.
fn lying_worker(base: &Path, slot: u32, mode: &str) -> std::path::PathBuf {
    use std::os::unix::fs::PermissionsExt;
    let script = base.join(format!("hmas-worker-{mode}"));
    std::fs::write(
        &script,
        format!(
            "#!/bin/sh\nif [ \"$HMAS_IPC_WORKER_ID\" = {slot} ]; then\n  \
             exec '{}' \"$@\" --lie {mode}\nfi\nexec '{}' \"$@\"\n",
            bin("hmas").display(),
            bin("hmas").display()
        ),
    )
    .unwrap();
    std::fs::set_permissions(&script, std::fs::Permissions::from_mode(0o755)).unwrap();
    script
}

/// Results are verified, not trusted: a worker that forges plausible results (caught by the
/// coordinator's re-evaluation) or sends inconsistent ones (caught on arrival) is evicted,
/// the run ends with the in-process result bit for bit, and the report says what happened.
#[test]
fn lying_workers_are_caught_and_change_nothing() {
    let base = temp_dir("liars");
    let reference = run_to(&base.join("ref"), "0", &MEDIUM);
    for (mode, said) in [
        ("forge", "returned a wrong result"),
        ("garbage", "evicted after 3 bad answers"),
    ] {
        let dir = base.join(mode);
        let o = Command::new(bin("hmas"))
            .args(["run", "--out", dir.to_str().unwrap(), "--workers", "2"])
            .args(MEDIUM)
            .env("HMAS_WORKER_BIN", lying_worker(&base, 1, mode))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "{mode}: {err}");
        assert!(err.contains(said), "{mode}: {err}");
        assert_eq!(
            std::fs::read_to_string(dir.join("best.json")).unwrap(),
            reference,
            "{mode}: the lies changed the result"
        );
        let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
        assert!(
            md.contains("## Integrity") && md.contains(said),
            "{mode}: {md}"
        );
    }
}

/// A checkpoint whose checksum is right but whose contents are not (an individual with 14
/// genes) is refused with a message, not a panic; one written by another build (its cached
/// evaluations would mix with this one's) is refused unless the user insists.
#[test]
fn inconsistent_or_other_build_checkpoints_are_refused() {
    use hmas_coordinator::checkpoint::{decode, encode};
    let base = temp_dir("ckpt-check");
    let dir = base.join("run");
    run_to(&dir, "0", &["--population", "8", "--generations", "3"]);
    let path = dir.join("checkpoint.bin");
    let good = std::fs::read(&path).unwrap();
    let ck = decode(&good, &path).unwrap();
    assert!(ck.build.starts_with("hmas "), "{}", ck.build);
    let resume = |extra: &[&str]| {
        let mut args = vec!["resume", dir.to_str().unwrap(), "--generations", "5"];
        args.extend_from_slice(&["--workers", "0"]);
        args.extend_from_slice(extra);
        hmas(&args)
    };

    let mut odd = ck.clone();
    odd.state.population[0].pop();
    std::fs::write(&path, encode(&odd)).unwrap();
    let o = resume(&[]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("an individual with 14 genes") && !err.contains("panicked"),
        "{err}"
    );

    let mut other = ck.clone();
    other.build = "hmas 0.0.1 evaluator 0123456789abcdef".into();
    std::fs::write(&path, encode(&other)).unwrap();
    let o = resume(&[]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("computed by hmas 0.0.1") && err.contains("--allow-other-build"),
        "{err}"
    );
    assert_eq!(std::fs::read(&path).unwrap(), encode(&other), "left alone");
    let o = resume(&["--allow-other-build"]);
    assert!(finished(&o), "{}", stderr(&o));
    assert_eq!(generations_done(&dir), 5);
}

/// A run with a margin requirement states its price: the same search without it, whose best H
/// is what a separate run without the requirement (same seed and budget) finds, bit for bit.
#[test]
fn a_margin_requirement_reports_its_price_in_h() {
    let base = temp_dir("price");
    let cfg = base.join("margin.toml");
    std::fs::create_dir_all(&base).unwrap();
    std::fs::write(&cfg, "[fitness]\nmin_disk_margin = 0.667\n").unwrap();
    let small = ["--population", "12", "--generations", "6"];
    let mut args = vec!["--config", cfg.to_str().unwrap()];
    args.extend_from_slice(&small);
    let with: serde_json::Value =
        serde_json::from_str(&run_to(&base.join("with"), "0", &args)).unwrap();
    let without: serde_json::Value =
        serde_json::from_str(&run_to(&base.join("without"), "0", &small)).unwrap();
    let p: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(base.join("with/price_of_margin.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(p["h_with"], with["h"]);
    assert_eq!(p["h_without"], without["h"]);
    assert_eq!(p["min_disk_margin"], 0.667);
    let md = std::fs::read_to_string(base.join("with/report.md")).unwrap();
    assert!(md.contains("## The price of the margin"), "{md}");
    assert!(!std::fs::read_to_string(base.join("without/report.md"))
        .unwrap()
        .contains("price of the margin"));
}

/// A search whose best design is infeasible writes every file and exits with status 2, so
/// that a script can tell it from a feasible result (0) and from a failure (1).
#[test]
fn an_infeasible_best_exits_with_status_2() {
    let base = temp_dir("infeasible");
    std::fs::create_dir_all(&base).unwrap();
    let cfg = base.join("caps.toml");
    std::fs::write(
        &cfg,
        "[fitness]\nc = [0.1, 0.1, 0.1, 0.1, 0.1, 1.2, 1.2, 1.2, 1.2, 1.2, 1.2]\n",
    )
    .unwrap();
    let dir = base.join("run");
    let o = hmas_tests::small_run(Some(&cfg), &dir, 8, 3);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("the best design is infeasible"),
        "{}",
        stderr(&o)
    );
    let best: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("best.json")).unwrap()).unwrap();
    assert_eq!(best["feasible"], false);
    assert!(dir.join("report.md").exists());
}
