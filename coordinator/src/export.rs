//! Export of a designed controller, complete enough to rebuild it elsewhere: the plant
//! (A, B_u, B_ω, C, D_u, D_ω, labelled), the state-space weights Q_c, R_c, N_c that
//! `lqr(A, B_u, Q_c, R_c, N_c)` takes, K (4×22, or 4×26 with an actuator bandwidth), X, the closed-loop poles and the RMS table,
//! as JSON, a MATLAB/Octave `.m` script or a NumPy `.npz` archive; CSV and `.npy` hold K alone.

use crate::report::{mat_json, poles_json, weights_json};
use anyhow::Result;
use faer::Mat;
use hmas_model::config::{Knob, N_OUT};
use hmas_model::control::Weights;
use hmas_model::margins::design::DesignMargins;
use hmas_model::margins::Scope;
use hmas_model::model::{state_names_of, Plant, CONTROL_NAMES, DISTURBANCE_NAMES, OUTPUT_NAMES};
use serde_json::{json, Value};

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// Everything, labelled: plant, weights, Q_c/R_c/N_c, K, X, poles, RMS.
    Json,
    /// K alone, with state and control labels.
    Csv,
    /// K alone, as a NumPy array.
    Npy,
    /// Every array of the json format in one NumPy archive (numpy.load).
    Npz,
    /// A MATLAB/Octave script defining every array; lqr(A, B_u, Q_c, R_c, N_c) returns its K.
    M,
    /// C99 sources of the sampled controller (--controller --sample-rate) or of the vehicle
    /// (--plant), into the directory --out.
    C,
    /// An FMI 2.0 co-simulation FMU of the sampled controller (--controller --sample-rate) or of
    /// the vehicle (--plant), to --out FILE.fmu; needs a C compiler.
    Fmu,
}

impl Format {
    /// Binary formats are written to a file only.
    pub fn is_binary(self) -> bool {
        matches!(self, Format::Npy | Format::Npz | Format::Fmu)
    }

    pub fn extension(self) -> &'static str {
        match self {
            Format::Json => "json",
            Format::Csv => "csv",
            Format::Npy => "npy",
            Format::Npz => "npz",
            Format::M => "m",
            Format::C => "c",
            Format::Fmu => "fmu",
        }
    }
}

/// Everything exported about one LQR design.
#[derive(Debug, Clone)]
pub struct Design {
    pub weights: Weights,
    /// The open-loop plant ẋ = A x + B_u u + B_ω ω, y = C x + D_u u + D_ω ω.
    pub plant: Plant,
    /// The state-space weights of the cost ∫ xᵀQ_c x + 2xᵀN_c u + uᵀR_c u dt.
    pub q_c: Mat<f64>,
    pub r_c: Mat<f64>,
    pub n_c: Mat<f64>,
    pub k: Mat<f64>,
    pub x: Mat<f64>,
    pub poles: Vec<(f64, f64)>,
    pub residual: f64,
    /// Optional RMS values and ratios of the 11 indices, and the force RMS.
    pub rms: Option<([f64; N_OUT], [f64; N_OUT], [f64; 4])>,
    /// Optional H of the design.
    pub h: Option<f64>,
    /// The stability margins by the evaluator's law: on the design plant, and in the worst
    /// operating condition (its index) when there are several; `Err` says why they could not
    /// be computed.
    pub margins: Result<DesignMargins, String>,
    pub margins_worst: Option<(usize, DesignMargins)>,
    /// Which law the margins are of ("lqr": full state; "lqg": the filter in the loop).
    pub law: &'static str,
    /// The filter's tuned knobs and their values (`[sensing] tune`; empty when none is tuned):
    /// part of the design, and what a controller export builds its filter from.
    pub filter: Vec<(Knob, f64)>,
    /// The road-preview feedforward at the first condition (`[control] preview`), as taps over
    /// road samples 1 ms apart; `None` without preview.
    pub preview: Option<(hmas_model::preview::PreviewRoad, hmas_model::preview::Taps)>,
    /// Whether the preview runs on the filter's front road estimate (an LQG design's wheelbase
    /// preview, as the run evaluated it) rather than on measured road heights.
    pub preview_estimated: bool,
}

