//! Road preview through the CLI: the comparison's preview columns, a GA run that tunes with
//! preview, what its exports carry (the sampled controller's delay line too), and the commands
//! that refuse it.

use hmas_tests::{finished, hmas, small_run, stderr, stdout, temp_dir};
use std::path::Path;

fn example() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/preview.toml")
}

#[test]
fn compare_shows_the_preview_columns_beside_the_lqr() {
    let cfg = example();
    let o = hmas(&["compare", "--config", cfg.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    let random = &v[0]["controllers"];
    let get = |c: &str, k: &str| random[c][k].as_f64().unwrap_or(f64::NAN);
    let rms = |c: &str, k: &str| random[c]["rms"][k].as_f64().unwrap_or(f64::NAN);
    // The rear motors' eccentricity gains most from knowing the rear road; H falls.
    assert!(
        rms("preview_bryson", "e3") < 0.8 * rms("lqr_bryson", "e3"),
        "{} vs {}",
        rms("preview_bryson", "e3"),
        rms("lqr_bryson", "e3")
    );
    assert!(get("preview_bryson", "h") < get("lqr_bryson", "h"));
    let text = stdout(&hmas(&["compare", "--config", cfg.to_str().unwrap()]));
    assert!(text.contains("LQR+preview without GA"), "{text}");
}

#[test]
fn a_preview_run_labels_its_values_and_exports_its_kernel() {
    let dir = temp_dir("preview-run");
    let o = small_run(Some(&example()), &dir, 12, 3);
    assert!(finished(&o), "{}", stderr(&o));
    let best: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("best.json")).unwrap()).unwrap();
    assert_eq!(best["preview"]["mode"], "wheelbase");
    let report = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(
        report.contains("LQR (GA)+preview"),
        "report.md lacks the preview column"
    );
    let out = dir.join("design.json");
    let o = hmas(&[
        "export",
        dir.to_str().unwrap(),
        "--format",
        "json",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let d: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let p = &d["preview"];
    let tau = p["tau_s"].as_f64().unwrap();
    let dt = p["dt"].as_f64().unwrap();
    // The rear kernel spans the wheelbase delay: floor(τ/dt) + 2 taps.
    assert_eq!(
        p["rear"].as_array().unwrap().len(),
        (tau / dt).floor() as usize + 2
    );
    assert!(p["rear"][0][0][0].as_f64().unwrap().is_finite());
    let m = dir.join("design.m");
    let o = hmas(&[
        "export",
        dir.to_str().unwrap(),
        "--format",
        "m",
        "--out",
        m.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(std::fs::read_to_string(&m)
        .unwrap()
        .contains("preview_rear = ["));
    // The sampled controller carries the delay line: the .m names the road inputs and the
    // ring's taps, and the C reads the road ahead in its step.
    let m = dir.join("controller.m");
    let o = hmas(&[
        "export",
        dir.to_str().unwrap(),
        "--controller",
        "--sample-rate",
        "5000",
        "--format",
        "m",
        "--out",
        m.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(&m).unwrap();
    for must in [
        "preview_inputs = {'road_ahead_1', 'road_ahead_2'};",
        "preview_ring_length = ",
        "preview_taps = [",
        "Gammau = [",
        "those of the feedback alone",
    ] {
        assert!(text.contains(must), "controller.m lacks `{must}`");
    }
    let o = hmas(&[
        "export",
        dir.to_str().unwrap(),
        "--controller",
        "--sample-rate",
        "5000",
        "--format",
        "c",
        "--out",
        dir.join("c").to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let c = std::fs::read_to_string(dir.join("c/hmas_controller.h")).unwrap();
    assert!(c.contains("const double r[HMAS_CONTROLLER_N_R]"), "{c}");
    // The continuous controller has no tick for the delay line: refused, not K alone.
    let o = hmas(&[
        "export",
        dir.to_str().unwrap(),
        "--controller",
        "--out",
        dir.join("continuous.json").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--sample-rate"), "{}", stderr(&o));
    assert!(!dir.join("continuous.json").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_schedule_with_preview_is_refused() {
    let dir = temp_dir("preview-schedule");
    let cfg = example();
    let o = hmas(&[
        "schedule",
        "--config",
        cfg.to_str().unwrap(),
        "--speeds",
        "40,80",
        "--out",
        dir.to_str().unwrap(),
        "--workers",
        "0",
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("control.preview"), "{}", stderr(&o));
    let _ = std::fs::remove_dir_all(&dir);
}

/// An LQG design with wheelbase preview: the GA scores it with the feedforward from the
/// filter's road estimate, the comparison shows it beside the ideal preview of the same design
/// and LQG without preview (the price of estimation), and its exports say that the
/// feedforward runs on the estimate.
#[test]
fn an_lqg_preview_run_shows_the_price_of_estimation() {
    let dir = temp_dir("lqg-preview-run");
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("lqg-preview.toml");
    std::fs::write(
        &cfg,
        "[control]\ncontroller = \"lqg\"\npreview = \"wheelbase\"\n",
    )
    .unwrap();
    let run = dir.join("run");
    let o = small_run(Some(&cfg), &run, 12, 3);
    assert!(finished(&o), "{}", stderr(&o));
    let best: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("best.json")).unwrap()).unwrap();
    assert_eq!(best["preview"]["mode"], "wheelbase");
    assert!(
        best["preview"]["road"]
            .as_str()
            .unwrap_or("")
            .contains("estimate"),
        "{}",
        best["preview"]
    );
    let report = std::fs::read_to_string(run.join("report.md")).unwrap();
    assert!(report.contains("the price of estimation"), "{report}");
    let o = hmas(&["compare", "--config", cfg.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    let h = |c: &str| v[0]["controllers"][c]["h"].as_f64().unwrap_or(f64::NAN);
    let (none, est, ideal) = (
        h("lqg_bryson"),
        h("lqg_preview_bryson"),
        h("lqg_ideal_preview_bryson"),
    );
    assert!(
        ideal < est && est < none,
        "H: ideal {ideal}, estimated {est}, none {none}"
    );
    // The design's export says that its kernel runs on the estimate; the sampled controller
    // reads no road input and runs its delay line on its own road states.
    let o = hmas(&["export", run.to_str().unwrap(), "--format", "json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let d: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert!(
        d["preview"]["road_source"]
            .as_str()
            .unwrap_or("")
            .starts_with("estimated"),
        "{}",
        d["preview"]
    );
    assert!(d["control_law"].as_str().unwrap().contains("x_hat"));
    let o = hmas(&[
        "export",
        run.to_str().unwrap(),
        "--controller",
        "--sample-rate",
        "5000",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let c: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(c["preview"]["inputs"], serde_json::json!([]));
    assert!(
        c["preview"]["law"]
            .as_str()
            .unwrap()
            .contains("x_{k+1}[road_states[0]]"),
        "{}",
        c["preview"]["law"]
    );
    let _ = std::fs::remove_dir_all(&dir);
}
