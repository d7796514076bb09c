//! The car's code (SPEC §17, §18): the generated C of the sampled controller and the vehicle,
//! closed in a C test bench, gives hmas's own run of that loop bit for bit; the two FMUs pass
//! FMPy's validation and, connected by a master loop over FMPy, reproduce it too; the files are
//! deterministic; and what cannot be written says why.

use std::path::{Path, PathBuf};
use std::process::Command;

use hmas_tests::{finished, hmas, stderr, stdout, temp_dir};

/// The ECU's rate of the tests: the LQG example's loop holds at it.
const RATE: &str = "5000";
/// The actuator limit of the test design: low enough to clip on the road of the test.
const F_SAT: f64 = 40.0;

/// A small GA of the LQG example with `actuator` as its `[actuator]` section.
fn lqg_run(base: &Path, actuator: &str) -> PathBuf {
    let example = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/lqg.toml");
    let mut cfg = std::fs::read_to_string(example).unwrap();
    cfg.push_str(&format!("\n[actuator]\n{actuator}\n"));
    let cfg_path = base.join("lqg.toml");
    std::fs::write(&cfg_path, cfg).unwrap();
    let dir = base.join("run");
    let o = hmas_tests::small_run(Some(&cfg_path), &dir, 12, 4);
    assert!(finished(&o), "{}", stderr(&o));
    dir
}

fn export(run: &Path, extra: &[&str]) {
    let mut args = vec!["export", run.to_str().unwrap()];
    args.extend_from_slice(extra);
    let o = hmas(&args);
    assert!(o.status.success(), "export {extra:?}: {}", stderr(&o));
}

/// Rows of numbers of a CSV file with a header.
fn csv_rows(text: &str) -> (Vec<String>, Vec<Vec<f64>>) {
    let mut lines = text.lines();
    let header = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect();
    let rows = lines
        .filter(|l| !l.is_empty())
        .map(|l| l.split(',').map(|v| v.parse::<f64>().unwrap()).collect())
        .collect();
    (header, rows)
}

#[test]
fn the_cars_code_runs_the_loop_as_hmas_does() {
    let base = temp_dir("car-code");
    let run = lqg_run(&base, &format!("saturate = true\nf_sat = {F_SAT}"));
    check_car_code(&base, &run, Some(F_SAT));
}

/// 26 states: the vehicle with the actuators' lags, its filter with 30.
#[test]
fn the_cars_code_of_a_lagged_actuator_runs_the_loop_as_hmas_does() {
    let base = temp_dir("car-code-lag");
    let run = lqg_run(&base, "bandwidth_hz = 20");
    check_car_code(&base, &run, None);
}

/// A small GA of the preview example (full-state weights, the default sensors' filter in the
/// exported controller) with its `preview = "wheelbase"` line replaced by `control` (when not
/// empty) and `actuator` as its `[actuator]` section.
fn preview_run(base: &Path, control: &str, actuator: &str) -> PathBuf {
    let example = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/preview.toml");
    let mut cfg = std::fs::read_to_string(example).unwrap();
    if !control.is_empty() {
        let line = "\npreview = \"wheelbase\"\n";
        assert!(cfg.contains(line), "the preview example changed");
        cfg = cfg.replace(line, &format!("\n{control}\n"));
    }
    cfg.push_str(&format!("\n[actuator]\n{actuator}\n"));
    let cfg_path = base.join("preview.toml");
    std::fs::write(&cfg_path, cfg).unwrap();
    let dir = base.join("run");
    let o = hmas_tests::small_run(Some(&cfg_path), &dir, 12, 4);
    assert!(finished(&o), "{}", stderr(&o));
    dir
}

/// With road preview (SPEC §19): the road heights ahead are inputs of the C step and of the
/// FMU, read from the road record, and the C and the FMUs still give hmas's run bit for bit;
/// wheelbase preview with an actuator limit that clips.
#[test]
fn the_cars_code_with_wheelbase_preview_runs_the_loop_as_hmas_does() {
    let base = temp_dir("car-code-preview");
    let run = preview_run(&base, "", &format!("saturate = true\nf_sat = {F_SAT}"));
    let v = check_car_code(&base, &run, Some(F_SAT));
    check_preview(&base, &run, &v, 0.0, Some(F_SAT));
}

/// A look-ahead of a fractional number of ticks (251.5 at 5 kHz): the front samples too are
/// interpolated between measurements.
#[test]
fn the_cars_code_with_look_ahead_runs_the_loop_as_hmas_does() {
    let base = temp_dir("car-code-ahead");
    let run = preview_run(
        &base,
        "preview = \"ahead\"\npreview_ahead_s = 0.0503",
        "bandwidth_hz = 20",
    );
    let v = check_car_code(&base, &run, None);
    check_preview(&base, &run, &v, 0.0503, None);
}