impl Design {
    /// The design of `weights` with its evaluated outcome (`outcome` from the evaluator, or
    /// the one a run stored for them).
    pub fn solve(
        ev: &hmas_model::evaluator::Evaluator,
        weights: &Weights,
        outcome: &hmas_model::evaluator::Outcome,
    ) -> Result<Self, hmas_model::riccati::CareError> {
        let sol = ev.lqr(weights)?;
        let (q_c, r_c, n_c) = ev.design.weighting(weights);
        // Q_c = Cᵀ Q_y C is symmetric only to rounding (3e-5 on entries near 5e14), which tools
        // such as python-control's lqr refuse: the export holds the exactly symmetric part.
        let (q_c, r_c) = (symmetric(&q_c), symmetric(&r_c));
        let margins = ev.design_margins(&sol.k).map_err(|e| e.to_string());
        let margins_worst = if ev.conditions.len() > 1 {
            ev.margins_for_gain(&sol.k, Scope::All).ok().and_then(|v| {
                v.into_iter()
                    .enumerate()
                    .min_by(|a, b| a.1.alpha().total_cmp(&b.1.alpha()))
            })
        } else {
            None
        };
        let preview = match design_feedforward(ev, weights, &sol).and_then(|f| {
            f.map(|f| f.taps(PREVIEW_TAP_DT).map(|t| (f.road, t)))
                .transpose()
        }) {
            Ok(p) => p,
            Err(e) => return Err(hmas_model::riccati::CareError::Preview(e.to_string())),
        };
        Ok(Design {
            preview_estimated: preview.is_some()
                && ev.estimated_preview
                && ev.law == hmas_model::config::ControlLaw::Lqg,
            preview,
            weights: *weights,
            plant: ev.plant.clone(),
            q_c,
            r_c,
            n_c,
            k: sol.k.clone(),
            x: sol.x.clone(),
            poles: sol.closed_loop_poles.clone(),
            residual: sol.residual,
            rms: Some((outcome.rms, outcome.ratios, outcome.force_rms)),
            h: Some(outcome.h),
            margins,
            margins_worst,
            law: ev.law.name(),
            filter: ev.tuned_values(),
        })
    }
}

/// (M + Mᵀ)/2, exactly symmetric (each pair is the same sum).
fn symmetric(m: &Mat<f64>) -> Mat<f64> {
    Mat::from_fn(m.nrows(), m.ncols(), |i, j| 0.5 * (m[(i, j)] + m[(j, i)]))
}

/// `margins` (on the design plant, by the run's law) and `margins_worst_condition` (with
/// several conditions) into a design's JSON; `margins_error` when they could not be computed.
pub fn merge_margins(v: &mut Value, d: &Design) {
    match &d.margins {
        Ok(m) => {
            v["margins"] = crate::margins_report::margins_json(m);
            v["margins"]["law"] = json!(d.law);
            v["margins"]["plant"] = json!("design plant");
        }
        Err(e) => v["margins_error"] = json!(e),
    }
    if let Some((i, m)) = &d.margins_worst {
        v["margins_worst_condition"] = crate::margins_report::margins_json(m);
        v["margins_worst_condition"]["condition"] = json!(i);
        v["margins_worst_condition"]["law"] = json!(d.law);
    }
}

/// The margins as comment lines of a script (`%`).
pub fn margins_comment(d: &Design, prefix: &str) -> String {
    let mut s = String::new();
    match &d.margins {
        Ok(m) => {
            for l in crate::margins_report::margins_lines(
                &format!("stability margins ({}, design plant)", d.law),
                m,
            ) {
                s.push_str(&format!("{prefix} {l}\n"));
            }
        }
        Err(e) => s.push_str(&format!("{prefix} stability margins not available: {e}\n")),
    }
    if let Some((i, m)) = &d.margins_worst {
        for l in crate::margins_report::margins_lines(
            &format!("worst operating condition ({}), condition {}", d.law, i + 1),
            m,
        ) {
            s.push_str(&format!("{prefix} {l}\n"));
        }
    }
    s
}

