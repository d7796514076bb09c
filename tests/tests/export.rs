//! The exports reproduce the design elsewhere: from each of the json, m and npz files of
//! `hmas gain`, SciPy's `solve_continuous_are` (tests/fixtures/export_rebuild.json, made by
//! gen_export_fixture.py) returned the exported K, and the current exports still carry the arrays
//! SciPy was given.

use hmas_tests::{finished, hmas, stderr, stdout, temp_dir};
use serde_json::Value;
use std::collections::HashMap;
use std::path::Path;

type Matrix = Vec<Vec<f64>>;

fn matrix(v: &Value) -> Matrix {
    v.as_array()
        .expect("matrix")
        .iter()
        .map(|r| {
            r.as_array()
                .expect("row")
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect()
        })
        .collect()
}

/// ‖a − b‖_F / ‖b‖_F, with a shape check.
fn rel_diff(a: &Matrix, b: &Matrix) -> f64 {
    assert_eq!(a.len(), b.len(), "rows");
    let (mut num, mut den) = (0.0, 0.0);
    for (ra, rb) in a.iter().zip(b) {
        assert_eq!(ra.len(), rb.len(), "columns");
        for (x, y) in ra.iter().zip(rb) {
            num += (x - y) * (x - y);
            den += y * y;
        }
    }
    (num / den).sqrt()
}

fn read_json(p: &Path) -> HashMap<String, Matrix> {
    let d: Value = serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap();
    HashMap::from([
        ("A".into(), matrix(&d["plant"]["a"])),
        ("B_u".into(), matrix(&d["plant"]["b_u"])),
        ("Q_c".into(), matrix(&d["lqr"]["q_c"])),
        ("R_c".into(), matrix(&d["lqr"]["r_c"])),
        ("N_c".into(), matrix(&d["lqr"]["n_c"])),
        ("K".into(), matrix(&d["k"])),
    ])
}

/// `NAME = [ a b ; c d ; ];` blocks of the MATLAB script.
fn read_m(p: &Path) -> HashMap<String, Matrix> {
    let text = std::fs::read_to_string(p).unwrap();
    let mut out = HashMap::new();
    for (file_name, ours) in [
        ("A", "A"),
        ("B_u", "B_u"),
        ("Q_c", "Q_c"),
        ("R_c", "R_c"),
        ("N_c", "N_c"),
        ("K", "K"),
    ] {
        let start = text
            .find(&format!("\n{file_name} = ["))
            .unwrap_or_else(|| panic!("{file_name} missing from the .m file"));
        let body = &text[start + file_name.len() + 5..];
        let body = &body[..body.find("];").expect("end of matrix")];
        let m: Matrix = body
            .split(';')
            .filter(|r| !r.trim().is_empty())
            .map(|r| r.split_whitespace().map(|x| x.parse().unwrap()).collect())
            .collect();
        out.insert(ours.to_string(), m);
    }
    out
}

/// A 2-D float64 array of an .npz archive.
fn npz_matrix(zip: &mut zip::ZipArchive<std::io::Cursor<Vec<u8>>>, name: &str) -> Matrix {
    use std::io::Read;
    let mut bytes = Vec::new();
    zip.by_name(&format!("{name}.npy"))
        .unwrap_or_else(|_| panic!("{name}.npy missing from the archive"))
        .read_to_end(&mut bytes)
        .unwrap();
    assert_eq!(&bytes[..6], b"\x93NUMPY");
    let hl = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    let header = std::str::from_utf8(&bytes[10..10 + hl]).unwrap();
    assert!(header.contains("'descr': '<f8'") && header.contains("'fortran_order': False"));
    let shape = header.split("'shape': (").nth(1).unwrap();
    let dims: Vec<usize> = shape[..shape.find(')').unwrap()]
        .split(',')
        .filter(|s| !s.trim().is_empty())
        .map(|s| s.trim().parse().unwrap())
        .collect();
    let (rows, cols) = (dims[0], dims[1]);
    let data: Vec<f64> = bytes[10 + hl..]
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
        .collect();
    assert_eq!(data.len(), rows * cols);
    data.chunks(cols).map(|r| r.to_vec()).collect()
}

