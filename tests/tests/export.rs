//! The exports reproduce the design elsewhere: from each of the json, m and npz files of
//! `hmas gain`, SciPy's `solve_continuous_are` (tests/fixtures/export_rebuild.json, made by
//! gen_export_fixture.py) returned the exported K, and the current exports still carry the arrays
//! SciPy was given.

use hmas_tests::{hmas, stderr, temp_dir};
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
        ("Bu", "B_u"),
        ("Qc", "Q_c"),
        ("Rc", "R_c"),
        ("Nc", "N_c"),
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
            // The data SciPy solved is the data exported now.
            for key in ["A", "B_u", "Q_c", "R_c", "N_c"] {
                let d = rel_diff(&e[key], &matrix(&c[key]));
                assert!(d < 1e-13, "{case} {fmt}: {key} differs by {d:e}");
            }
            // SciPy's K for that data is the exported K (the CARE is conditioned to ~1e-12 here).
            let d = rel_diff(&e["K"], &matrix(&c["k_scipy"][fmt]));
            assert!(d < 1e-9, "{case} {fmt}: K differs from SciPy's by {d:e}");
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