pub fn render(d: &Design, format: Format) -> Result<Vec<u8>> {
    Ok(match format {
        Format::Json => {
            let mut s = serde_json::to_string_pretty(&json_doc(d)).expect("json");
            s.push('\n');
            s.into_bytes()
        }
        Format::Csv => csv(&d.k).into_bytes(),
        Format::Npy => npy(&d.k),
        Format::Npz => npz(d),
        Format::M => matlab(d).into_bytes(),
        Format::C | Format::Fmu => anyhow::bail!(
            "--format {} is the car's code: of the sampled controller (`hmas export RUN \
             --controller --sample-rate HZ`) or of the vehicle (`hmas export RUN --plant`)",
            format.extension()
        ),
    })
}

/// The whole sensor catalogue on the design plant, named: y_m = C_m x + D_m u + D_q q (the road
/// heights q), so that an output-feedback design can be built from any export.
struct Sensors {
    names: Vec<String>,
    units: Vec<&'static str>,
    c_m: Mat<f64>,
    d_m: Mat<f64>,
    d_q: Mat<f64>,
}

fn sensor_matrices(d: &Design) -> Sensors {
    let cat = hmas_model::lqg::catalogue();
    let (c_m, d_m, d_q) = hmas_model::lqg::sensor_rows(&d.plant, &cat);
    Sensors {
        names: cat.iter().map(|s| s.name()).collect(),
        units: cat.iter().map(|s| s.unit()).collect(),
        c_m,
        d_m,
        d_q,
    }
}

/// The spacing of an exported preview kernel's taps, s.
pub const PREVIEW_TAP_DT: f64 = 1e-3;

/// The road-preview feedforward of the design `weights` (their LQR solution `sol`) at the
/// first condition, the one the design's exports carry (`None` without `[control] preview`):
/// the design export's kernel and the sampled controller's delay line both come from it.
pub fn design_feedforward(
    ev: &hmas_model::evaluator::Evaluator,
    weights: &Weights,
    sol: &hmas_model::riccati::CareSolution,
) -> Result<Option<hmas_model::preview::Feedforward>, hmas_model::linalg::LinalgError> {
    match ev.nominal().preview_road {
        Some(road) => hmas_model::preview::PreviewBase::new(&ev.plant, weights, sol)
            .and_then(|b| b.feedforward(&road))
            .map(Some),
        None => Ok(None),
    }
}

/// What drives an estimated preview's kernel, in a design's export.
pub const ESTIMATED_ROAD: &str = "estimated: the front road heights are the Kalman filter's estimates q1_hat, q2_hat (left, right) and the rear ones their delay line tau_s later, not measurements; the sampled controller (hmas export --controller --sample-rate HZ) runs this kernel on its own road states";

/// The preview feedforward of a design: what it previews and its kernel.
fn preview_json(road: &hmas_model::preview::PreviewRoad, t: &hmas_model::preview::Taps) -> Value {
    json!({
        "mode": road.mode.name(),
        "control_law": "u = -K x + u_ff,  u_ff[k] = sum_i front[i] (q1, q2)(t_k + i dt) + sum_i rear[i] (q3, q4)(t_k + i dt)",
        "taps": "front[i][force][left, right] multiplies the road height i*dt ahead of the front wheels (left, right track); rear[i] the height i*dt ahead of the rear wheels, which the front wheels met tau earlier: a delay line of the measured road ahead",
        "tau_s": road.tau,
        "ahead_s": road.ahead,
        "road_model_alpha": road.alpha,
        "dt": t.dt,
        "front": t.front,
        "rear": t.rear,
        "margins": "those of K: the feedforward does not change the loop",
    })
}

