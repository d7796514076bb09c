//! `hmas pareto` with real processes: the same front for 0, 1 and 2 workers and across an
//! interrupted and resumed run; every design of front.json re-evaluated gives its stored
//! objectives; export of a front design; figures and report.

use hmas_tests::{bin, hmas, stderr, stdout, temp_dir};
use serde_json::Value;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const SIZE: [&str; 4] = ["--population", "20", "--generations", "40"];

fn pareto(dir: &Path, workers: &str, extra: &[&str]) {
    let mut args = vec![
        "pareto",
        "--out",
        dir.to_str().unwrap(),
        "--workers",
        workers,
    ];
    args.extend_from_slice(extra);
    let o = hmas(&args);
    assert!(o.status.success(), "hmas pareto failed: {}", stderr(&o));
}

/// Equal front.json texts, with a short message when they differ (the files are long).
fn assert_same_front(dir: &Path, want: &str, what: &str) {
    let got = front(dir);
    if got != want {
        let hv = |t: &str| serde_json::from_str::<Value>(t).unwrap()["hypervolume"].clone();
        panic!(
            "{what}: front.json of {} differs (hypervolume {} vs {})",
            dir.display(),
            hv(&got),
            hv(want)
        );
    }
}

fn front(dir: &Path) -> String {
    std::fs::read_to_string(dir.join("front.json")).expect("front.json")
}

/// history.csv without the wall-time column (the only field that may differ).
fn history(dir: &Path) -> Vec<String> {
    std::fs::read_to_string(dir.join("history.csv"))
        .unwrap()
        .lines()
        .map(|l| l.rsplit_once(',').unwrap().0.to_string())
        .collect()
}

fn rows(dir: &Path) -> usize {
    std::fs::read_to_string(dir.join("history.csv"))
        .map(|s| s.lines().count().saturating_sub(1))
        .unwrap_or(0)
}