/// An LQG design with wheelbase preview (SPEC §19): the feedforward runs on the estimator's
/// own front road states, so the C step and the FMU have no road inputs, and the C and the FMUs
/// still give hmas's run bit for bit, with an actuator limit that clips.
#[test]
fn the_cars_code_with_estimated_preview_runs_the_loop_as_hmas_does() {
    let base = temp_dir("car-code-estimated");
    let run = preview_run(
        &base,
        "preview = \"wheelbase\"\ncontroller = \"lqg\"",
        &format!("saturate = true\nf_sat = {F_SAT}"),
    );
    let v = check_car_code(&base, &run, Some(F_SAT));
    assert_eq!(v["road_inputs"], serde_json::json!([]));
    let header = std::fs::read_to_string(base.join("c/hmas_controller.h")).unwrap();
    for must in [
        "#define HMAS_CONTROLLER_N_RING",
        "its front road states xi[",
        "(q1_hat, q2_hat at (k+1)T)",
        "those of the feedback alone",
    ] {
        assert!(header.contains(must), "the header lacks `{must}`");
    }
    for never in ["HMAS_CONTROLLER_N_R ", "road_ahead_1", "const double r["] {
        assert!(!header.contains(never), "the header has `{never}`");
    }
    let c: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(base.join("controller.json")).unwrap())
            .unwrap();
    let p = &c["preview"];
    assert_eq!(p["inputs"], serde_json::json!([]));
    assert_eq!(
        p["road_state_names"],
        serde_json::json!(["q1_hat", "q2_hat"]),
        "{p}"
    );
    let (tau, dt) = (p["tau_s"].as_f64().unwrap(), p["dt"].as_f64().unwrap());
    let ring = p["ring_length"].as_u64().unwrap() as f64;
    assert!(
        ring >= tau / dt && ring < tau / dt + 2.0,
        "ring {ring} for tau {tau}, dt {dt}"
    );
    let road = std::fs::read_to_string(base.join("sim/road.csv")).unwrap();
    assert!(road.starts_with("t,road_q1,road_q2,road_q3,road_q4\n"));
    replay_the_json_law(&c, &road, &base, Some(F_SAT));
    // The design's own export carries the kernel and says what drives it.
    let out = base.join("design.json");
    export(&run, &["--format", "json", "--out", out.to_str().unwrap()]);
    let d: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert!(
        d["preview"]["road_source"]
            .as_str()
            .unwrap_or("")
            .starts_with("estimated"),
        "{}",
        d["preview"]
    );
}

/// What a preview export says of its road inputs, and `hmas simulate` on its own record (after
/// [`check_car_code`] in `base`).
fn check_preview(
    base: &Path,
    run: &Path,
    cosim: &serde_json::Value,
    ahead: f64,
    f_sat: Option<f64>,
) {
    assert_eq!(
        cosim["road_inputs"],
        serde_json::json!(["road_ahead_1", "road_ahead_2"])
    );
    let header = std::fs::read_to_string(base.join("c/hmas_controller.h")).unwrap();
    for must in [
        "r[0]  road_ahead_1",
        "r[1]  road_ahead_2",
        "#define HMAS_CONTROLLER_N_RING",
        "const double r[HMAS_CONTROLLER_N_R]",
        "those of the feedback alone",
    ] {
        assert!(header.contains(must), "the header lacks `{must}`");
    }
    let c: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(base.join("controller.json")).unwrap())
            .unwrap();
    let p = &c["preview"];
    assert_eq!(
        p["inputs"],
        serde_json::json!(["road_ahead_1", "road_ahead_2"])
    );
    assert_eq!(p["ahead_s"].as_f64().unwrap(), ahead);
    let (tau, dt) = (p["tau_s"].as_f64().unwrap(), p["dt"].as_f64().unwrap());
    let ring = p["ring_length"].as_u64().unwrap() as f64;
    // The ring spans the wheelbase delay and the look-ahead, to a tick of interpolation.
    assert!(
        ring >= (tau + ahead) / dt && ring < (tau + ahead) / dt + 2.0,
        "ring {ring} for tau {tau}, ahead {ahead}, dt {dt}"
    );
    assert_eq!(p["taps"].as_array().unwrap().len() as f64, ring);
    let road = std::fs::read_to_string(base.join("sim/road.csv")).unwrap();
    assert!(road.starts_with("t,road_q1,road_q2,road_q3,road_q4,road_ahead_1,road_ahead_2\n"));
    replay_the_json_law(&c, &road, base, f_sat);
    // The record read back gives the same run; one without the road ahead is refused.
    let simulate = |record: &Path, out: &Path| {
        hmas(&[
            "simulate",
            run.to_str().unwrap(),
            "--sample-rate",
            RATE,
            "--road",
            record.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
    };
    let again = base.join("sim-again");
    let o = simulate(&base.join("sim/road.csv"), &again);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        std::fs::read(again.join("sampled.csv")).unwrap(),
        std::fs::read(base.join("sim/sampled.csv")).unwrap()
    );
    let short: String = road
        .lines()
        .map(|l| l.splitn(6, ',').take(5).collect::<Vec<_>>().join(",") + "\n")
        .collect();
    let short_path = base.join("short.csv");
    std::fs::write(&short_path, short).unwrap();
    let o = simulate(&short_path, &base.join("sim-short"));
    assert!(!o.status.success());
    assert!(stderr(&o).contains("road_ahead_1"), "{}", stderr(&o));
}