pub fn json_doc(d: &Design) -> Value {
    let mut v = json!({
        "weights": weights_json(&d.weights),
        "states": d.plant.state_names(),
        "controls": CONTROL_NAMES.to_vec(),
        "k": mat_json(&d.k),
        "x": mat_json(&d.x),
        "closed_loop_poles": poles_json(&d.poles),
        "care_residual": d.residual,
        "control_law": "u = -K x",
        "plant": {
            "equations": "dx/dt = A x + B_u u + B_w w,  y = C x + D_u u + D_w w",
            "states": d.plant.state_names(),
            "controls": CONTROL_NAMES.to_vec(),
            "disturbances": DISTURBANCE_NAMES.to_vec(),
            "outputs": OUTPUT_NAMES.to_vec(),
            "a": mat_json(&d.plant.a),
            "b_u": mat_json(&d.plant.b_u),
            "b_w": mat_json(&d.plant.b_w),
            "c": mat_json(&d.plant.c),
            "d_u": mat_json(&d.plant.d_u),
            "d_w": mat_json(&d.plant.d_w),
        },
        "lqr": {
            "cost": "J = integral of x' Q_c x + 2 x' N_c u + u' R_c u dt",
            "rebuild": "K = lqr(A, B_u, Q_c, R_c, N_c)",
            "q_c": mat_json(&d.q_c),
            "r_c": mat_json(&d.r_c),
            "n_c": mat_json(&d.n_c),
        },
    });
    let sn = sensor_matrices(d);
    v["plant"]["sensors"] = json!({
        "equations": "y_m = C_m x + D_m u + D_q q (q: the road heights road_q1..4)",
        "names": sn.names,
        "units": sn.units,
        "c_m": mat_json(&sn.c_m),
        "d_m": mat_json(&sn.d_m),
        "d_q": mat_json(&sn.d_q),
    });
    merge_margins(&mut v, d);
    if !d.filter.is_empty() {
        v["filter"] = crate::report::filter_json(&d.filter);
    }
    if let Some((road, taps)) = &d.preview {
        v["preview"] = preview_json(road, taps);
        v["control_law"] = json!("u = -K x + u_ff (preview: see `preview`)");
        if d.preview_estimated {
            v["preview"]["road_source"] = json!(ESTIMATED_ROAD);
            v["control_law"] = json!("u = -K x_hat + u_ff (preview: see `preview`)");
        }
    }
    if let Some((rms, ratios, force)) = &d.rms {
        v["indices"] = json!(OUTPUT_NAMES.to_vec());
        v["rms"] = json!(rms.to_vec());
        v["ratios"] = json!(ratios.to_vec());
        v["force_rms"] = json!(force.to_vec());
    }
    if let Some(h) = d.h {
        v["h"] = json!(h);
    }
    v
}

/// K with a header row of state names and a first column of control names.
pub fn csv(k: &Mat<f64>) -> String {
    let mut s = String::from("control");
    for n in state_names_of(k.ncols()) {
        s.push(',');
        s.push_str(n);
    }
    s.push('\n');
    for i in 0..k.nrows() {
        s.push_str(CONTROL_NAMES[i]);
        for j in 0..k.ncols() {
            s.push_str(&format!(",{:.17e}", k[(i, j)]));
        }
        s.push('\n');
    }
    s
}

/// K as a NumPy .npy file (format 1.0, little-endian float64, C order).
pub fn npy(k: &Mat<f64>) -> Vec<u8> {
    let data: Vec<f64> = (0..k.nrows())
        .flat_map(|i| (0..k.ncols()).map(move |j| k[(i, j)]))
        .collect();
    npy_array("<f8", &[k.nrows(), k.ncols()], &f64_bytes(&data))
}

pub(crate) fn f64_bytes(v: &[f64]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// A .npy file (format 1.0) of `shape` holding `data` already encoded as `descr` says.
pub(crate) fn npy_array(descr: &str, shape: &[usize], data: &[u8]) -> Vec<u8> {
    let dims = match shape {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|n| n.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    };
    let header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {dims}, }}");
    // magic (6) + version (2) + header length (2) + header, padded with spaces and a newline
    // to a multiple of 64 bytes.
    let unpadded = 10 + header.len() + 1;
    let pad = (64 - unpadded % 64) % 64;
    let mut h = header.into_bytes();
    h.extend(std::iter::repeat_n(b' ', pad));
    h.push(b'\n');
    let mut out = Vec::with_capacity(10 + h.len() + data.len());
    out.extend_from_slice(b"\x93NUMPY");
    out.extend_from_slice(&[1, 0]);
    out.extend_from_slice(&(h.len() as u16).to_le_bytes());
    out.extend_from_slice(&h);
    out.extend_from_slice(data);
    out
}