fn read_npz(p: &Path) -> HashMap<String, Matrix> {
    let mut zip = zip::ZipArchive::new(std::io::Cursor::new(std::fs::read(p).unwrap())).unwrap();
    ["A", "B_u", "Q_c", "R_c", "N_c", "K"]
        .into_iter()
        .map(|n| (n.to_string(), npz_matrix(&mut zip, n)))
        .collect()
}

#[test]
fn scipy_rebuilds_k_from_every_export() {
    let fixture: Value =
        serde_json::from_str(include_str!("../fixtures/export_rebuild.json")).expect("fixture");
    let dir = temp_dir("export-rebuild");
    for case in ["unit", "bryson"] {
        let c = &fixture["cases"][case];
        let wf = dir.join(format!("{case}.json"));
        std::fs::write(&wf, c["weights"].to_string()).unwrap();
        for (fmt, read) in [
            ("json", read_json as fn(&Path) -> HashMap<String, Matrix>),
            ("m", read_m),
            ("npz", read_npz),
        ] {
            let out = dir.join(format!("{case}.{fmt}"));
            let o = hmas(&[
                "gain",
                "--weights",
                wf.to_str().unwrap(),
                "--format",
                fmt,
                "--out",
                out.to_str().unwrap(),
            ]);
            assert!(o.status.success(), "{}", stderr(&o));
            let e = read(&out);
            // Q_c and R_c are exactly symmetric (python-control's lqr checks).
            for key in ["Q_c", "R_c"] {
                let m = &e[key];
                for (i, row) in m.iter().enumerate() {
                    for (j, x) in row.iter().enumerate() {
                        assert_eq!(x.to_bits(), m[j][i].to_bits(), "{case} {fmt} {key}");
                    }
                }
            }
            // The data SciPy solved is the data exported now.
            for key in ["A", "B_u", "Q_c", "R_c", "N_c"] {
                let d = rel_diff(&e[key], &matrix(&c[key]));
                assert!(d < 1e-13, "{case} {fmt}: {key} differs by {d:e}");
            }
            // SciPy's K for that data is the exported K (the CARE is conditioned to ~1e-12 here).
            let d = rel_diff(&e["K"], &matrix(&c["k_scipy"][fmt]));
            assert!(d < 1e-9, "{case} {fmt}: K differs from SciPy's by {d:e}");
        }
        // The npz archive carries the same loop-at-a-time margins as the json export.
        let json: Value = serde_json::from_str(
            &std::fs::read_to_string(dir.join(format!("{case}.json"))).unwrap(),
        )
        .unwrap();
        let bytes = std::fs::read(dir.join(format!("{case}.npz"))).unwrap();
        let mut zip = zip::ZipArchive::new(std::io::Cursor::new(bytes)).unwrap();
        let loops = npz_matrix(&mut zip, "margin_loops");
        assert_eq!(loops.len(), 4);
        for (i, row) in loops.iter().enumerate() {
            let want = json["margins"]["input"]["loops"][i]["alpha"]
                .as_f64()
                .unwrap();
            assert_eq!(row[0], want, "{case}: loop {i}");
            assert_eq!(
                row[3],
                json["margins"]["input"]["loops"][i]["f_hz"]
                    .as_f64()
                    .unwrap()
            );
        }
    }
}