/// The JSON export is the whole law: its A, B, C, `preview.gamma_u` and taps, stepped as
/// `preview.law` says on the measurements (the road ahead, or the estimate's road states
/// `preview.road_states`) and the applied commands of `hmas simulate`'s run,
/// give that run's next command at every tick. (Fed the applied command, the estimator is the
/// stable Φ = A − Γ_u C: a replay does not diverge as the controller alone would.)
fn replay_the_json_law(c: &serde_json::Value, road: &str, base: &Path, f_sat: Option<f64>) {
    let mat = |v: &serde_json::Value| -> Vec<Vec<f64>> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|r| {
                r.as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_f64().unwrap())
                    .collect()
            })
            .collect()
    };
    let d = &c["discrete"];
    let (a, b, cc) = (mat(&d["a"]), mat(&d["b"]), mat(&d["c"]));
    let g = mat(&c["preview"]["gamma_u"]);
    let taps: Vec<Vec<Vec<f64>>> = c["preview"]["taps"]
        .as_array()
        .unwrap()
        .iter()
        .map(mat)
        .collect();
    let n = a.len();
    let (names, sampled) =
        csv_rows(&std::fs::read_to_string(base.join("sim/sampled.csv")).unwrap());
    let (_, road) = csv_rows(road);
    let sensors: Vec<usize> = c["inputs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| names.iter().position(|h| h == s.as_str().unwrap()).unwrap())
        .collect();
    let mut x = vec![0.0; n];
    let mut ring: Vec<[f64; 2]> = Vec::new();
    let mut worst: f64 = 0.0;
    let scale = sampled
        .iter()
        .flat_map(|r| r[1..5].iter())
        .fold(0.0f64, |m, v| m.max(v.abs()));
    for k in 0..sampled.len() - 1 {
        let u: Vec<f64> = sampled[k][1..5].to_vec();
        let y: Vec<f64> = sensors.iter().map(|&i| sampled[k][i]).collect();
        let cx: Vec<f64> = (0..4)
            .map(|i| (0..n).map(|j| cc[i][j] * x[j]).sum())
            .collect();
        x = (0..n)
            .map(|i| {
                (0..n).map(|j| a[i][j] * x[j]).sum::<f64>()
                    + (0..y.len()).map(|j| b[i][j] * y[j]).sum::<f64>()
                    + (0..4).map(|j| g[i][j] * (u[j] - cx[j])).sum::<f64>()
            })
            .collect();
        // The ring takes the road heights ahead measured at kT, or the estimator's own front
        // road states of x_{k+1}.
        let r = match c["preview"]["road_states"].as_array() {
            Some(st) => {
                let i = |j: usize| st[j].as_u64().unwrap() as usize;
                [x[i(0)], x[i(1)]]
            }
            None => [road[k][5], road[k][6]],
        };
        ring.insert(0, r);
        ring.truncate(taps.len());
        for f in 0..4 {
            let mut v: f64 = (0..n).map(|j| cc[f][j] * x[j]).sum();
            for (t, r) in taps.iter().zip(&ring) {
                v += t[f][0] * r[0] + t[f][1] * r[1];
            }
            if let Some(s) = f_sat {
                v = v.clamp(-s, s);
            }
            worst = worst.max((v - sampled[k + 1][1 + f]).abs() / scale);
        }
    }
    assert!(
        worst < 1e-9,
        "the JSON's law gives the commands to {worst:e}"
    );
}