/// Names as a NumPy unicode array (`<U n`: UTF-32LE code points, zero-padded).
fn npy_names(names: &[&str]) -> Vec<u8> {
    let width = names.iter().map(|n| n.chars().count()).max().unwrap_or(1);
    let mut data = Vec::with_capacity(4 * width * names.len());
    for n in names {
        data.extend(n.chars().flat_map(|ch| (ch as u32).to_le_bytes()));
        data.extend(std::iter::repeat_n(0u8, 4 * (width - n.chars().count())));
    }
    npy_array(&format!("<U{width}"), &[names.len()], &data)
}

/// Every array of the design in one NumPy `.npz` archive (`numpy.load` gives a dict): the
/// plant, the weights, Q_c/R_c/N_c, K, X, the poles (complex) and the label arrays.
pub fn npz(d: &Design) -> Vec<u8> {
    use std::io::Write;
    let sensors = sensor_matrices(d);
    let sensor_names: Vec<&str> = sensors.names.iter().map(String::as_str).collect();
    let mut entries: Vec<(&str, Vec<u8>)> = vec![
        ("A", npy(&d.plant.a)),
        ("B_u", npy(&d.plant.b_u)),
        ("B_w", npy(&d.plant.b_w)),
        ("C", npy(&d.plant.c)),
        ("D_u", npy(&d.plant.d_u)),
        ("D_w", npy(&d.plant.d_w)),
        ("Q_c", npy(&d.q_c)),
        ("R_c", npy(&d.r_c)),
        ("N_c", npy(&d.n_c)),
        ("K", npy(&d.k)),
        ("X", npy(&d.x)),
        ("C_m", npy(&sensors.c_m)),
        ("D_m", npy(&sensors.d_m)),
        ("D_q", npy(&sensors.d_q)),
        ("sensors", npy_names(&sensor_names)),
        (
            "q",
            npy_array("<f8", &[N_OUT], &f64_bytes(&d.weights[..N_OUT])),
        ),
        (
            "r",
            npy_array(
                "<f8",
                &[d.weights.len() - N_OUT],
                &f64_bytes(&d.weights[N_OUT..]),
            ),
        ),
        (
            "poles",
            npy_array(
                "<c16",
                &[d.poles.len()],
                &f64_bytes(&d.poles.iter().flat_map(|p| [p.0, p.1]).collect::<Vec<_>>()),
            ),
        ),
        ("states", npy_names(&d.plant.state_names())),
        ("controls", npy_names(&CONTROL_NAMES)),
        ("disturbances", npy_names(&DISTURBANCE_NAMES)),
        ("outputs", npy_names(&OUTPUT_NAMES)),
    ];
    if let Some((road, taps)) = &d.preview {
        let (f, r) = (preview_matrix(&taps.front), preview_matrix(&taps.rear));
        entries.push(("preview_front", npy(&f)));
        entries.push(("preview_rear", npy(&r)));
        let scalars = [road.tau, road.ahead, taps.dt];
        entries.push((
            "preview_tau_ahead_dt",
            npy_array("<f8", &[3], &f64_bytes(&scalars)),
        ));
        let source = if d.preview_estimated {
            "estimated"
        } else {
            "measured"
        };
        entries.push(("preview_road_source", npy_names(&[source])));
    }
    // The margins at the plant input on the design plant: one row [α, gain margin dB (inf for
    // α ≥ 2), phase margin deg, frequency Hz] for all four actuators at once, one per actuator
    // alone, and the loop's stability (largest pole real part).
    if let Ok(m) = &d.margins {
        let row = |x: &hmas_model::margins::Margin| {
            [
                x.alpha,
                x.gm_db().unwrap_or(f64::INFINITY),
                x.pm_deg(),
                x.f_hz,
            ]
        };
        let i = &m.input.margins;
        entries.push((
            "margin_multiloop",
            npy_array("<f8", &[4], &f64_bytes(&row(&i.multiloop))),
        ));
        let loops: Vec<f64> = i.loops.iter().flat_map(row).collect();
        entries.push((
            "margin_loops",
            npy_array("<f8", &[i.loops.len(), 4], &f64_bytes(&loops)),
        ));
        entries.push((
            "margin_columns",
            npy_names(&["alpha", "gm_db", "pm_deg", "f_hz"]),
        ));
        entries.push((
            "closed_loop_max_re",
            npy_array("<f8", &[1], &f64_bytes(&[m.input.stability])),
        ));
    }
    if let Some((rms, ratios, force)) = &d.rms {
        entries.push(("rms", npy_array("<f8", &[N_OUT], &f64_bytes(rms))));
        entries.push(("ratios", npy_array("<f8", &[N_OUT], &f64_bytes(ratios))));
        entries.push(("force_rms", npy_array("<f8", &[4], &f64_bytes(force))));
    }
    let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    // Stored, with a fixed timestamp: the same design gives the same bytes.
    let opts = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Stored)
        .last_modified_time(zip::DateTime::default());
    for (name, bytes) in entries {
        zip.start_file(format!("{name}.npy"), opts)
            .and_then(|()| zip.write_all(&bytes).map_err(Into::into))
            .expect("writing to memory");
    }
    zip.finish().expect("writing to memory").into_inner()
}