#[test]
fn the_front_is_the_same_for_any_worker_count_and_across_resume() {
    let base = temp_dir("pareto-det");
    let reference = base.join("w0");
    pareto(&reference, "0", &SIZE);
    let want = front(&reference);
    let h = history(&reference);
    assert_eq!(h.len(), 41);
    assert!(h[0].starts_with("generation,hypervolume,front_size,feasible_fraction,evaluations"));

    // One worker, stopped after 6 generations and extended to 14 by `hmas resume`.
    let w1 = base.join("w1");
    pareto(&w1, "1", &["--population", "20", "--generations", "6"]);
    let o = hmas(&[
        "resume",
        w1.to_str().unwrap(),
        "--generations",
        "40",
        "--workers",
        "1",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_same_front(&w1, &want, "1 worker + resume");
    assert_eq!(history(&w1), h);

    // Two workers, the coordinator interrupted (SIGTERM) mid-run and resumed.
    let w2 = base.join("w2");
    let mut child = Command::new(bin("hmas"))
        .args(["pareto", "--out", w2.to_str().unwrap(), "--workers", "2"])
        .args(SIZE)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while rows(&w2) < 4 && t0.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(2));
    }
    Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    let status = child.wait().unwrap();
    let done = rows(&w2);
    assert_eq!(
        status.code(),
        Some(130),
        "interrupted after {done} generations"
    );
    assert!((4..41).contains(&done), "{done}");
    let o = hmas(&["resume", w2.to_str().unwrap(), "--workers", "2"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains(&format!("resuming {} at generation {done}", w2.display())));
    assert_same_front(&w2, &want, "2 workers + interrupt + resume");
    assert_eq!(history(&w2), h);
}

/// The means of the configured groups, in the evaluator's order of summation.
fn objectives_of(ratios: &Value) -> Vec<f64> {
    let groups: [&[&str]; 3] = [
        &["zs_acc"],
        &["e1", "e2", "e3", "e4"],
        &["fd1", "fd2", "fd3", "fd4"],
    ];
    groups
        .iter()
        .map(|g| g.iter().map(|n| ratios[*n].as_f64().unwrap()).sum::<f64>() / g.len() as f64)
        .collect()
}

#[test]
fn every_front_design_re_evaluates_to_its_objectives_and_exports() {
    let base = temp_dir("pareto-front");
    let dir = base.join("run");
    pareto(&dir, "0", &["--population", "24", "--generations", "10"]);
    let f: Value = serde_json::from_str(&front(&dir)).unwrap();
    assert_eq!(
        f["objectives"],
        serde_json::json!(["comfort", "motor", "road_holding"])
    );
    assert_eq!(f["reference_point"], serde_json::json!([1.2, 1.2, 1.2]));
    let designs = f["designs"].as_array().unwrap();
    assert!(designs.len() >= 3, "{} designs", designs.len());
    assert!(f["hypervolume"].as_f64().unwrap() > 0.0);
    assert_eq!(designs.iter().filter(|d| d["knee"] == true).count(), 1);
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(md.contains(" force RMS (N) | α |"), "{md}");
    // The finished file states every design's margins (full state: no sensor loops).
    for d in designs {
        let a = d["margins"]["input"]["multiloop"]["alpha"]
            .as_f64()
            .unwrap();
        assert!(a > 0.0 && a < 2.0, "{a}");
        assert_eq!(d["margins"]["law"], "lqr");
        assert!(d["margins"].get("output").is_none());
    }

    // Re-evaluate every design's weights with `hmas evaluate`.
    let lines: String = designs
        .iter()
        .map(|d| format!("{}\n", d["weights"]))
        .collect();
    let input = base.join("front.jsonl");
    std::fs::write(&input, lines).unwrap();
    let o = hmas(&[
        "evaluate",
        "--input",
        input.to_str().unwrap(),
        "--threads",
        "2",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let outs: Vec<Value> = stdout(&o)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(outs.len(), designs.len());
    let mut stored = Vec::new();
    for (i, (d, e)) in designs.iter().zip(&outs).enumerate() {
        assert_eq!(d["index"], i);
        assert_eq!(d["feasible"], true);
        assert_eq!(e["feasible"], true, "design {i}");
        let want: Vec<f64> = d["objectives"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        assert_eq!(objectives_of(&e["ratios"]), want, "design {i}");
        assert_eq!(e["ratios"], d["ratios"], "design {i}");
        stored.push(want);
    }
    // The front is mutually non-dominated and in file order (by the first objective).
    for a in &stored {
        for b in &stored {
            let dominates = a.iter().zip(b).all(|(x, y)| x <= y) && a != b;
            assert!(!dominates, "{a:?} dominates {b:?}");
        }
    }
    assert!(stored.windows(2).all(|w| w[0][0] <= w[1][0]));

    // Export design 0 and the knee; a number past the front is refused, --design is needed.
    let knee = f["knee"].as_u64().unwrap().to_string();
    for n in ["0", knee.as_str()] {
        let o = hmas(&["export", dir.to_str().unwrap(), "--design", n]);
        assert!(o.status.success(), "{}", stderr(&o));
        let e: Value = serde_json::from_str(&stdout(&o)).unwrap();
        let k = e["k"].as_array().unwrap();
        assert_eq!((k.len(), k[0].as_array().unwrap().len()), (4, 22));
        let d = &designs[n.parse::<usize>().unwrap()];
        assert_eq!(e["weights"], d["weights"], "{e}");
    }
    // `--design knee` is the knee's number.
    let by_name = hmas(&["export", dir.to_str().unwrap(), "--design", "knee"]);
    assert!(by_name.status.success(), "{}", stderr(&by_name));
    let by_number = hmas(&["export", dir.to_str().unwrap(), "--design", &knee]);
    assert_eq!(stdout(&by_name), stdout(&by_number));
    let past = designs.len().to_string();
    let o = hmas(&["export", dir.to_str().unwrap(), "--design", &past]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("there is no design"), "{}", stderr(&o));
    let o = hmas(&["export", dir.to_str().unwrap()]);
    assert!(stderr(&o).contains("--design N"), "{}", stderr(&o));
    let o = hmas(&["plot", "--run", dir.to_str().unwrap()]);
    assert!(
        stderr(&o).contains("Pareto run, not a GA run"),
        "{}",
        stderr(&o)
    );

    // The report links figures that exist and names the key designs.
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(md.contains("| knee") || md.contains(", knee"), "{md}");
    assert!(md.contains("best comfort") && md.contains("Bryson"));
    let links: Vec<&str> = md
        .lines()
        .filter_map(|l| l.strip_prefix("!["))
        .filter_map(|l| l.split("](").nth(1))
        .collect();
    assert_eq!(links.len(), 4, "three projections and the hypervolume");
    for l in links {
        assert!(dir.join(l.trim_end_matches(')')).exists(), "{l}");
    }
}

/// Objectives with `force` need a reference point; a bad group names the index.
#[test]
fn objective_groups_are_checked_before_any_work() {
    let base = temp_dir("pareto-cfg");
    let cfg = base.join("c.toml");
    std::fs::write(&cfg, "[pareto]\nobjectives = [[\"zs_acc\"], [\"force\"]]\n").unwrap();
    let out = base.join("run");
    let o = hmas(&[
        "pareto",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("pareto.reference"), "{}", stderr(&o));
    assert!(!out.exists(), "nothing is created for a refused config");
    std::fs::write(&cfg, "[pareto]\nobjectives = [[\"zs_acc\"], [\"e9\"]]\n").unwrap();
    let o = hmas(&[
        "pareto",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(stderr(&o).contains("unknown index `e9`"), "{}", stderr(&o));
    // With a reference, force is an objective in kN.
    std::fs::write(
        &cfg,
        "[pareto]\nobjectives = [[\"zs_acc\"], [\"force\"]]\nreference = { force = 1.5 }\n",
    )
    .unwrap();
    let o = hmas(&[
        "pareto",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--workers",
        "0",
        "--population",
        "12",
        "--generations",
        "4",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let f: Value = serde_json::from_str(&front(&out)).unwrap();
    assert_eq!(f["objectives"], serde_json::json!(["zs_acc", "force"]));
    assert_eq!(f["reference_point"], serde_json::json!([1.2, 1.5]));
    for d in f["designs"].as_array().unwrap() {
        let force: f64 = d["force_rms"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .sum::<f64>()
            / 4e3;
        assert_eq!(d["objectives"][1].as_f64().unwrap(), force);
    }
}
