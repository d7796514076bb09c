//! The `hmas` command line as a user meets it: compare, config, gain, care, bad input.

use hmas_tests::{bin, hmas, stderr, stdout, temp_dir};
use serde_json::Value;
use std::process::Command;

const NAMES: [&str; 11] = [
    "zs_acc",
    "e1",
    "e2",
    "e3",
    "e4",
    "fd1",
    "fd2",
    "fd3",
    "fd4",
    "roll_acc",
    "pitch_acc",
];

#[test]
fn compare_json_has_both_scenarios_and_spec_levels() {
    let o = hmas(&["compare", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: Value = serde_json::from_str(&stdout(&o)).unwrap();
    let docs = v.as_array().unwrap();
    assert_eq!(docs.len(), 2);
    let random = &docs[0];
    assert_eq!(random["scenario"], "random");
    for c in ["passive", "skyhook", "lqr_bryson"] {
        for n in NAMES {
            assert!(
                random["controllers"][c]["rms"][n]
                    .as_f64()
                    .unwrap()
                    .is_finite(),
                "{c} {n}"
            );
        }
    }
    // docs/model.md §13: passive about 1.2–1.35× the paper's random-road levels.
    let p = &random["controllers"]["passive"]["rms"];
    for (n, paper) in [
        ("zs_acc", 1.0755),
        ("e1", 1.4e-4),
        ("fd1", 947.5),
        ("roll_acc", 1.7435),
        ("pitch_acc", 0.7555),
    ] {
        let r = p[n].as_f64().unwrap() / paper;
        assert!((1.15..=1.4).contains(&r), "{n}: {r}");
    }
    // Skyhook changes z̈_s by a few percent.
    let sky = random["controllers"]["skyhook"]["improvement_pct"]["zs_acc"]
        .as_f64()
        .unwrap();
    assert!(sky.abs() < 10.0 && sky != 0.0, "{sky}");
    // Bump: roll not excited, passive near Table 4 (z̈_s 1.18, θ̈ 0.81).
    let bump = &docs[1];
    assert_eq!(bump["scenario"], "bump");
    assert_eq!(bump["evaluator"], "time");
    let bp = &bump["controllers"]["passive"]["rms"];
    assert_eq!(bp["roll_acc"].as_f64().unwrap(), 0.0);
    // The ISO 2631-1 indices are reported beside the 11, with ratios to passive; on the bump
    // roll is not excited, so its weighted RMS is 0 and has no ratio.
    for doc in docs {
        for (c, ctrl) in doc["controllers"].as_object().unwrap() {
            for n in ["zs_acc_wk", "roll_acc_we", "pitch_acc_we", "comfort_av"] {
                let v = ctrl["rms"][n].as_f64().unwrap();
                assert!(v.is_finite() && v >= 0.0, "{c} {n}");
                if c == "passive" && !ctrl["ratios"][n].is_null() {
                    assert_eq!(ctrl["ratios"][n].as_f64().unwrap(), 1.0, "{c} {n}");
                }
            }
            assert!(ctrl["ratios"]["zs_acc"].as_f64().unwrap() > 0.0);
        }
    }
    assert!(bump["controllers"]["skyhook"]["ratios"]["roll_acc_we"].is_null());
    // The actuator sheet: 4 values per metric, totals the sums; passive asks nothing; the
    // LQR's positive power is at least its net power, its stationary peak 3σ.
    for doc in docs {
        for (c, ctrl) in doc["controllers"].as_object().unwrap() {
            let four = |k: &str| -> Vec<f64> {
                let v = ctrl[k].as_array().unwrap_or_else(|| panic!("{c} {k}"));
                assert_eq!(v.len(), 4, "{c} {k}");
                v.iter().map(|x| x.as_f64().unwrap()).collect()
            };
            let (net, pos) = (four("power_net"), four("power_pos"));
            let total = |k: &str| ctrl[k].as_f64().unwrap();
            assert!((total("power_net_total") - net.iter().sum::<f64>()).abs() < 1e-9);
            assert!((total("power_pos_total") - pos.iter().sum::<f64>()).abs() < 1e-9);
            for i in 0..4 {
                assert!(pos[i] >= net[i].max(0.0) - 1e-12, "{c}");
            }
            if c == "passive" {
                assert!(four("force_rate_rms").iter().chain(&pos).all(|x| *x == 0.0));
            }
            if c == "lqr_bryson" && doc["evaluator"] == "stationary" {
                let (peak, f) = (four("force_peak"), four("force_rms"));
                assert_eq!(peak[0], 3.0 * f[0]);
                assert!(four("force_rate_rms")[0] > 0.0);
            }
        }
    }
    assert_eq!(bp["roll_acc_we"].as_f64().unwrap(), 0.0);
    // The weighted body acceleration is below the unweighted one (|W_k| ≤ 1.04, and < 0.5
    // below 1 Hz), and the overall value is at least the vertical one.
    let rp = &random["controllers"]["passive"]["rms"];
    let (wk, raw, av) = (
        rp["zs_acc_wk"].as_f64().unwrap(),
        rp["zs_acc"].as_f64().unwrap(),
        rp["comfort_av"].as_f64().unwrap(),
    );
    assert!(wk < raw && av >= wk, "{wk} {raw} {av}");
    assert!((bp["zs_acc"].as_f64().unwrap() / 1.18 - 1.0).abs() < 0.1);
    assert!((bp["pitch_acc"].as_f64().unwrap() / 0.81 - 1.0).abs() < 0.1);
}

#[test]
fn compare_with_weights_adds_a_column() {
    let dir = temp_dir("weights");
    let w = dir.join("w.json");
    std::fs::write(
        &w,
        r#"{"q": [1e6, 1e13, 1e13, 1e13, 1e13, 1, 1, 1, 1, 1e5, 1e6], "r": [1, 1, 1, 1]}"#,
    )
    .unwrap();
    let o = hmas(&[
        "compare",
        "--scenario",
        "random",
        "--json",
        "--weights",
        w.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert!(
        v["controllers"]["lqr_weights"]["rms"]["zs_acc"]
            .as_f64()
            .unwrap()
            > 0.0
    );
    let t = hmas(&[
        "compare",
        "--scenario",
        "random",
        "--weights",
        w.to_str().unwrap(),
    ]);
    assert!(stdout(&t).contains("LQR (weights)"));
}

#[test]
fn config_prints_a_complete_valid_file() {
    let o = hmas(&["config"]);
    assert!(o.status.success());
    let text = stdout(&o);
    assert!(text.contains("m_s = 710.0") && text.contains("assumed"));
    // Complete: the output-feedback keys at their defaults too, in the default text and in what
    // a partial file resolves to (which must read back as it is).
    let dir = temp_dir("config");
    let partial = dir.join("partial.toml");
    std::fs::write(&partial, "[vehicle]\nm_s = 800.0\n").unwrap();
    let o = hmas(&["config", "--config", partial.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let resolved = stdout(&o);
    for t in [&text, &resolved] {
        for key in [
            "controller = \"lqr\"",
            "[sensing]",
            "[sensing.noise]",
            "input_noise = 0.0",
            "min_disk_margin = 0.0",
            "process_noise = 0.0",
        ] {
            assert!(t.contains(key), "`{key}` missing from:\n{t}");
        }
    }
    let back = dir.join("resolved.toml");
    std::fs::write(&back, &resolved).unwrap();
    let o = hmas(&["config", "--config", back.to_str().unwrap()]);
    assert_eq!(
        stdout(&o),
        resolved,
        "the resolved file reads back to itself"
    );
    let f = dir.join("c.toml");
    std::fs::write(&f, &text).unwrap();
    let o = hmas(&[
        "compare",
        "--scenario",
        "random",
        "--config",
        f.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
}

fn bad_config(tag: &str, from: &str, to: &str) -> String {
    let text = stdout(&hmas(&["config"])).replacen(from, to, 1);
    let dir = temp_dir(tag);
    let f = dir.join("bad.toml");
    std::fs::write(&f, text).unwrap();
    let o = hmas(&["compare", "--config", f.to_str().unwrap()]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert_eq!(e.trim_end().lines().count(), 1, "one line: {e}");
    e
}

#[test]
fn bad_configs_get_one_line_naming_the_field() {
    assert!(bad_config("neg", "m_s = 710.0", "m_s = -710.0").contains("vehicle.m_s"));
    assert!(bad_config("nan", "k_t = 260000.0", "k_t = nan").contains("vehicle.k_t"));
    let e = bad_config("unknown", "m_t = 34.4", "m_t = 34.4\nmass_typo = 1.0");
    assert!(e.contains("mass_typo"), "{e}");
    assert!(bad_config("kbea", "k_bea = 5000000.0", "k_bea = 200000.0").contains("k_bea"));
}

#[test]
fn gain_exports_every_format() {
    let dir = temp_dir("gain");
    let w = dir.join("w.json");
    std::fs::write(
        &w,
        r#"{"q": [1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1], "r": [1, 1, 1, 1]}"#,
    )
    .unwrap();
    let o = hmas(&["gain", "--weights", w.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(v["k"].as_array().unwrap().len(), 4);
    assert_eq!(v["k"][0].as_array().unwrap().len(), 22);
    assert_eq!(v["states"][0], "z_s");
    assert!(v["closed_loop_poles"]
        .as_array()
        .unwrap()
        .iter()
        .all(|p| p[0].as_f64().unwrap() < 0.0));
    for (fmt, check) in [("csv", "control,z_s"), ("m", "K = [")] {
        let out = dir.join(format!("k.{fmt}"));
        let o = hmas(&[
            "gain",
            "--weights",
            w.to_str().unwrap(),
            "--format",
            fmt,
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        assert!(std::fs::read_to_string(&out).unwrap().contains(check));
    }
    let out = dir.join("k.npy");
    let o = hmas(&[
        "gain",
        "--weights",
        w.to_str().unwrap(),
        "--format",
        "npy",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    let b = std::fs::read(&out).unwrap();
    assert_eq!(&b[..6], b"\x93NUMPY");
    // K from the .npy equals K from the JSON, bit for bit.
    let hl = u16::from_le_bytes([b[8], b[9]]) as usize;
    let k00 = f64::from_le_bytes(b[10 + hl..18 + hl].try_into().unwrap());
    assert_eq!(k00, v["k"][0][0].as_f64().unwrap());
}

#[test]
fn care_cli_solves_and_rejects() {
    let dir = temp_dir("care");
    let ok = dir.join("ok.json");
    std::fs::write(
        &ok,
        r#"{"a": [[0, 1], [0, 0]], "b": [[0], [1]], "q": [[1, 0], [0, 1]], "r": [[1]]}"#,
    )
    .unwrap();
    let o = hmas(&["care", "--input", ok.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert!((v["x"][0][0].as_f64().unwrap() - 3f64.sqrt()).abs() < 1e-12);
    let text = stdout(&hmas(&["care", "--input", ok.to_str().unwrap()]));
    assert!(text.contains("relative residual") && text.contains("closed-loop poles"));

    let unstab = dir.join("unstab.json");
    std::fs::write(
        &unstab,
        r#"{"a": [[1, 0], [0, -1]], "b": [[0], [1]], "q": [[1, 0], [0, 1]], "r": [[1]]}"#,
    )
    .unwrap();
    let o = hmas(&["care", "--input", unstab.to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("not stabilisable"), "{}", stderr(&o));

    let ragged = dir.join("ragged.json");
    std::fs::write(
        &ragged,
        r#"{"a": [[1, 0], [0]], "b": [[0], [1]], "q": [[1, 0], [0, 1]], "r": [[1]]}"#,
    )
    .unwrap();
    let o = hmas(&["care", "--input", ragged.to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("ragged"), "{}", stderr(&o));

    // A shape error is the input's fault, not a property of the equation.
    let shape = dir.join("shape.json");
    std::fs::write(
        &shape,
        r#"{"a": [[0, 1], [0, 0]], "b": [[0], [1], [2]], "q": [[1, 0], [0, 1]], "r": [[1]]}"#,
    )
    .unwrap();
    let o = hmas(&["care", "--input", shape.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("dimension mismatch: B must be 2×m")
            && !stderr(&o).contains("no stabilising solution"),
        "{}",
        stderr(&o)
    );

    let garbage = dir.join("garbage.json");
    std::fs::write(&garbage, "{not json").unwrap();
    let o = hmas(&["care", "--input", garbage.to_str().unwrap()]);
    assert!(!o.status.success() && stderr(&o).contains("not valid JSON"));
}

#[test]
fn plot_writes_every_figure_as_svg_and_png() {
    let dir = temp_dir("plot");
    let o = hmas(&["plot", "--scenario", "bump", "--out", dir.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let pngs: Vec<String> = stdout(&o).lines().map(String::from).collect();
    // z̈_s, e_1, F_d1, θ̈ (no roll on the bump) × (time history, PSD).
    assert_eq!(pngs.len(), 8, "{pngs:?}");
    for p in &pngs {
        let b = std::fs::read(p).unwrap();
        assert_eq!(&b[..8], b"\x89PNG\r\n\x1a\n", "{p}");
        let svg = std::fs::read_to_string(p.replace(".png", ".svg")).unwrap();
        assert!(
            svg.starts_with("<svg") && svg.contains("Passive") && svg.contains("LQR without GA")
        );
    }
    assert!(!pngs.iter().any(|p| p.contains("roll")));
}

/// Every option and argument of every subcommand has a help line (its own line, or the
/// indented lines under it), and the weight options name the order of the 11 output weights.
#[test]
fn every_option_of_every_command_has_help() {
    let top = stdout(&hmas(&["--help"]));
    let subs: Vec<String> = top
        .lines()
        .skip_while(|l| !l.starts_with("Commands:"))
        .skip(1)
        .take_while(|l| l.starts_with("  "))
        .filter_map(|l| l.split_whitespace().next().map(str::to_owned))
        .filter(|c| c != "help")
        .collect();
    assert!(subs.len() >= 10, "{subs:?}");
    let mut missing = Vec::new();
    for sub in &subs {
        let help = stdout(&hmas(&[sub, "--help"]));
        let lines: Vec<&str> = help.lines().collect();
        let mut section = "";
        for (i, l) in lines.iter().enumerate() {
            if !l.starts_with(' ') && l.ends_with(':') {
                section = l;
                continue;
            }
            if !(section == "Options:" || section == "Arguments:") {
                continue;
            }
            let t = l.trim_start();
            if !(t.starts_with('-') || t.starts_with('<') || t.starts_with('['))
                || l.len() - t.len() > 4
            {
                continue;
            }
            // "  --flag <V>  description" or the description on the next, deeper-indented line.
            let same_line = t.split("  ").skip(1).any(|d| !d.trim().is_empty());
            let next_line = lines
                .get(i + 1)
                .is_some_and(|n| n.len() - n.trim_start().len() > 6 && !n.trim().is_empty());
            if !same_line && !next_line {
                missing.push(format!("{sub}: {}", t.trim()));
            }
        }
        if ["compare", "gain", "plot"].contains(&sub.as_str()) {
            assert!(
                help.contains("zs_acc e1 e2 e3 e4 fd1 fd2 fd3 fd4 roll_acc pitch_acc"),
                "{sub} --help does not give the order of the weights"
            );
        }
    }
    assert!(missing.is_empty(), "options without help: {missing:#?}");
}

/// Unit slips are refused before any work, naming the field, value, unit and range; the user
/// can insist.
#[test]
fn implausible_values_are_refused_before_any_work() {
    let dir = temp_dir("implausible");
    for (text, field, range) in [
        ("[vehicle]\nl_f = 1200.0\n", "vehicle.l_f", "0.3–3 m"),
        ("[vehicle]\nm_s = 1.5\n", "vehicle.m_s", "100–5000 kg"),
        (
            "[vehicle]\nk_t = 300.0\n",
            "vehicle.k_t",
            "50000–1000000 N/m",
        ),
    ] {
        let f = dir.join("bad.toml");
        std::fs::write(&f, text).unwrap();
        let run_dir = dir.join("run");
        let o = hmas(&[
            "run",
            "--config",
            f.to_str().unwrap(),
            "--out",
            run_dir.to_str().unwrap(),
        ]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{err}");
        assert!(
            err.contains(field) && err.contains(range) && err.contains("--allow-implausible"),
            "{err}"
        );
        assert!(!run_dir.exists(), "nothing was started");
        let o = hmas(&[
            "compare",
            "--config",
            f.to_str().unwrap(),
            "--scenario",
            "random",
        ]);
        assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    }
    let f = dir.join("bad.toml");
    std::fs::write(&f, "[vehicle]\nm_s = 1.5\n").unwrap();
    let o = hmas(&[
        "compare",
        "--allow-implausible",
        "--config",
        f.to_str().unwrap(),
        "--scenario",
        "random",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("warning") && stderr(&o).contains("vehicle.m_s"));
}

/// A partial configuration (six SUV values) runs from compare to export, and `hmas config
/// --config` prints the complete file it resolves to.
#[test]
fn a_partial_config_runs_and_resolves() {
    let dir = temp_dir("partial");
    let f = dir.join("suv.toml");
    std::fs::write(
        &f,
        "[vehicle]\nm_s = 1500.0\ni_x = 600.0\ni_y = 2400.0\nl_f = 1.2\nl_r = 1.5\nk_t = 300000.0\n",
    )
    .unwrap();
    let o = hmas(&["config", "--config", f.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let full = stdout(&o);
    assert!(full.contains("m_s = 1500.0") && full.contains("m_t = 34.4") && full.contains("[ga]"));
    let o = hmas(&[
        "compare",
        "--config",
        f.to_str().unwrap(),
        "--json",
        "--scenario",
        "random",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let run = dir.join("run");
    let o = hmas(&[
        "run",
        "--config",
        f.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
        "--population",
        "12",
        "--generations",
        "3",
        "--workers",
        "0",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    // The run directory (its best.json) is a weights file.
    let o = hmas(&[
        "gain",
        "--weights",
        run.to_str().unwrap(),
        "--config",
        f.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("\"k\""));
}

/// Secrets never come from the command line or the URL: the URL form is refused naming the
/// supported ways (without echoing the password), and --nats-password is not an option.
#[test]
fn nats_secrets_only_from_the_environment_or_files() {
    let o = hmas(&[
        "run",
        "--workers",
        "0",
        "--nats",
        "nats://worker:hunter2@127.0.0.1:4222",
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("credentials in the NATS URL") && err.contains("HMAS_NATS_PASSWORD"),
        "{err}"
    );
    assert!(!err.contains("hunter2"), "the password was echoed: {err}");
    let o = hmas(&[
        "worker",
        "--nats",
        "nats://127.0.0.1:1",
        "--nats-password",
        "x",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--nats-password"), "{}", stderr(&o));
}

/// The fitness does not depend on which variants of exp, log, pow, sin/cos and atan the C
/// library picks for this CPU: with its FMA, AVX2 and AVX-512 variants switched off
/// (GLIBC_TUNABLES), `hmas evaluate` prints the same bytes for 40 weight sets spanning the GA's
/// box. (On a CPU without those features both runs take the same generic variants.)
#[test]
fn fitness_is_the_same_with_the_libms_cpu_variants_off() {
    let dir = temp_dir("libm-variants");
    let input = dir.join("weights.jsonl");
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut text = String::new();
    for _ in 0..40 {
        let mut w = [0.0; 15];
        for x in &mut w {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            *x = 10f64.powf(-2.0 + 8.0 * (state >> 11) as f64 / (1u64 << 53) as f64);
        }
        text.push_str(&format!(
            "{{\"q\": {:?}, \"r\": {:?}}}\n",
            &w[..11],
            &w[11..]
        ));
    }
    std::fs::write(&input, text).unwrap();
    let run = |tunables: Option<&str>| {
        let mut c = Command::new(bin("hmas"));
        c.args([
            "evaluate",
            "--input",
            input.to_str().unwrap(),
            "--threads",
            "1",
        ]);
        if let Some(t) = tunables {
            c.env("GLIBC_TUNABLES", t);
        }
        let o = c.output().unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        o.stdout
    };
    let native = run(None);
    assert_eq!(String::from_utf8_lossy(&native).lines().count(), 40);
    let generic = run(Some("glibc.cpu.hwcaps=-FMA,-FMA4,-AVX2,-AVX512F"));
    assert!(
        native == generic,
        "the fitness depends on the C library's CPU variants"
    );
}

/// An actuator bandwidth: K is 4×26 in every export, the lag states labelled `Fu1..Fu4`, and the
/// exported plant is the 26-state one whose LQR gives that K.
#[test]
fn a_bandwidth_labels_26_states_in_every_export() {
    let dir = temp_dir("bandwidth");
    let cfg = dir.join("bw.toml");
    std::fs::write(&cfg, "[actuator]\nbandwidth_hz = 5.0\n").unwrap();
    let w = dir.join("w.json");
    std::fs::write(
        &w,
        r#"{"q": [1e4, 1e10, 1e10, 1e10, 1e10, 1, 1, 1, 1, 1e3, 1e3], "r": [1, 1, 1, 1]}"#,
    )
    .unwrap();
    let (w, cfg) = (w.to_str().unwrap(), cfg.to_str().unwrap());
    let o = hmas(&["gain", "--weights", w, "--config", cfg]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(v["k"][0].as_array().unwrap().len(), 26);
    let states: Vec<&str> = v["states"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_str().unwrap())
        .collect();
    assert_eq!(states.len(), 26);
    assert_eq!(&states[22..], &["Fu1", "Fu2", "Fu3", "Fu4"]);
    assert_eq!(v["plant"]["a"].as_array().unwrap().len(), 26);
    assert_eq!(v["plant"]["states"], v["states"]);
    for (fmt, check) in [("csv", ",Fu4\n"), ("m", "'Fu1', 'Fu2', 'Fu3', 'Fu4'")] {
        let o = hmas(&["gain", "--weights", w, "--config", cfg, "--format", fmt]);
        assert!(o.status.success(), "{}", stderr(&o));
        assert!(stdout(&o).contains(check), "{fmt}: {}", stdout(&o));
    }
    // Without the bandwidth the same weights give the 22-state gain.
    let o = hmas(&["gain", "--weights", w]);
    let v: Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(v["k"][0].as_array().unwrap().len(), 22);
}

/// Saturation in the time domain: the comparison gives the RMS with and without the limit, the
/// peaks stay within it, and a design that never reaches it is unchanged.
#[test]
fn compare_shows_saturation_with_and_without_the_limit() {
    let dir = temp_dir("saturate");
    let cfg = dir.join("sat.toml");
    std::fs::write(
        &cfg,
        "[scenario.random]\nduration = 5.0\n[actuator]\nsaturate = true\nf_sat = 400.0\n",
    )
    .unwrap();
    let o = hmas(&[
        "compare",
        "--config",
        cfg.to_str().unwrap(),
        "--scenario",
        "random",
        "--evaluator",
        "time",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: Value = serde_json::from_str(&stdout(&o)).unwrap();
    let v = if v.is_array() { v[0].clone() } else { v };
    let c = &v["controllers"];
    let b = &c["lqr_bryson"];
    let peaks: Vec<f64> = b["force_peak"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    assert!(
        peaks.iter().all(|p| *p <= 400.0 * (1.0 + 1e-12)),
        "{peaks:?}"
    );
    let sat = b["rms"]["zs_acc"].as_f64().unwrap();
    let lin = b["rms_unsaturated"]["zs_acc"].as_f64().unwrap();
    assert!(
        sat != lin,
        "Bryson asks ~1.2 kN RMS: the 400 N limit changes it"
    );
    // The passive suspension applies no force: saturated or not, the same run.
    let p = &c["passive"];
    assert_eq!(p["rms"]["zs_acc"], p["rms_unsaturated"]["zs_acc"]);
    let o = hmas(&[
        "compare",
        "--config",
        cfg.to_str().unwrap(),
        "--scenario",
        "random",
        "--evaluator",
        "time",
    ]);
    assert!(stdout(&o).contains("zs_acc linear"), "{}", stdout(&o));
}

/// With `[[conditions]]`, `compare --json` gives each controller's H over the conditions, its
/// feasibility, and one entry per condition; the controller-level H is their weighted mean.
#[test]
fn compare_json_over_operating_conditions() {
    let dir = temp_dir("conditions");
    let cfg = dir.join("c.toml");
    std::fs::write(
        &cfg,
        "[[conditions]]\nv_kmh = 30.0\nclass = \"C\"\n[[conditions]]\nv_kmh = 120.0\nclass = \"D\"\n\
         payload = 350.0\nweight = 3.0\n",
    )
    .unwrap();
    let o = hmas(&[
        "compare",
        "--config",
        cfg.to_str().unwrap(),
        "--scenario",
        "random",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: Value = serde_json::from_str(&stdout(&o)).unwrap();
    for (name, c) in v["controllers"].as_object().unwrap() {
        let conds = c["conditions"].as_array().unwrap();
        assert_eq!(conds.len(), 2, "{name}");
        assert_eq!(conds[1]["v_kmh"], 120.0);
        assert_eq!(conds[1]["payload"], 350.0);
        assert_eq!(conds[1]["g_d_n0"], 1024e-6);
        for k in ["rms", "ratios", "force_rms", "h"] {
            assert!(!conds[0][k].is_null(), "{name} {k}");
        }
        let h: Vec<f64> = conds.iter().map(|c| c["h"].as_f64().unwrap()).collect();
        let mean = (h[0] + 3.0 * h[1]) / 4.0;
        assert!(
            (c["h"].as_f64().unwrap() - mean).abs() < 1e-12 * mean,
            "{name}"
        );
        if name == "passive" {
            assert!(h.iter().all(|x| (x - 11.0).abs() < 1e-12), "{h:?}");
            assert_eq!(c["feasible"], true);
        }
        assert!(c["ratios"]["comfort_av"].is_number(), "{name}");
    }
    // The text report: one table per condition and the summary of H.
    let o = hmas(&[
        "compare",
        "--config",
        cfg.to_str().unwrap(),
        "--scenario",
        "random",
    ]);
    let t = stdout(&o);
    assert!(
        t.contains("condition 1: 30 km/h") && t.contains("condition 2: 120 km/h"),
        "{t}"
    );
    assert!(
        t.contains("H in each condition") && t.contains("aggregate H"),
        "{t}"
    );
    // hmas evaluate takes the same config: its H is the controller-level H of the weights.
    let w = dir.join("w.jsonl");
    std::fs::write(
        &w,
        "{\"q\": [1e4, 1e10, 1e10, 1e10, 1e10, 1, 1, 1, 1, 1e3, 1e3], \"r\": [1, 1, 1, 1]}\n",
    )
    .unwrap();
    let o = hmas(&[
        "evaluate",
        "--config",
        cfg.to_str().unwrap(),
        "--input",
        w.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let e: Value = serde_json::from_str(stdout(&o).lines().next().unwrap()).unwrap();
    let o = hmas(&[
        "compare",
        "--config",
        cfg.to_str().unwrap(),
        "--scenario",
        "random",
        "--json",
        "--weights",
        w.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(e["h"], v["controllers"]["lqr_weights"]["h"]);
}

/// `hmas schedule`: one run per breakpoint and a robust run, each a run directory; the schedule
/// with its checks in schedule.json (at a breakpoint the schedule is that breakpoint's gain),
/// the .m and .npy exports; the same command again reuses the finished runs and writes the same
/// bytes.
#[test]
fn a_gain_schedule_with_its_checks_and_exports() {
    let dir = temp_dir("schedule");
    let cfg = dir.join("pay.toml");
    std::fs::write(
        &cfg,
        "[[conditions]]\nv_kmh = 60.0\nclass = \"C\"\n[[conditions]]\nv_kmh = 60.0\nclass = \"C\"\npayload = 350.0\n",
    )
    .unwrap();
    let out = dir.join("s");
    let args = [
        "schedule",
        "--speeds",
        "30,90",
        "--config",
        cfg.to_str().unwrap(),
        "--population",
        "8",
        "--generations",
        "3",
        "--workers",
        "0",
        "--out",
        out.to_str().unwrap(),
    ];
    let o = hmas(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    for sub in ["v30", "v90", "robust"] {
        assert!(out.join(sub).join("best.json").exists(), "{sub}");
    }
    let text = std::fs::read_to_string(out.join("schedule.json")).unwrap();
    let v: Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["speeds"], serde_json::json!([30.0, 90.0]));
    assert_eq!(v["k"].as_array().unwrap().len(), 2);
    assert_eq!(v["k"][0].as_array().unwrap().len(), 4);
    assert_eq!(v["k"][0][0].as_array().unwrap().len(), 22);
    let checks = v["checks"].as_array().unwrap();
    assert_eq!(checks.len(), 3 * 2, "30, 60, 90 km/h × two payloads");
    for c in checks {
        for k in [
            "v_kmh",
            "payload",
            "stable",
            "h_schedule",
            "h_robust",
            "h_lower",
            "h_upper",
        ] {
            assert!(c.get(k).is_some(), "{k}");
        }
        if c["v_kmh"] != 60.0 {
            assert_eq!(c["h_schedule"], c["h_lower"]);
            assert_eq!(c["h_schedule"], c["h_upper"]);
        }
    }
    // The breakpoint's gain is the LQR of its run's best weights.
    let o = hmas(&[
        "gain",
        "--weights",
        out.join("v30").to_str().unwrap(),
        "--config",
        cfg.to_str().unwrap(),
    ]);
    let g: Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(g["k"], v["k"][0]);
    let m = std::fs::read_to_string(out.join("schedule.m")).unwrap();
    assert!(
        m.contains("speeds = [30 90]") && m.contains("K(:,:,2) = ["),
        "{m}"
    );
    let npy = std::fs::read(out.join("schedule-k.npy")).unwrap();
    assert!(String::from_utf8_lossy(&npy[..128]).contains("'shape': (2, 4, 22)"));
    let o = hmas(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("reusing the finished run"),
        "{}",
        stderr(&o)
    );
    assert_eq!(
        std::fs::read_to_string(out.join("schedule.json")).unwrap(),
        text
    );
    // An interrupted breakpoint run is resumed by `hmas resume DIR`, to the same schedule.
    std::fs::remove_file(out.join("v90").join("report.md")).unwrap();
    std::fs::remove_file(out.join("schedule.json")).unwrap();
    let o = hmas(&["resume", out.to_str().unwrap(), "--workers", "0"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("breakpoint 90 km/h: resuming"),
        "{}",
        stderr(&o)
    );
    assert_eq!(
        std::fs::read_to_string(out.join("schedule.json")).unwrap(),
        text
    );
    // Another schedule in the same directory is refused.
    let mut other = args.to_vec();
    other[2] = "30,60";
    let e = hmas(&other);
    assert!(
        !e.status.success() && stderr(&e).contains("other speeds"),
        "{}",
        stderr(&e)
    );
    let e = hmas(&[
        "schedule",
        "--speeds",
        "90,30",
        "--out",
        dir.join("bad").to_str().unwrap(),
    ]);
    assert!(!e.status.success() && stderr(&e).contains("strictly increasing"));
}

/// `hmas compare | head`: a closed pipe ends the process quietly, without a panic.
#[test]
fn a_closed_pipe_is_not_a_panic() {
    let mut child = Command::new(bin("hmas"))
        .args(["compare", "--scenario", "random"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !err.contains("panicked") && !err.contains("Broken pipe"),
        "{err}"
    );
}

/// Weights from a run directory (or its best.json) are evaluated on the run's own config, not
/// the embedded defaults; a `--config` that differs is used with a warning naming the keys.
#[test]
fn weights_from_a_run_use_the_runs_config() {
    let base = temp_dir("own-config");
    std::fs::create_dir_all(&base).unwrap();
    let suv = base.join("suv.toml");
    std::fs::write(&suv, "[vehicle]\nm_s = 1500.0\ni_x = 600.0\ni_y = 2400.0\n").unwrap();
    let dir = base.join("run");
    let o = hmas_tests::small_run(Some(&suv), &dir, 8, 3);
    assert!(hmas_tests::finished(&o), "{}", stderr(&o));
    let k_of = |args: &[&str]| -> (Value, String) {
        let o = hmas(args);
        assert!(o.status.success(), "{}", stderr(&o));
        let v: Value = serde_json::from_slice(&o.stdout).unwrap();
        (v["k"].clone(), stderr(&o))
    };
    let (exported, _) = k_of(&["export", dir.to_str().unwrap(), "--format", "json"]);
    let d = dir.to_str().unwrap();
    let best = dir.join("best.json");
    for w in [d, best.to_str().unwrap()] {
        let (k, err) = k_of(&["gain", "--weights", w, "--format", "json"]);
        assert_eq!(k, exported, "gain --weights {w}");
        assert!(!err.contains("warning"), "{err}");
    }
    // The embedded defaults given explicitly differ from the run's SUV: used, with a warning.
    let defaults = base.join("defaults.toml");
    std::fs::write(&defaults, "").unwrap();
    let (k, err) = k_of(&[
        "gain",
        "--weights",
        d,
        "--config",
        defaults.to_str().unwrap(),
        "--format",
        "json",
    ]);
    assert_ne!(k, exported);
    assert!(
        err.contains("warning") && err.contains("vehicle.m_s") && err.contains("vehicle.i_x"),
        "{err}"
    );
}

/// A robust run says which number is which (#26 items 2, 5, 7): best.json's RMS-type values
/// are the worst condition's, labelled, with each condition's own; the summary uses the
/// tables' sign convention, labels the aggregate and names the conditions where the design is
/// worse than passive or than Skyhook.
#[test]
fn a_robust_runs_numbers_say_what_they_are() {
    let dir = temp_dir("robust-labels").join("run");
    let example = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/robust.toml");
    let o = hmas_tests::small_run(Some(&example), &dir, 10, 3);
    assert!(hmas_tests::finished(&o), "{}", stderr(&o));
    let b: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("best.json")).unwrap()).unwrap();
    let conds = b["conditions"].as_array().expect("per-condition values");
    assert_eq!(conds.len(), 8);
    assert!(b["values"]
        .as_str()
        .unwrap()
        .contains("worst condition's per index"));
    for i in 0..4 {
        let each: Vec<f64> = conds
            .iter()
            .map(|c| c["force_rms"][i].as_f64().unwrap())
            .collect();
        let worst = each.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        assert_eq!(b["force_rms"][i].as_f64().unwrap(), worst, "corner {i}");
        let from = b["worst"]["force_rms_from"][i].as_u64().unwrap() as usize;
        assert_eq!(each[from - 1], worst);
        assert!(each.iter().any(|f| *f < worst), "the conditions differ");
    }
    let zs: Vec<f64> = conds
        .iter()
        .map(|c| c["rms"]["zs_acc"].as_f64().unwrap())
        .collect();
    assert_eq!(
        b["rms"]["zs_acc"].as_f64().unwrap(),
        zs.iter().copied().fold(f64::NEG_INFINITY, f64::max)
    );
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    let err = stderr(&o);
    for text in [&md, &err] {
        assert!(text.contains("over the 8 operating conditions"), "{text}");
        assert!(text.contains("against Skyhook: H "), "{text}");
    }
    // The random road's figures are drawn at a design condition, and say which.
    let svg = std::fs::read_to_string(dir.join("plots/random_zs_acc_psd.svg")).unwrap();
    assert!(
        svg.contains("condition 1 of 8: 30 km/h, 0 kg"),
        "the figure names its condition"
    );
    // The sign convention of the tables: an improvement is positive, a loss negative.
    let better = md
        .lines()
        .find(|l| l.contains("better than passive (improvement"))
        .unwrap();
    assert!(!better.contains(" -"), "{better}");
    if let Some(worse) = md
        .lines()
        .find(|l| l.starts_with("- worse than passive: ") && !l.ends_with("none"))
    {
        assert!(!worse.contains(" +"), "{worse}");
    }
}

/// A result outside the linear model's validity is flagged (#26 item 3): a 0.3 m bump drives
/// the eccentricity past a tenth of the magnetic gap; the default scenario stays inside.
#[test]
fn results_outside_the_model_are_flagged() {
    let o = hmas(&["compare", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: Value = serde_json::from_str(&stdout(&o)).unwrap();
    for s in v.as_array().unwrap() {
        assert_eq!(s["validity"], serde_json::json!([]), "{}", s["scenario"]);
    }
    let dir = temp_dir("validity");
    let f = dir.join("big-bump.toml");
    std::fs::write(&f, "[scenario.bump]\nh_b = 0.3\n").unwrap();
    let args = [
        "compare",
        "--scenario",
        "bump",
        "--config",
        f.to_str().unwrap(),
        "--allow-implausible",
    ];
    let o = hmas(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stdout(&o).contains("OUTSIDE THE MODEL'S VALIDITY"),
        "{}",
        stdout(&o)
    );
    let mut json = args.to_vec();
    json.push("--json");
    let v: Value = serde_json::from_str(&stdout(&hmas(&json))).unwrap();
    // One scenario is one object; both are an array.
    let s = if v.is_array() { &v[0] } else { &v };
    let flags = s["validity"].as_array().unwrap();
    assert!(
        flags
            .iter()
            .any(|l| l.as_str().unwrap().starts_with("Passive: eccentricity e1")),
        "{flags:?}"
    );
}

/// `hmas evaluate` does the work of an independent SciPy evaluator of the same model
/// (tests/peers/scipy_evaluator.py: `scipy.linalg.solve_continuous_are` and a NumPy frequency
/// quadrature; the peer of issue #29's 10× target): on 20 log-uniform box draws every RMS,
/// ratio, force RMS, H and fitness within 1e-3 and the same statuses, and the check's gate
/// refuses when the tolerance is below the agreement.
#[test]
fn evaluate_agrees_with_the_scipy_peer() {
    let py = hmas_tests::python("numpy, scipy");
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("peers/scipy_evaluator.py");
    let run = |tol: &str| {
        Command::new(&py)
            .arg(&script)
            .args([
                "--check", "--sets", "20", "--seed", "29", "--tol", tol, "--hmas",
            ])
            .arg(bin("hmas"))
            .output()
            .unwrap()
    };
    let o = run("1e-3");
    assert!(o.status.success(), "{}{}", stdout(&o), stderr(&o));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["status"]["both_ok"], 20, "{v}");
    for k in ["rms", "ratios", "force_rms", "h", "fitness"] {
        let d = v["max_rel_diff"][k].as_f64().unwrap();
        assert!(d < 1e-3, "{k}: {d}");
    }
    let worst = v["per_set_max_rel_diff"]["max"].as_f64().unwrap();
    assert!(worst > 0.0, "{v}");
    // below the measured agreement the same check must fail
    let o = run(&format!("{:e}", worst / 2.0));
    assert_eq!(o.status.code(), Some(1), "{}{}", stdout(&o), stderr(&o));
}