/// The C bench and the FMUs against `hmas simulate` on one run at [`RATE`]; the co-simulation's
/// report.
fn check_car_code(base: &Path, run: &Path, f_sat: Option<f64>) -> serde_json::Value {
    let run = run.to_path_buf();
    let sim = base.join("sim");
    let o = hmas(&[
        "simulate",
        run.to_str().unwrap(),
        "--sample-rate",
        RATE,
        "--seconds",
        "2",
        "--out",
        sim.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("10000 ticks"), "{}", stdout(&o));
    let (names, reference) = csv_rows(&std::fs::read_to_string(sim.join("sampled.csv")).unwrap());
    assert_eq!(reference.len(), 10_000);
    // The limit is active on this road, so the saturating branch is what is compared.
    if let Some(f) = f_sat {
        let clipped = reference
            .iter()
            .filter(|r| r[1..5].iter().any(|u| u.abs() == f))
            .count();
        assert!(
            clipped > 0,
            "the actuator limit never clipped: the test would not cover it"
        );
    }
    assert!(reference.iter().flatten().all(|v| v.is_finite()));

    // The C, compiled as docs/export.md says, closed with the vehicle's C in a test bench.
    let c = base.join("c");
    export(
        &run,
        &[
            "--controller",
            "--sample-rate",
            RATE,
            "--format",
            "c",
            "--out",
            c.to_str().unwrap(),
        ],
    );
    export(
        &run,
        &[
            "--plant",
            "--sample-rate",
            RATE,
            "--format",
            "c",
            "--out",
            c.to_str().unwrap(),
        ],
    );
    let header = std::fs::read_to_string(c.join("hmas_controller.h")).unwrap();
    let sat = match f_sat {
        Some(f) => format!("saturation: the command is clipped to +-{f} N"),
        None => "saturation: none".to_string(),
    };
    for must in [
        "config (model) hash:",
        "weights q1..q11:",
        "filter knobs:",
        "sample rate: 5000 Hz",
        sat.as_str(),
        "multiloop disk margin",
        "y[0]  zs_acc_1",
    ] {
        assert!(
            header.contains(must),
            "the header lacks `{must}`:\n{header}"
        );
    }
    let bench_src = Path::new(env!("CARGO_MANIFEST_DIR")).join("c/closed_loop.c");
    let bench = base.join("closed_loop");
    // The flags the exporter documents and compiles FMUs with; they hold the strict ones
    // the C must pass and the one that keeps hmas's bits.
    let flags = hmas_coordinator::ecu_c::C_FLAGS;
    for f in [
        "-std=c99",
        "-Wall",
        "-Wextra",
        "-Werror",
        "-pedantic",
        "-ffp-contract=off",
    ] {
        assert!(flags.contains(&f), "C_FLAGS lacks {f}");
    }
    let cc = Command::new("cc")
        .args(flags)
        .arg("-I")
        .arg(&c)
        .arg(&bench_src)
        .arg(c.join("hmas_controller.c"))
        .arg(c.join("hmas_vehicle.c"))
        .arg("-o")
        .arg(&bench)
        .output()
        .expect("cc: a C compiler is needed for this test");
    assert!(
        cc.status.success(),
        "{}",
        String::from_utf8_lossy(&cc.stderr)
    );
    let controller: serde_json::Value = {
        let p = base.join("controller.json");
        export(
            &run,
            &[
                "--controller",
                "--sample-rate",
                RATE,
                "--out",
                p.to_str().unwrap(),
            ],
        );
        serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
    };
    let sensors: Vec<String> = controller["inputs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| {
            let n = v.as_str().unwrap();
            // Column 0 of sampled.csv is t, then 4 commands, then the vehicle's outputs.
            (names.iter().position(|h| h == n).unwrap() - 5).to_string()
        })
        .collect();
    let o = Command::new(&bench)
        .arg(sim.join("road.csv"))
        .args(&sensors)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let bench_rows: Vec<Vec<f64>> = String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| l.split(',').map(|v| v.parse::<f64>().unwrap()).collect())
        .collect();
    assert_eq!(bench_rows.len(), reference.len());
    for (k, (a, b)) in bench_rows.iter().zip(&reference).enumerate() {
        for (j, (x, y)) in a.iter().zip(b).enumerate() {
            assert!(
                x.to_bits() == y.to_bits(),
                "tick {k}, {}: C {x:e} but hmas {y:e}",
                names[j]
            );
        }
    }

    // The FMUs: validated, and co-simulated by FMPy on the same road.
    let fmu = |extra: &[&str], out: &Path| {
        let mut args = extra.to_vec();
        args.extend_from_slice(&[
            "--sample-rate",
            RATE,
            "--format",
            "fmu",
            "--out",
            out.to_str().unwrap(),
        ]);
        export(&run, &args);
        std::fs::read(out).unwrap()
    };
    let ctrl = base.join("controller.fmu");
    let veh = base.join("vehicle.fmu");
    let ctrl_bytes = fmu(&["--controller"], &ctrl);
    let veh_bytes = fmu(&["--plant"], &veh);
    // Deterministic: the same design gives the same bytes, C and FMU.
    let again = base.join("again");
    assert_eq!(
        fmu(&["--controller"], &again.with_extension("c.fmu")),
        ctrl_bytes
    );
    assert_eq!(fmu(&["--plant"], &again.with_extension("v.fmu")), veh_bytes);
    export(
        &run,
        &[
            "--controller",
            "--sample-rate",
            RATE,
            "--format",
            "c",
            "--out",
            again.to_str().unwrap(),
        ],
    );
    for f in ["hmas_controller.h", "hmas_controller.c"] {
        assert_eq!(
            std::fs::read(c.join(f)).unwrap(),
            std::fs::read(again.join(f)).unwrap(),
            "{f} differs between two exports"
        );
    }
    let py = hmas_tests::python("fmpy, numpy");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("peers/fmu_cosim.py");
    let o = Command::new(&py)
        .arg(script)
        .arg(&ctrl)
        .arg(&veh)
        .arg(sim.join("road.csv"))
        .arg(sim.join("sampled.csv"))
        .output()
        .unwrap();
    let out = stdout(&o);
    assert!(o.status.success(), "{out}\n{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_str(out.lines().last().unwrap()).unwrap();
    assert_eq!(v["ticks"], 10_000);
    assert!(
        v["worst_relative_to_rms"].as_f64().unwrap() <= 1e-9,
        "{out}"
    );
    assert_eq!(v["other_step_refused"], true);
    v
}