/// The binary formats refuse stdout and say how to write them.
#[test]
fn binary_exports_need_a_file() {
    let dir = temp_dir("export-binary");
    let wf = dir.join("w.json");
    std::fs::write(&wf, r#"{"q": [1,1,1,1,1,1,1,1,1,1,1], "r": [1,1,1,1]}"#).unwrap();
    let o = hmas(&["gain", "--weights", wf.to_str().unwrap(), "--format", "npz"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("give --out FILE.npz"), "{}", stderr(&o));
}

/// An LQG run (`examples/lqg.toml`, a small GA): the same best with 0 and 2 workers, the report
/// shows each LQG design beside its full-state LQR and the price of the sensors, and
/// `export --controller` writes the labelled controller from the 8 sensors to the 4 forces,
/// continuous and discretised, whose C is −K on the plant's states and 0 on the road's.
#[test]
fn an_lqg_run_exports_the_controller_a_car_runs() {
    let base = temp_dir("lqg");
    let example = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/lqg.toml");
    let mut best = Vec::new();
    for workers in ["0", "2"] {
        let dir = base.join(format!("w{workers}"));
        let o = hmas(&[
            "run",
            "--config",
            example.to_str().unwrap(),
            "--out",
            dir.to_str().unwrap(),
            "--workers",
            workers,
            "--population",
            "12",
            "--generations",
            "6",
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        best.push(std::fs::read_to_string(dir.join("best.json")).unwrap());
    }
    assert_eq!(best[0], best[1], "LQG: 2 workers differ from in-process");
    let dir = base.join("w0");
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(md.contains("LQG (GA)") && md.contains("LQR (GA)"), "{md}");
    assert!(md.contains("the price of the sensors") && md.contains("LQR (GA) → LQG (GA): H "));
    let out = dir.join("controller.json");
    let o = hmas(&[
        "export",
        dir.to_str().unwrap(),
        "--controller",
        "--sample-rate",
        "5000",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let c: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(c["tuned_with"], "lqg");
    let inputs: Vec<&str> = c["inputs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert_eq!(inputs[0], "zs_acc_1");
    assert_eq!(inputs[7], "stroke_4");
    assert_eq!(c["outputs"][3], "F_u4");
    assert_eq!(c["states"].as_array().unwrap().len(), 26);
    for form in ["continuous", "discrete"] {
        let shape = |k: &str| {
            let m = matrix(&c[form][k]);
            (m.len(), m[0].len())
        };
        assert_eq!(shape("a"), (26, 26), "{form}");
        assert_eq!(shape("b"), (26, 8), "{form}");
        assert_eq!(shape("c"), (4, 26), "{form}");
        assert_eq!(shape("d"), (4, 8), "{form}");
    }
    assert_eq!(c["discrete"]["dt"].as_f64().unwrap(), 1.0 / 5000.0);
    // The sampled loop's check and the continuous margins are in the file, on the design plant.
    let sampled = &c["margins"]["sampled"][0];
    assert!(sampled["loop_spectral_radius"].as_f64().unwrap() < 1.0);
    assert_eq!(sampled["input"]["stable"], true);
    assert_eq!(sampled["input"]["loops"].as_array().unwrap().len(), 4);
    assert_eq!(sampled["output"]["loops"][7]["channel"], "stroke_4");
    let alpha = c["margins"]["continuous"][0]["input"]["multiloop"]["alpha"]
        .as_f64()
        .unwrap();
    assert!(alpha.is_finite() && alpha >= 0.0);
    assert!(c["controller_stability"]["note"]
        .as_str()
        .unwrap()
        .contains("the controller alone"));
    // 500 Hz: written with --allow-unstable whatever its loop; without it, written exactly when
    // that loop is stable, and refused with no file otherwise.
    let forced = dir.join("c500-forced.json");
    let o = hmas(&[
        "export",
        dir.to_str().unwrap(),
        "--controller",
        "--sample-rate",
        "500",
        "--allow-unstable",
        "--out",
        forced.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let f: Value = serde_json::from_str(&std::fs::read_to_string(&forced).unwrap()).unwrap();
    let radius = f["margins"]["sampled"][0]["loop_spectral_radius"]
        .as_f64()
        .unwrap();
    let plain = dir.join("c500.json");
    let o = hmas(&[
        "export",
        dir.to_str().unwrap(),
        "--controller",
        "--sample-rate",
        "500",
        "--out",
        plain.to_str().unwrap(),
    ]);
    assert_eq!(o.status.success(), radius < 1.0, "{radius}: {}", stderr(&o));
    assert_eq!(plain.exists(), radius < 1.0);
    if radius >= 1.0 {
        assert!(stderr(&o).contains("UNSTABLE") && stderr(&o).contains("--sample-rate auto"));
        assert!(f["warnings"].to_string().contains("UNSTABLE"));
    }
    // auto: a rate of the 1-2-5 series whose loop, and every faster one's, is stable.
    let auto = dir.join("c-auto.json");
    let o = hmas(&[
        "export",
        dir.to_str().unwrap(),
        "--controller",
        "--sample-rate",
        "auto",
        "--out",
        auto.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let a: Value = serde_json::from_str(&std::fs::read_to_string(&auto).unwrap()).unwrap();
    let rate = a["discrete"]["sample_rate_hz"].as_f64().unwrap();
    assert!(
        [100.0, 200.0, 500.0, 1e3, 2e3, 5e3, 1e4, 2e4].contains(&rate),
        "{rate}"
    );
    assert!(
        a["margins"]["sampled"][0]["loop_spectral_radius"]
            .as_f64()
            .unwrap()
            < 1.0
    );
    assert!(!a["sample_rate_search"].as_array().unwrap().is_empty());
    let k = matrix(&c["k"]);
    let ck = matrix(&c["continuous"]["c"]);
    for i in 0..4 {
        for j in 0..26 {
            let want = if j < 22 { -k[i][j] } else { 0.0 };
            assert_eq!(ck[i][j], want, "C[{i}][{j}]");
        }
    }
    // The exported K is the run's best gain.
    let b: Value = serde_json::from_str(&best[0]).unwrap();
    assert!(rel_diff(&k, &matrix(&b["k"])) < 1e-12);
    // Formats without labels are refused, and so is a sample rate without --controller.
    let o = hmas(&[
        "export",
        dir.to_str().unwrap(),
        "--controller",
        "--format",
        "csv",
    ]);
    assert!(!o.status.success() && stderr(&o).contains("json or m"));
    let o = hmas(&["export", dir.to_str().unwrap(), "--sample-rate", "100"]);
    assert!(!o.status.success() && stderr(&o).contains("--controller"));
    let o = hmas(&[
        "export",
        dir.to_str().unwrap(),
        "--controller",
        "--format",
        "m",
    ]);
    assert!(o.status.success());
    let m = String::from_utf8_lossy(&o.stdout);
    assert!(m.contains("Ak = [") && m.contains("L = [") && m.contains("inputs = {'zs_acc_1'"));
}

/// `compare --json` carries every design's margins in the layout of docs/model.md §14: the
/// Bryson LQR's multiloop α (0.512 by an independent computation, tests/fixtures), its four
/// loops, and the LQG column's margins at the sensors, one named loop per sensor.
#[test]
fn compare_reports_the_margins_of_every_design() {
    let o = hmas(&["compare", "--scenario", "random", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    let m = &v["controllers"]["lqr_bryson"]["margins"];
    let alpha = m["input"]["multiloop"]["alpha"].as_f64().unwrap();
    assert!((alpha / 0.512456 - 1.0).abs() < 0.01, "{alpha}");
    let gm = m["input"]["multiloop"]["gm_db"].as_f64().unwrap();
    assert!((gm - 20.0 * ((2.0 + alpha) / (2.0 - alpha)).log10()).abs() < 1e-9);
    assert_eq!(m["input"]["loops"].as_array().unwrap().len(), 4);
    assert_eq!(m["meets_vehicle_requirement"], false);
    assert!(m.get("output").is_none());
    let q = &v["controllers"]["lqg_bryson"]["margins"];
    assert_eq!(q["output"]["loops"].as_array().unwrap().len(), 8);
    assert_eq!(q["output"]["loops"][0]["channel"], "zs_acc_1");
    // The passive suspension (K = 0) has the largest margin there is.
    let p = v["controllers"]["passive"]["margins"]["input"]["multiloop"]["alpha"]
        .as_f64()
        .unwrap();
    assert!((p - 2.0).abs() < 1e-9, "{p}");
    let text = stdout(&hmas(&["compare", "--scenario", "random"]));
    assert!(
        text.contains("Stability margins")
            && text.contains("LQR without GA: multiloop disk margin")
    );
}

/// `examples/lqg.toml` is a controller a car can run: its GA design keeps a multiloop disk
/// margin α ≥ 2/3 with 0, 100, 200 and 350 kg on board, in the continuous loop and sampled at
/// 5 kHz (the export's own check), and the exported discrete controller, closed here with the
/// plant held by a zero-order hold at each payload (independently of the export's check), is
/// stable with the spectral radius the export states.
#[test]
fn the_lqg_example_holds_its_margin_on_every_payload_continuous_and_sampled() {
    use faer::Mat;
    use hmas_model::margins::{spectral_radius, zoh, VEHICLE_ALPHA};
    let dir = temp_dir("lqg-example");
    let example = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/lqg.toml");
    let o = hmas(&[
        "run",
        "--config",
        example.to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = dir.join("controller.json");
    let rate = 5000.0;
    let o = hmas(&[
        "export",
        dir.to_str().unwrap(),
        "--controller",
        "--sample-rate",
        "5000",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let c: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let payloads = [0.0, 100.0, 200.0, 350.0];
    for form in ["continuous", "sampled"] {
        let list = c["margins"][form].as_array().unwrap();
        let got: Vec<f64> = list
            .iter()
            .map(|m| m["payload"].as_f64().unwrap())
            .collect();
        assert_eq!(got, payloads, "{form}");
        for m in list {
            let a = m["input"]["multiloop"]["alpha"].as_f64().unwrap();
            assert!(
                a >= VEHICLE_ALPHA,
                "{form}, payload {}: α {a}",
                m["payload"]
            );
        }
    }
    assert_eq!(c["controller_stability"]["unstable_alone"], false);
    // The discrete controller as exported, closed with the ZOH plant of each payload.
    let mat = |v: &Value| {
        let m = matrix(v);
        Mat::from_fn(m.len(), m[0].len(), |i, j| m[i][j])
    };
    let (a_d, b_d, c_d) = (
        mat(&c["discrete"]["a"]),
        mat(&c["discrete"]["b"]),
        mat(&c["discrete"]["c"]),
    );
    let cfg = hmas_coordinator::config::RunConfig::load_or_default(Some(&example))
        .unwrap()
        .model;
    let ev = hmas_model::evaluator::Evaluator::from_config(&cfg).unwrap();
    let filter = ev.filter.clone().unwrap();
    for (i, p) in payloads.iter().enumerate() {
        let plant = hmas_model::model::Plant::from_config(&cfg.with_payload(*p)).unwrap();
        let (c_m, d_m) = filter.sensed(&plant);
        let (phi, gamma) = zoh(&plant.a, &plant.b_u, 1.0 / rate);
        let (n, nk) = (phi.nrows(), a_d.nrows());
        let gc = &gamma * &c_d;
        let bc = &b_d * &c_m;
        let ak = &a_d + &b_d * &d_m * &c_d;
        let closed = Mat::from_fn(n + nk, n + nk, |r, s| match (r < n, s < n) {
            (true, true) => phi[(r, s)],
            (true, false) => gc[(r, s - n)],
            (false, true) => bc[(r - n, s)],
            (false, false) => ak[(r - n, s - n)],
        });
        let rho = spectral_radius(&closed);
        assert!(rho < 1.0, "payload {p}: spectral radius {rho}");
        let stated = c["margins"]["sampled"][i]["loop_spectral_radius"]
            .as_f64()
            .unwrap();
        assert!(
            (rho - stated).abs() < 1e-9,
            "payload {p}: {rho} vs {stated}"
        );
    }
}

/// `[sensing] tune` makes the filter's knobs design variables (`examples/lqg-tuned.toml`, a
/// small GA): the same best with 0 and 2 workers; best.json gives the tuned values inside
/// their boxes; `hmas evaluate` of the best weights with those values reproduces best.json bit
/// for bit (and without them gives another result: the knobs matter); the controller export
/// and `hmas compare --weights best.json` build the filter from them.
#[test]
fn tuned_filter_knobs_are_part_of_the_design() {
    let base = temp_dir("tuned");
    let example = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/lqg-tuned.toml");
    let cfg = example.to_str().unwrap();
    let mut best = Vec::new();
    for workers in ["0", "2"] {
        let dir = base.join(format!("w{workers}"));
        let o = hmas(&[
            "run",
            "--config",
            cfg,
            "--out",
            dir.to_str().unwrap(),
            "--workers",
            workers,
            "--population",
            "10",
            "--generations",
            "4",
        ]);
        assert!(finished(&o), "{}", stderr(&o));
        assert!(stderr(&o).contains("tuned filter ([sensing] tune): process_noise = "));
        best.push(std::fs::read_to_string(dir.join("best.json")).unwrap());
    }
    assert_eq!(
        best[0], best[1],
        "tuned LQG: 2 workers differ from in-process"
    );
    let dir = base.join("w0");
    let b: Value = serde_json::from_str(&best[0]).unwrap();
    let sp = b["filter"]["process_noise"].as_f64().unwrap();
    let su = b["filter"]["input_noise"].as_f64().unwrap();
    assert!(
        (1e-3..=1e3).contains(&sp) && (1e-1..=1e4).contains(&su),
        "{sp} {su}"
    );

    // The evaluator of the best point, through `hmas evaluate`.
    let line = |filter: Value| {
        let mut l = b["weights"].clone();
        if !filter.is_null() {
            l["filter"] = filter;
        }
        l.to_string() + "\n"
    };
    let input = base.join("points.jsonl");
    std::fs::write(&input, line(b["filter"].clone()) + &line(Value::Null)).unwrap();
    let o = hmas(&[
        "evaluate",
        "--input",
        input.to_str().unwrap(),
        "--config",
        cfg,
        "--threads",
        "1",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let rows: Vec<Value> = String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(
        rows[0]["h"].as_f64().unwrap().to_bits(),
        b["h"].as_f64().unwrap().to_bits()
    );
    assert_eq!(rows[0]["fitness"], b["fitness"]);
    assert_ne!(
        rows[1]["h"], b["h"],
        "the configured knobs give the same H as the tuned ones"
    );

    // The controller export's filter is the tuned one.
    let out = dir.join("controller.json");
    let o = hmas(&[
        "export",
        dir.to_str().unwrap(),
        "--controller",
        "--sample-rate",
        "20000",
        "--allow-unstable",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let c: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(c["filter"]["process_noise"].as_f64(), Some(sp));
    assert_eq!(c["filter"]["input_noise"].as_f64(), Some(su));
    assert_eq!(
        c["filter"]["tuned"],
        serde_json::json!(["process_noise", "input_noise"])
    );
    let m =
        String::from_utf8_lossy(&hmas(&["export", dir.to_str().unwrap(), "--format", "m"]).stdout)
            .to_string();
    assert!(
        m.contains("input_noise = ") && m.contains("tuned filter knob"),
        "{m}"
    );

    // compare with the run's best.json: the "LQG (weights)" column is the run's design.
    let o = hmas(&[
        "compare",
        "--config",
        cfg,
        "--weights",
        dir.join("best.json").to_str().unwrap(),
        "--scenario",
        "random",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    let h = v["controllers"]["lqg_weights"]["h"].as_f64().unwrap();
    assert!(
        (h / b["h"].as_f64().unwrap() - 1.0).abs() < 1e-9,
        "{h} vs {}",
        b["h"]
    );
}

/// python-control's `lqr` rebuilds K from the npz export through the lines of docs/export.md,
/// and from the MATLAB script's arrays, as they are (it refuses a weight that is not exactly
/// symmetric): both the Bryson weights and the weights of a run.
#[test]
fn python_control_rebuilds_k_from_the_npz_and_m_exports() {
    let py = hmas_tests::python("numpy, control");
    let fixture: Value =
        serde_json::from_str(include_str!("../fixtures/export_rebuild.json")).expect("fixture");
    let dir = temp_dir("export-python-control");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("peers/control_rebuild.py");
    for case in ["unit", "bryson"] {
        let wf = dir.join(format!("{case}.json"));
        std::fs::write(&wf, fixture["cases"][case]["weights"].to_string()).unwrap();
        let mut files = Vec::new();
        for fmt in ["npz", "m"] {
            let out = dir.join(format!("{case}.{fmt}"));
            let o = hmas(&[
                "gain",
                "--weights",
                wf.to_str().unwrap(),
                "--format",
                fmt,
                "--out",
                out.to_str().unwrap(),
            ]);
            assert!(o.status.success(), "{}", stderr(&o));
            files.push(out);
        }
        let o = std::process::Command::new(&py)
            .arg(&script)
            .args(&files)
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "{case}: {}{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
        let v: Value = serde_json::from_slice(&o.stdout).unwrap();
        for k in ["npz", "m"] {
            assert!(v[k].as_f64().unwrap() < 1e-6, "{case} {k}: {v}");
        }
    }
}

/// Every export of a design carries the whole sensor catalogue, named (#26 polish): the
/// air-gap sensor e_i is the eccentricity index e_i's row, and only the wheel accelerometers see
/// the road directly.
#[test]
fn design_exports_carry_the_sensor_catalogue() {
    let dir = temp_dir("export-sensors");
    let w = dir.join("w.json");
    std::fs::write(&w, r#"{"q": [1,1,1,1,1,1,1,1,1,1,1], "r": [1,1,1,1]}"#).unwrap();
    let w = w.to_str().unwrap();
    let out = dir.join("d.json");
    let o = hmas(&[
        "gain",
        "--weights",
        w,
        "--format",
        "json",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let d: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let s = &d["plant"]["sensors"];
    let names: Vec<&str> = s["names"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert_eq!(names.len(), 16);
    let c_m = matrix(&s["c_m"]);
    let d_q = matrix(&s["d_q"]);
    let c = matrix(&d["plant"]["c"]);
    for i in 0..4 {
        let e = names
            .iter()
            .position(|n| *n == format!("e_{}", i + 1))
            .unwrap();
        assert_eq!(c_m[e], c[1 + i], "e_{} is the index e{}", i + 1, i + 1);
        for (j, name) in names.iter().enumerate() {
            let sees_road = d_q[j].iter().any(|v| *v != 0.0);
            assert_eq!(sees_road, name.starts_with("zt_acc"), "{name}");
        }
    }
    for fmt in ["npz", "m"] {
        let p = dir.join(format!("d.{fmt}"));
        let o = hmas(&[
            "gain",
            "--weights",
            w,
            "--format",
            fmt,
            "--out",
            p.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        let bytes = std::fs::read(&p).unwrap();
        let text = String::from_utf8_lossy(&bytes);
        for key in ["C_m", "D_m", "D_q"] {
            assert!(text.contains(key), "{fmt} lacks {key}");
        }
    }
}
