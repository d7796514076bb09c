//! `[ga] tie_left_right` with the real executable: every candidate a tied GA or Pareto run
//! evaluates has w_left == w_right bit for bit, the best design of the symmetric default car
//! is symmetric, a tied run interrupted and resumed (with other worker counts) ends as the
//! uninterrupted one, a resume under the other setting is refused naming the key, and the
//! reports say the weights were tied.

use hmas_coordinator::checkpoint::{decode, decode_as};
use hmas_coordinator::pareto::ParetoRun;
use hmas_tests::{bin, finished, hmas, stderr, temp_dir};
use serde_json::Value;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const TIED: &str = "[ga]\ntie_left_right = true\n";
const MEDIUM: [&str; 4] = ["--population", "30", "--generations", "40"];
/// (left, right) weight indices: e1/e2, e3/e4, fd1/fd2, fd3/fd4 in q; r1/r2, r3/r4.
const PAIRS: [(usize, usize); 6] = [(1, 2), (3, 4), (5, 6), (7, 8), (11, 12), (13, 14)];

fn config(base: &Path) -> std::path::PathBuf {
    let p = base.join("tied.toml");
    std::fs::write(&p, TIED).unwrap();
    p
}

fn rows(dir: &Path) -> usize {
    std::fs::read_to_string(dir.join("history.csv"))
        .map(|s| s.lines().count().saturating_sub(1))
        .unwrap_or(0)
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// The 15 weights of a weights document ({"q": [11], "r": [4]}).
fn weights(w: &Value) -> Vec<f64> {
    let q = w["q"].as_array().unwrap().iter();
    q.chain(w["r"].as_array().unwrap())
        .map(|x| x.as_f64().unwrap())
        .collect()
}

fn assert_tied(w: &[f64], what: &str) {
    for (a, b) in PAIRS {
        assert_eq!(
            w[a].to_bits(),
            w[b].to_bits(),
            "{what}: weights {a} and {b}: {w:?}"
        );
    }
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / a.abs().max(b.abs())
}

/// Left and right indices of a design of the symmetric car agree to rounding.
fn assert_symmetric(rms: &Value, force: &[Value], what: &str) {
    for (l, r) in [("e1", "e2"), ("e3", "e4"), ("fd1", "fd2"), ("fd3", "fd4")] {
        let (a, b) = (rms[l].as_f64().unwrap(), rms[r].as_f64().unwrap());
        assert!(rel(a, b) < 1e-7, "{what}: {l} {a} vs {r} {b}");
    }
    let f: Vec<f64> = force.iter().map(|x| x.as_f64().unwrap()).collect();
    assert!(
        rel(f[0], f[1]) < 1e-7 && rel(f[2], f[3]) < 1e-7,
        "{what}: forces {f:?}"
    );
}

fn run(dir: &Path, cfg: &Path, workers: &str) -> std::process::Child {
    Command::new(bin("hmas"))
        .args(["run", "--out", dir.to_str().unwrap(), "--workers", workers])
        .args(["--config", cfg.to_str().unwrap()])
        .args(MEDIUM)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

#[test]
fn a_tied_ga_run_is_symmetric_resumes_identically_and_refuses_the_other_setting() {
    let base = temp_dir("tie-ga");
    let cfg = config(&base);
    let reference = base.join("ref");
    let status = run(&reference, &cfg, "0").wait().unwrap();
    assert!(matches!(status.code(), Some(0) | Some(2)), "{status:?}");
    let best_text = std::fs::read_to_string(reference.join("best.json")).unwrap();
    let best: Value = serde_json::from_str(&best_text).unwrap();
    assert_tied(&weights(&best["weights"]), "best.json");
    assert_symmetric(
        &best["rms"],
        best["force_rms"].as_array().unwrap(),
        "best.json",
    );
    assert_eq!(best["tied_weights"][1], serde_json::json!(["e3", "e4"]));
    assert_eq!(best["tied_weights"][5], serde_json::json!(["r3", "r4"]));
    // K of the symmetric design: corner 1's row is corner 2's, mirrored (z_s, θ kept, φ
    // negated, the corner states swapped).
    let k = best["k"].as_array().unwrap();
    let row = |i: usize| -> Vec<f64> {
        k[i].as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    let (k1, k2) = (row(0), row(1));
    let mirror = [0, 1, 2, 4, 3, 6, 5, 8, 7, 10, 9];
    let scale = k1.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    assert_eq!(k1.len(), 22);
    for (j, &a) in k1.iter().enumerate() {
        let (dof, off) = (j % 11, j - j % 11);
        let sign = if dof == 1 { -1.0 } else { 1.0 };
        let b = sign * k2[off + mirror[dof]];
        assert!(
            (a - b).abs() < 1e-6 * scale,
            "K[0][{j}] {a} vs mirrored K[1] {b}"
        );
    }
    let md = std::fs::read_to_string(reference.join("report.md")).unwrap();
    assert!(
        md.contains("weights tied left = right ([ga] tie_left_right): e1 = e2"),
        "{md}"
    );
    // Every evaluated genome of the run (its cache) decodes to tied weights, in 9 genes.
    let path = reference.join("checkpoint.bin");
    let ck = decode(&std::fs::read(&path).unwrap(), &path).unwrap();
    assert_eq!(ck.state.settings.n_genes(), 9);
    assert!(ck.state.cache.len() > 500, "{}", ck.state.cache.len());
    for g in ck.state.cache.keys() {
        assert_tied(&ck.state.settings.decode(g).weights, "an evaluated genome");
    }

    // Interrupted after 4 generations with 2 workers, the setting flipped in config.toml:
    // refused, naming the key, the checkpoint left alone; restored: resumed with 1 worker to
    // the uninterrupted result.
    let dir = base.join("int");
    let mut child = run(&dir, &cfg, "2");
    let t0 = Instant::now();
    while rows(&dir) < 4 && t0.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(2));
    }
    Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert_eq!(child.wait().unwrap().code(), Some(130));
    let done = rows(&dir);
    assert!((4..40).contains(&done), "{done}");
    let cfg_file = dir.join("config.toml");
    let own = std::fs::read_to_string(&cfg_file).unwrap();
    assert!(own.contains("tie_left_right = true"), "{own}");
    std::fs::write(
        &cfg_file,
        own.replace("tie_left_right = true", "tie_left_right = false"),
    )
    .unwrap();
    let before = std::fs::read(dir.join("checkpoint.bin")).unwrap();
    let o = hmas(&["resume", dir.to_str().unwrap(), "--workers", "0"]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("`ga.tie_left_right = false`")
            && err.contains("`ga.tie_left_right = true`")
            && !err.contains("panicked"),
        "{err}"
    );
    assert_eq!(std::fs::read(dir.join("checkpoint.bin")).unwrap(), before);
    std::fs::write(&cfg_file, own).unwrap();
    let o = hmas(&["resume", dir.to_str().unwrap(), "--workers", "1"]);
    assert!(finished(&o), "resume: {}", stderr(&o));
    assert_eq!(
        std::fs::read_to_string(dir.join("best.json")).unwrap(),
        best_text
    );
}

/// The untied default says nothing of a tie, and its weights are free to differ.
#[test]
fn an_untied_run_mentions_no_tie() {
    let base = temp_dir("tie-off");
    let dir = base.join("run");
    let o = hmas_tests::small_run(None, &dir, 16, 6);
    assert!(finished(&o), "{}", stderr(&o));
    let best = json(&dir.join("best.json"));
    assert!(best.get("tied_weights").is_none());
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(!md.contains("tie_left_right):"), "{md}");
    // `hmas config` lists the key, off.
    let o = hmas(&["config"]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("tie_left_right = false"), "{text}");
}

fn pareto(dir: &Path, cfg: &Path, generations: &str) {
    let o = hmas(&[
        "pareto",
        "--out",
        dir.to_str().unwrap(),
        "--workers",
        "0",
        "--config",
        cfg.to_str().unwrap(),
        "--population",
        "20",
        "--generations",
        generations,
    ]);
    assert!(o.status.success(), "hmas pareto: {}", stderr(&o));
}

#[test]
fn a_tied_pareto_run_is_symmetric_and_resumes_identically() {
    let base = temp_dir("tie-pareto");
    let cfg = config(&base);
    let reference = base.join("ref");
    pareto(&reference, &cfg, "12");
    let text = std::fs::read_to_string(reference.join("front.json")).unwrap();
    let front: Value = serde_json::from_str(&text).unwrap();
    assert_eq!(front["tied_weights"][0], serde_json::json!(["e1", "e2"]));
    let designs = front["designs"].as_array().unwrap();
    assert!(!designs.is_empty());
    for d in designs {
        let what = format!("front design {}", d["index"]);
        assert_tied(&weights(&d["weights"]), &what);
        assert_symmetric(&d["rms"], d["force_rms"].as_array().unwrap(), &what);
    }
    let md = std::fs::read_to_string(reference.join("report.md")).unwrap();
    assert!(md.contains("weights tied left = right"), "{md}");
    let path = reference.join("checkpoint.bin");
    let ck = decode_as::<ParetoRun>(&std::fs::read(&path).unwrap(), &path).unwrap();
    let st = &ck.state.state;
    assert_eq!(st.settings.n_genes(), 9);
    for m in st.population.iter().chain(&st.archive) {
        assert_tied(
            &st.point(&m.genes).weights,
            "a population or archive design",
        );
    }
    // Stopped at 5 generations and extended to 12 by a resume with a worker process: the
    // same front.
    let dir = base.join("ext");
    pareto(&dir, &cfg, "5");
    let o = hmas(&[
        "resume",
        dir.to_str().unwrap(),
        "--generations",
        "12",
        "--workers",
        "1",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        std::fs::read_to_string(dir.join("front.json")).unwrap(),
        text
    );
}