pub(crate) fn m_matrix(name: &str, m: &Mat<f64>) -> String {
    let mut s = format!("{name} = [\n");
    for i in 0..m.nrows() {
        s.push_str("  ");
        for j in 0..m.ncols() {
            s.push_str(&format!("{:.17e} ", m[(i, j)]));
        }
        s.push_str(";\n");
    }
    s.push_str("];\n");
    s
}

pub(crate) fn m_names<S: AsRef<str>>(name: &str, names: &[S]) -> String {
    let quoted: Vec<String> = names.iter().map(|n| format!("'{}'", n.as_ref())).collect();
    format!("{name} = {{{}}};\n", quoted.join(", "))
}

/// A MATLAB/Octave script of the whole design: `K2 = lqr(A, B_u, Q_c, R_c, N_c)` in it returns K.
/// A preview kernel as an (N × 8) matrix: row i the tap at i dt ahead, columns F_u1 left,
/// F_u1 right, F_u2 left, … (the track whose road height it multiplies).
pub fn preview_matrix(taps: &[[[f64; 2]; 4]]) -> Mat<f64> {
    Mat::from_fn(taps.len(), 8, |i, j| taps[i][j / 2][j % 2])
}

pub fn matlab(d: &Design) -> String {
    let mut s = String::from(
        "% hmas LQR design, u = -K*x, for the plant\n\
         %   dx/dt = A x + B_u u + B_w w,   y = C x + D_u u + D_w w\n\
         % and the cost J = int(x'*Q_c*x + 2*x'*N_c*u + u'*R_c*u) dt, where\n\
         %   Q_c = C'*Qy*C,  R_c = D_u'*Qy*D_u + Ry,  N_c = C'*Qy*D_u  (Qy = diag(q), Ry = diag(r)).\n\
         % The arrays have the names of the npz export (and of the json, in lower case).\n\
         % Check: K2 = lqr(A, B_u, Q_c, R_c, N_c); norm(K2 - K) / norm(K)\n",
    );
    s.push_str(&margins_comment(d, "%"));
    s.push_str(&m_names("states", &d.plant.state_names()));
    s.push_str(&m_names("controls", &CONTROL_NAMES));
    s.push_str(&m_names("disturbances", &DISTURBANCE_NAMES));
    s.push_str(&m_names("outputs", &OUTPUT_NAMES));
    for (name, m) in [
        ("A", &d.plant.a),
        ("B_u", &d.plant.b_u),
        ("B_w", &d.plant.b_w),
        ("C", &d.plant.c),
        ("D_u", &d.plant.d_u),
        ("D_w", &d.plant.d_w),
    ] {
        s.push_str(&m_matrix(name, m));
    }
    let list = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:.17e}"))
            .collect::<Vec<_>>()
            .join(" ")
    };
    s.push_str(&format!("q = [{}];\n", list(&d.weights[..N_OUT])));
    s.push_str(&format!("r = [{}];\n", list(&d.weights[N_OUT..])));
    s.push_str("Qy = diag(q);\nRy = diag(r);\n");
    for (k, v) in &d.filter {
        s.push_str(&format!(
            "{} = {v:.17e};  % tuned filter knob ([sensing] tune)\n",
            k.name()
        ));
    }
    if let Some((road, taps)) = &d.preview {
        s.push_str(&format!(
            "% Road preview ({}): u = -K*x + u_ff, u_ff(t_k) = sum_i preview_front(i+1,:) * (road heights i*dt\n\
             % ahead of the front wheels) + sum_i preview_rear(i+1,:) * (heights i*dt ahead of the rear wheels);\n\
             % columns F_u1 left, F_u1 right, F_u2 left, ... The margins are those of K.\n\
             preview_tau = {:.17e};  % s, the rear wheels meet the front wheels' road this much later\n\
             preview_ahead = {:.17e};  % s, look-ahead before the front axle\n\
             preview_dt = {:.17e};  % s, tap spacing\n",
            road.mode.name(),
            road.tau,
            road.ahead,
            taps.dt
        ));
        if d.preview_estimated {
            s.push_str(&format!("% road source: {ESTIMATED_ROAD}\n"));
        }
        s.push_str(&m_matrix("preview_front", &preview_matrix(&taps.front)));
        s.push_str(&m_matrix("preview_rear", &preview_matrix(&taps.rear)));
    }
    s.push_str(&m_matrix("Q_c", &d.q_c));
    s.push_str(&m_matrix("R_c", &d.r_c));
    s.push_str(&m_matrix("N_c", &d.n_c));
    let sn = sensor_matrices(d);
    s.push_str("% the sensor catalogue: y_m = C_m x + D_m u + D_q q (q: the road heights)\n");
    s.push_str(&m_names("sensors", &sn.names));
    s.push_str(&m_matrix("C_m", &sn.c_m));
    s.push_str(&m_matrix("D_m", &sn.d_m));
    s.push_str(&m_matrix("D_q", &sn.d_q));
    s.push_str(&m_matrix("K", &d.k));
    s.push_str(&m_matrix("X", &d.x));
    s.push_str("poles = [\n");
    for (re, im) in &d.poles {
        s.push_str(&format!("  {re:.17e} + {im:.17e}i;\n"));
    }
    s.push_str("];\n");
    if let Some((rms, ratios, force)) = &d.rms {
        s.push_str("% RMS of the 11 indices (in the order of outputs), their ratios to passive, the force RMS (N)\n");
        s.push_str(&format!("rms = [{}];\n", list(rms)));
        s.push_str(&format!("ratios = [{}];\n", list(ratios)));
        s.push_str(&format!("force_rms = [{}];\n", list(force)));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_header_is_aligned_and_data_little_endian() {
        let k = Mat::from_fn(4, 22, |i, j| (i * 22 + j) as f64);
        let b = npy(&k);
        assert_eq!(&b[..6], b"\x93NUMPY");
        let hl = u16::from_le_bytes([b[8], b[9]]) as usize;
        assert_eq!((10 + hl) % 64, 0);
        assert_eq!(b.len(), 10 + hl + 8 * 88);
        let last = f64::from_le_bytes(b[b.len() - 8..].try_into().unwrap());
        assert_eq!(last, 87.0);
    }

    #[test]
    fn csv_is_labelled() {
        let k = Mat::from_fn(4, 22, |_, _| 1.5);
        let c = csv(&k);
        let lines: Vec<&str> = c.lines().collect();
        assert_eq!(lines.len(), 5);
        assert!(lines[0].starts_with("control,z_s,phi,theta"));
        assert!(lines[1].starts_with("F_u1,1.5"));
        assert_eq!(lines[1].split(',').count(), 23);
    }
}