#[test]
fn car_code_that_cannot_be_written_says_why() {
    let base = temp_dir("car-code-refusals");
    let dir = base.join("run");
    let o = hmas_tests::small_run(None, &dir, 8, 2);
    assert!(finished(&o), "{}", stderr(&o));
    let d = dir.to_str().unwrap();
    let out = base.join("x");
    let o_ = out.to_str().unwrap();
    for (args, says) in [
        (
            vec!["export", d, "--controller", "--format", "c", "--out", o_],
            "give --sample-rate",
        ),
        (
            vec!["export", d, "--plant", "--out", o_],
            "--format c or fmu",
        ),
        (vec!["export", d, "--format", "fmu", "--out", o_], "--plant"),
        (
            vec![
                "export",
                d,
                "--plant",
                "--controller",
                "--format",
                "c",
                "--out",
                o_,
            ],
            "one at a time",
        ),
        (
            vec!["export", d, "--plant", "--format", "fmu"],
            "--out FILE.fmu",
        ),
        (vec!["export", d, "--plant", "--format", "c"], "--out DIR"),
    ] {
        let o = hmas(&args);
        assert_eq!(o.status.code(), Some(1), "{args:?}");
        assert!(stderr(&o).contains(says), "{args:?}: {}", stderr(&o));
    }
    // No C compiler: a clear message and no file.
    let fmu = base.join("v.fmu");
    let o = Command::new(hmas_tests::bin("hmas"))
        .args([
            "export",
            d,
            "--plant",
            "--format",
            "fmu",
            "--out",
            fmu.to_str().unwrap(),
        ])
        .env("CC", "/nonexistent/cc")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("no C compiler"), "{}", stderr(&o));
    assert!(!fmu.exists());
    // A road record that is not one, or at another rate.
    let bad = base.join("road.csv");
    std::fs::write(
        &bad,
        "t,road_q1,road_q2,road_q3,road_q4\n0,0,0,0,0\n0.01,0,0,0,0\n",
    )
    .unwrap();
    let o = hmas(&[
        "simulate",
        d,
        "--sample-rate",
        "2000",
        "--road",
        bad.to_str().unwrap(),
        "--out",
        o_,
        "--allow-unstable",
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("at the controller's rate"),
        "{}",
        stderr(&o)
    );
    std::fs::write(&bad, "time,a\n").unwrap();
    let o = hmas(&[
        "simulate",
        d,
        "--sample-rate",
        "2000",
        "--road",
        bad.to_str().unwrap(),
        "--out",
        o_,
        "--allow-unstable",
    ]);
    assert!(stderr(&o).contains("not a road record"), "{}", stderr(&o));
}
