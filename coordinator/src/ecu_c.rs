//! The sampled controller and the vehicle as C99 (`hmas export --format c`, and the cores of
//! the FMUs): no dynamic memory, the matrices as `static const double`, and steps that do the
//! floating-point operations of `hmas_model::ecu` in the same order (row-wise dot products
//! from 0 in column order), so that compiled with `-ffp-contract=off` they give its bits.
//! Pure formatting of what the model computes.

use anyhow::{bail, Result};
use hmas_model::ecu::{
    EcuController, EcuPreview, RoadSource, Vehicle, ROAD_AHEAD_NAMES, VEHICLE_INPUTS,
};
use hmas_model::model::{CONTROL_NAMES, DISTURBANCE_NAMES, N_U};

use crate::export_controller::{check_lines, knobs_line, preview_lines, ControllerExport};

/// The compiler flags the generated C is written for (docs/export.md): `-ffp-contract=off`
/// keeps a product and a sum two roundings, as hmas computes them.
pub const C_FLAGS: &[&str] = &[
    "-std=c99",
    "-O2",
    "-ffp-contract=off",
    "-Wall",
    "-Wextra",
    "-Werror",
    "-pedantic",
];

/// A header and a source file.
pub struct CFiles {
    /// `hmas_controller` or `hmas_vehicle`.
    pub stem: &'static str,
    pub header: String,
    pub source: String,
}

/// A double as a C literal that reads back to the same bits (the shortest round-trip form).
fn lit(v: f64) -> String {
    format!("{v:e}")
}

/// `static const double NAME[rows][cols] = {...};`, one row per line.
fn c_matrix(name: &str, a: &[f64], rows: usize, cols: usize) -> String {
    let mut s = format!("static const double {name}[{rows}][{cols}] = {{\n");
    for i in 0..rows {
        let row: Vec<String> = a[i * cols..(i + 1) * cols]
            .iter()
            .map(|v| lit(*v))
            .collect();
        s.push_str(&format!(
            "    {{{}}}{}\n",
            row.join(", "),
            if i + 1 < rows { "," } else { "" }
        ));
    }
    s.push_str("};\n");
    s
}

/// Text as ASCII (`m/s^2`, `+-`, `alpha`), for C comments and FMI unit names: an ECU's
/// toolchain may not read UTF-8.
pub fn ascii_unit(u: &str) -> String {
    let mut s = String::with_capacity(u.len());
    for c in u.chars() {
        match c {
            '²' => s.push_str("^2"),
            '±' => s.push_str("+-"),
            'α' => s.push_str("alpha"),
            'μ' => s.push_str("mu"),
            '°' => s.push_str(" deg"),
            '≥' => s.push_str(">="),
            '≤' => s.push_str("<="),
            '→' => s.push_str("->"),
            '…' => s.push_str("..."),
            '—' | '–' => s.push('-'),
            '×' => s.push('x'),
            c if c.is_ascii() => s.push(c),
            _ => s.push('?'),
        }
    }
    s
}

/// What a sensor or an index measures, for the header's table.
pub fn describe(name: &str) -> &'static str {
    if name.starts_with("zs_acc_") {
        "body vertical acceleration at the corner"
    } else if name.starts_with("zt_acc_") {
        "wheel vertical acceleration"
    } else if name.starts_with("stroke_") {
        "suspension stroke"
    } else if name.starts_with('e') {
        "motor eccentricity (stator against rotor)"
    } else if name.starts_with("fd") {
        "tyre dynamic load"
    } else {
        match name {
            "zs_acc" => "body vertical acceleration at the centre of mass",
            "roll_acc" => "body roll acceleration",
            "pitch_acc" => "body pitch acceleration",
            _ => "",
        }
    }
}

/// Comment lines wrapped as a C block (`-pedantic` rejects overlong strings, not comments).
fn comment_block(lines: &[String]) -> String {
    let mut s = String::from("/*\n");
    for l in lines {
        // A `*/` inside a line would end the comment.
        let l = ascii_unit(l).replace("*/", "* /");
        s.push_str(format!(" * {l}").trim_end());
        s.push('\n');
    }
    s.push_str(" */\n");
    s
}

/// The identity and the checks of a controller design, as comment lines.
fn identity_lines(x: &ControllerExport, ecu: &EcuController) -> Vec<String> {
    let w = &x.design.weights;
    let mut v = vec![
        format!(
            "hmas {} sampled output-feedback controller (LQG), generated; do not edit.",
            env!("CARGO_PKG_VERSION")
        ),
        String::new(),
        format!("config (model) hash: {}", x.config_hash),
        format!(
            "weights q1..q11: {}",
            w[..11]
                .iter()
                .map(|v| format!("{v:e}"))
                .collect::<Vec<_>>()
                .join(" ")
        ),
        format!(
            "weights r1..r4: {}",
            w[11..]
                .iter()
                .map(|v| format!("{v:e}"))
                .collect::<Vec<_>>()
                .join(" ")
        ),
        format!("weights tuned with: {}", x.tuned_with),
        knobs_line(x),
        format!("sample rate: {} Hz (tick {} s)", 1.0 / ecu.dt, lit(ecu.dt)),
        match ecu.saturation {
            Some(f) => {
                format!("saturation: the command is clipped to +-{f} N ([actuator] saturate)")
            }
            None => "saturation: none ([actuator] saturate = false)".to_string(),
        },
        String::new(),
        "Checks (margins are disk margins alpha: 2/3 is +-6 dB, +-36.9 deg at all inputs at once):"
            .to_string(),
    ];
    v.extend(check_lines(x));
    v
}

/// `hmas_controller.h` and `.c` of a sampled controller export (SPEC §18).
pub fn controller(x: &ControllerExport) -> Result<CFiles> {
    let Some(ecu) = &x.ecu else {
        bail!("C code is of the sampled controller: give --sample-rate HZ (or auto)");
    };
    let (n, p) = (ecu.n, ecu.p);
    let inputs = x.inputs();
    let units = x.input_units();
    let mut lines = identity_lines(x, ecu);
    lines.push(String::new());
    lines.push(
        "Timing, with T the tick: init() sets the estimate to 0 and the command u_0 = 0;".into(),
    );
    lines.push(
        "apply u_k from kT to (k+1)T; sample y_k at kT (it sees u_k); call step(), which".into(),
    );
    lines.push("advances the estimate and writes u_{k+1}, the command of the next tick.".into());
    lines.push("The controller is unstable on its own: never run it open loop.".into());
    lines.push("Compile with -ffp-contract=off to get hmas's own bits (docs/export.md).".into());
    lines.push(String::new());
    lines.push("Inputs y[i], sampled at each tick:".into());
    for (i, (name, unit)) in inputs.iter().zip(&units).enumerate() {
        lines.push(format!(
            "  y[{i}]  {name:<9} {:<7} {}",
            ascii_unit(unit),
            describe(name)
        ));
    }
    if ecu.n_road() > 0 {
        lines.push("Road inputs r[i], measured at each tick with y:".into());
        for (i, name) in ROAD_AHEAD_NAMES.iter().enumerate() {
            lines.push(format!(
                "  r[{i}]  {name:<9} m       road height of the {} track ahead of the front axle",
                ["left", "right"][i]
            ));
        }
    }
    lines.push("Outputs u[i], the commanded actuator forces (N); positive pushes the body corner up and the stator down:".into());
    for (i, name) in CONTROL_NAMES.iter().enumerate() {
        lines.push(format!("  u[{i}]  {name:<9} N       corner {}", i + 1));
    }
    if let Some(pv) = &ecu.preview {
        lines.push(String::new());
        lines.extend(preview_lines(x));
        return Ok(preview_controller(ecu, pv, &lines));
    }
    let header = format!(
        "{}#ifndef HMAS_CONTROLLER_H\n#define HMAS_CONTROLLER_H\n\n\
         /* Estimator states, measurements, commands. */\n\
         #define HMAS_CONTROLLER_N_XI {n}\n#define HMAS_CONTROLLER_N_Y {p}\n\
         #define HMAS_CONTROLLER_N_U {N_U}\n\
         /* The tick T in s: the controller is designed for this rate only. */\n\
         #define HMAS_CONTROLLER_DT {}\n\n\
         typedef struct {{\n    double xi[HMAS_CONTROLLER_N_XI]; /* the estimate */\n    \
         double u[HMAS_CONTROLLER_N_U];   /* the command being applied, N */\n}} hmas_controller_state;\n\n\
         /* Starts with the estimate 0 and the command 0 (start with the loop closed). */\n\
         void hmas_controller_init(hmas_controller_state *s);\n\n\
         /* One tick, right after sampling y: writes the command of the next tick to u (N). */\n\
         void hmas_controller_step(hmas_controller_state *s, const double y[HMAS_CONTROLLER_N_Y],\n\
         \x20                         double u[HMAS_CONTROLLER_N_U]);\n\n#endif\n",
        comment_block(&lines),
        lit(ecu.dt),
    );
    let w = n + N_U + p;
    let sat = match ecu.saturation {
        Some(f) => format!(
            "        if (acc > {0}) {{\n            acc = {0};\n        }} else if (acc < -{0}) {{\n            acc = -{0};\n        }}\n",
            lit(f)
        ),
        None => String::new(),
    };
    let source = format!(
        "/* hmas sampled controller: see hmas_controller.h for the design, its checks and timing. */\n\
         #include \"hmas_controller.h\"\n\n\
         /* [Phi | Gamma_u | Gamma_y]: the estimator held over one tick. */\n{}\n\
         /* C_d = -K: the LQR gain on the estimate. */\n{}\n\
         void hmas_controller_init(hmas_controller_state *s)\n{{\n    int i;\n    \
         for (i = 0; i < HMAS_CONTROLLER_N_XI; i++) {{\n        s->xi[i] = 0.0;\n    }}\n    \
         for (i = 0; i < HMAS_CONTROLLER_N_U; i++) {{\n        s->u[i] = 0.0;\n    }}\n}}\n\n\
         void hmas_controller_step(hmas_controller_state *s, const double y[HMAS_CONTROLLER_N_Y],\n\
         \x20                         double u[HMAS_CONTROLLER_N_U])\n{{\n    \
         double v[{w}];\n    int i, j;\n    \
         for (i = 0; i < HMAS_CONTROLLER_N_XI; i++) {{\n        v[i] = s->xi[i];\n    }}\n    \
         for (i = 0; i < HMAS_CONTROLLER_N_U; i++) {{\n        v[HMAS_CONTROLLER_N_XI + i] = s->u[i];\n    }}\n    \
         for (i = 0; i < HMAS_CONTROLLER_N_Y; i++) {{\n        v[HMAS_CONTROLLER_N_XI + HMAS_CONTROLLER_N_U + i] = y[i];\n    }}\n    \
         for (i = 0; i < HMAS_CONTROLLER_N_XI; i++) {{\n        double acc = 0.0;\n        \
         for (j = 0; j < {w}; j++) {{\n            acc += HOLD[i][j] * v[j];\n        }}\n        \
         s->xi[i] = acc;\n    }}\n    \
         for (i = 0; i < HMAS_CONTROLLER_N_U; i++) {{\n        double acc = 0.0;\n        \
         for (j = 0; j < HMAS_CONTROLLER_N_XI; j++) {{\n            acc += GAIN[i][j] * s->xi[j];\n        }}\n\
         {sat}        s->u[i] = acc;\n        u[i] = acc;\n    }}\n}}\n",
        c_matrix("HOLD", &ecu.hold, n, w),
        c_matrix("GAIN", &ecu.gain, N_U, n),
    );
    Ok(CFiles {
        stem: "hmas_controller",
        header,
        source,
    })
}

/// The C of a controller with road preview: the step of [`controller`] with the road heights
/// ahead as a second input, their ring buffer in the state and the feedforward added before the
/// saturation, in the operation order of `hmas_model::ecu::EcuController::step_road`. The ring
/// is read once, oldest-last, into the four forces' sums side by side: each sum is still its
/// own chain from the newest sample (the same bits), but the four chains overlap instead of
/// running one after another (a quarter of the time of one force after the other).
///
/// With an estimated preview (`RoadSource::Estimated`) the step has no road input: it puts the
/// estimator's front road states of xi_{k+1} into the ring instead, and keeps the signature of
/// the controller without preview.
fn preview_controller(ecu: &EcuController, pv: &EcuPreview, lines: &[String]) -> CFiles {
    let (n, p, nr, ring) = (ecu.n, ecu.p, ROAD_AHEAD_NAMES.len(), pv.len());
    let mut lines = lines.to_vec();
    lines.push(String::new());
    // What the ring takes, and the step's road parameter.
    // HMAS_CONTROLLER_N_R, the road inputs of a step, is defined only when there are some.
    let (take, road_param, road_doc, ring_defines, ring_cols, ring_what) = match pv.source {
        RoadSource::Measured => {
            lines.push(
                "Timing with preview: sample y_k and r_k at kT, then call step(), which puts r_k"
                    .into(),
            );
            lines.push(
                "into the ring buffer and writes u_{k+1} = sat(-K xi_{k+1} + feedforward).".into(),
            );
            (
                "    s->ring[s->head][0] = r[0];\n    s->ring[s->head][1] = r[1];\n".to_string(),
                "const double r[HMAS_CONTROLLER_N_R], ",
                "right after sampling y and the road heights ahead r (m)",
                format!(
                    "/* Road heights ahead read per tick, and how many ticks of them the ring \
                     buffer holds. */\n#define HMAS_CONTROLLER_N_R {nr}\n\
                     #define HMAS_CONTROLLER_N_RING {ring}\n"
                ),
                "HMAS_CONTROLLER_N_R",
                "road ahead",
            )
        }
        RoadSource::Estimated { states } => {
            lines.push(
                "Timing with preview: sample y_k at kT, then call step(), which advances the"
                    .into(),
            );
            lines.push(format!(
                "estimate, puts its front road states xi[{}], xi[{}] (q1_hat, q2_hat at (k+1)T)",
                states[0], states[1]
            ));
            lines.push(
                "into the ring buffer and writes u_{k+1} = sat(-K xi_{k+1} + feedforward).".into(),
            );
            (
                format!(
                    "    s->ring[s->head][0] = s->xi[{}];\n    s->ring[s->head][1] = s->xi[{}];\n",
                    states[0], states[1]
                ),
                "",
                "right after sampling y",
                format!(
                    "/* How many ticks of the front road estimates (left, right) the ring buffer \
                     holds. */\n#define HMAS_CONTROLLER_N_RING {ring}\n"
                ),
                "2",
                "front road estimates",
            )
        }
    };
    let header = format!(
        "{}#ifndef HMAS_CONTROLLER_H\n#define HMAS_CONTROLLER_H\n\n\
         /* Estimator states, measurements, commands. */\n\
         #define HMAS_CONTROLLER_N_XI {n}\n#define HMAS_CONTROLLER_N_Y {p}\n\
         #define HMAS_CONTROLLER_N_U {N_U}\n\
         {ring_defines}\
         /* The tick T in s: the controller is designed for this rate only. */\n\
         #define HMAS_CONTROLLER_DT {}\n\n\
         typedef struct {{\n    double xi[HMAS_CONTROLLER_N_XI]; /* the estimate */\n    \
         double u[HMAS_CONTROLLER_N_U];   /* the command being applied, N */\n    \
         double ring[HMAS_CONTROLLER_N_RING][{ring_cols}]; /* {ring_what}, m; ring[head] the newest */\n    \
         int head;\n}} hmas_controller_state;\n\n\
         /* Starts with the estimate 0, the command 0 and the ring of road heights 0. */\n\
         void hmas_controller_init(hmas_controller_state *s);\n\n\
         /* One tick, {road_doc}: writes the command\n\
         \x20  of the next tick to u (N). */\n\
         void hmas_controller_step(hmas_controller_state *s, const double y[HMAS_CONTROLLER_N_Y],\n\
         \x20                         {road_param}double u[HMAS_CONTROLLER_N_U]);\n\n#endif\n",
        comment_block(&lines),
        lit(ecu.dt),
    );
    let w = n + N_U + p;
    let sat = match ecu.saturation {
        Some(f) => format!(
            "        if (acc > {0}) {{\n            acc = {0};\n        }} else if (acc < -{0}) {{\n            acc = -{0};\n        }}\n",
            lit(f)
        ),
        None => String::new(),
    };
    let source = format!(
        "/* hmas sampled controller with road preview: see hmas_controller.h for the design, its\n\
         \x20  checks and timing. */\n\
         #include \"hmas_controller.h\"\n\n\
         /* [Phi | Gamma_u | Gamma_y]: the estimator held over one tick. */\n{}\n\
         /* C_d = -K: the LQR gain on the estimate. */\n{}\n\
         /* The feedforward by age of the road measurement (row a: a ticks old), N/m:\n\
         \x20  F_u1 left, F_u1 right, F_u2 left, ... */\n{}\n\
         void hmas_controller_init(hmas_controller_state *s)\n{{\n    int i;\n    \
         for (i = 0; i < HMAS_CONTROLLER_N_XI; i++) {{\n        s->xi[i] = 0.0;\n    }}\n    \
         for (i = 0; i < HMAS_CONTROLLER_N_U; i++) {{\n        s->u[i] = 0.0;\n    }}\n    \
         for (i = 0; i < HMAS_CONTROLLER_N_RING; i++) {{\n        s->ring[i][0] = 0.0;\n        s->ring[i][1] = 0.0;\n    }}\n    \
         s->head = 0;\n}}\n\n\
         void hmas_controller_step(hmas_controller_state *s, const double y[HMAS_CONTROLLER_N_Y],\n\
         \x20                         {road_param}double u[HMAS_CONTROLLER_N_U])\n{{\n    \
         double v[{w}];\n    double ff[HMAS_CONTROLLER_N_U];\n    int i, j, m;\n    \
         for (i = 0; i < HMAS_CONTROLLER_N_XI; i++) {{\n        v[i] = s->xi[i];\n    }}\n    \
         for (i = 0; i < HMAS_CONTROLLER_N_U; i++) {{\n        v[HMAS_CONTROLLER_N_XI + i] = s->u[i];\n    }}\n    \
         for (i = 0; i < HMAS_CONTROLLER_N_Y; i++) {{\n        v[HMAS_CONTROLLER_N_XI + HMAS_CONTROLLER_N_U + i] = y[i];\n    }}\n    \
         for (i = 0; i < HMAS_CONTROLLER_N_XI; i++) {{\n        double acc = 0.0;\n        \
         for (j = 0; j < {w}; j++) {{\n            acc += HOLD[i][j] * v[j];\n        }}\n        \
         s->xi[i] = acc;\n    }}\n    \
         s->head = (s->head == 0) ? HMAS_CONTROLLER_N_RING - 1 : s->head - 1;\n\
         {take}    \
         for (i = 0; i < HMAS_CONTROLLER_N_U; i++) {{\n        ff[i] = 0.0;\n    }}\n    \
         m = s->head;\n    \
         for (j = 0; j < HMAS_CONTROLLER_N_RING; j++) {{\n        \
         const double left = s->ring[m][0];\n        \
         const double right = s->ring[m][1];\n        \
         for (i = 0; i < HMAS_CONTROLLER_N_U; i++) {{\n            \
         ff[i] += PREVIEW[j][2 * i] * left;\n            \
         ff[i] += PREVIEW[j][2 * i + 1] * right;\n        }}\n        \
         m = (m + 1 == HMAS_CONTROLLER_N_RING) ? 0 : m + 1;\n    }}\n    \
         for (i = 0; i < HMAS_CONTROLLER_N_U; i++) {{\n        double acc = 0.0;\n        \
         for (j = 0; j < HMAS_CONTROLLER_N_XI; j++) {{\n            acc += GAIN[i][j] * s->xi[j];\n        }}\n        \
         acc += ff[i];\n\
         {sat}        s->u[i] = acc;\n        u[i] = acc;\n    }}\n}}\n",
        c_matrix("HOLD", &ecu.hold, n, w),
        c_matrix("GAIN", &ecu.gain, N_U, n),
        c_matrix("PREVIEW", &pv.by_age(), ring, 2 * N_U),
    );
    CFiles {
        stem: "hmas_controller",
        header,
        source,
    }
}

/// The vehicle's inputs: the commands, then the road heights under the tyres.
pub fn vehicle_inputs() -> Vec<(&'static str, &'static str)> {
    CONTROL_NAMES
        .iter()
        .map(|n| (*n, "N"))
        .chain(DISTURBANCE_NAMES[..4].iter().map(|n| (*n, "m")))
        .collect()
}

/// `hmas_vehicle.h` and `.c`: the plant held over any step (its hold at `v.dt` precomputed by
/// hmas, any other step by a Padé exponential in C), with `identity` as the header's comment.
pub fn vehicle(v: &Vehicle, identity: &[String]) -> CFiles {
    let (n, nw, no) = (v.n, VEHICLE_INPUTS, v.n_out());
    let w = n + nw;
    let mut lines = vec![
        format!(
            "hmas {} vehicle model (11 degrees of freedom, linear), generated; do not edit.",
            env!("CARGO_PKG_VERSION")
        ),
        String::new(),
    ];
    lines.extend(identity.iter().cloned());
    lines.push(String::new());
    lines.push(
        "x' = A x + B w, o = C x + D w; the inputs w held over each step (zero-order hold).".into(),
    );
    lines.push(format!(
        "The hold of the step {} s is precomputed by hmas; any other step is exact too",
        lit(v.dt)
    ));
    lines.push("(a Pade [6/6] exponential with scaling and squaring, cached per step).".into());
    lines.push(String::new());
    lines.push("Inputs w[i]:".into());
    for (i, (name, unit)) in vehicle_inputs().iter().enumerate() {
        lines.push(format!(
            "  w[{i}]  {name:<9} {unit:<7} {}",
            if i < N_U {
                "actuator force command (positive: body corner up, stator down)"
            } else {
                "road height under the tyre"
            }
        ));
    }
    lines.push("Outputs o[i]:".into());
    for (i, (name, unit)) in v.names.iter().zip(&v.units).enumerate() {
        lines.push(format!(
            "  o[{i}]  {name:<9} {:<7} {}",
            ascii_unit(unit),
            describe(name)
        ));
    }
    let header = format!(
        "{}#ifndef HMAS_VEHICLE_H\n#define HMAS_VEHICLE_H\n\n\
         #define HMAS_VEHICLE_N_X {n}\n#define HMAS_VEHICLE_N_W {nw}\n#define HMAS_VEHICLE_N_OUT {no}\n\
         #define HMAS_VEHICLE_W (HMAS_VEHICLE_N_X + HMAS_VEHICLE_N_W)\n\
         /* The step whose hold is precomputed, s. */\n#define HMAS_VEHICLE_DT {}\n\n\
         typedef struct {{\n    double x[HMAS_VEHICLE_N_X];\n    \
         double h; /* the step held in hold[], 0 for none */\n    \
         double hold[HMAS_VEHICLE_N_X][HMAS_VEHICLE_W];\n    \
         double work[5][HMAS_VEHICLE_W][HMAS_VEHICLE_W];\n}} hmas_vehicle_state;\n\n\
         /* At rest: x = 0. */\nvoid hmas_vehicle_init(hmas_vehicle_state *s);\n\n\
         /* The outputs at the current time for the inputs w. */\n\
         void hmas_vehicle_outputs(const hmas_vehicle_state *s, const double w[HMAS_VEHICLE_N_W],\n\
         \x20                         double o[HMAS_VEHICLE_N_OUT]);\n\n\
         /* Advances the state by h s with w held; returns 0, or 1 for a step outside (0, 10] s. */\n\
         int hmas_vehicle_step(hmas_vehicle_state *s, const double w[HMAS_VEHICLE_N_W], double h);\n\n#endif\n",
        comment_block(&lines),
        lit(v.dt),
    );
    let source = format!(
        "/* hmas vehicle model: see hmas_vehicle.h. */\n#include \"hmas_vehicle.h\"\n\n\
         /* [A | B_u | B_q], the continuous plant. */\n{}\n\
         /* [Phi | Gamma_u | Gamma_q] held over HMAS_VEHICLE_DT. */\n{}\n\
         /* [C | D_u | D_q], the outputs. */\n{}\n{VEHICLE_C_BODY}",
        c_matrix("ABC", &v.continuous, n, w),
        c_matrix("HOLD", &v.hold, n, w),
        c_matrix("OUT", &v.out, no, w),
    );
    CFiles {
        stem: "hmas_vehicle",
        header,
        source,
    }
}

/// The vehicle's functions: the same for every design.
const VEHICLE_C_BODY: &str = r#"typedef double hmas_square[HMAS_VEHICLE_W][HMAS_VEHICLE_W];

void hmas_vehicle_init(hmas_vehicle_state *s)
{
    int i;
    for (i = 0; i < HMAS_VEHICLE_N_X; i++) {
        s->x[i] = 0.0;
    }
    s->h = 0.0;
}

void hmas_vehicle_outputs(const hmas_vehicle_state *s, const double w[HMAS_VEHICLE_N_W],
                          double o[HMAS_VEHICLE_N_OUT])
{
    double v[HMAS_VEHICLE_W];
    int i, j;
    for (i = 0; i < HMAS_VEHICLE_N_X; i++) {
        v[i] = s->x[i];
    }
    for (i = 0; i < HMAS_VEHICLE_N_W; i++) {
        v[HMAS_VEHICLE_N_X + i] = w[i];
    }
    for (i = 0; i < HMAS_VEHICLE_N_OUT; i++) {
        double acc = 0.0;
        for (j = 0; j < HMAS_VEHICLE_W; j++) {
            acc += OUT[i][j] * v[j];
        }
        o[i] = acc;
    }
}

/* c = a b for W x W matrices. */
static void square_product(hmas_square a, hmas_square b, hmas_square c)
{
    int i, j, k;
    for (i = 0; i < HMAS_VEHICLE_W; i++) {
        for (j = 0; j < HMAS_VEHICLE_W; j++) {
            double acc = 0.0;
            for (k = 0; k < HMAS_VEHICLE_W; k++) {
                acc += a[i][k] * b[k][j];
            }
            c[i][j] = acc;
        }
    }
}

/* The hold over h: the first N_X rows of exp([[A h, B h], [0, 0]]), by Pade [6/6] with
   scaling to a 1-norm of at most 1/2 and squaring. */
static void hold_over(hmas_vehicle_state *s, double h)
{
    double (*m)[HMAS_VEHICLE_W] = s->work[0];
    double (*x)[HMAS_VEHICLE_W] = s->work[1];
    double (*t)[HMAS_VEHICLE_W] = s->work[2];
    double (*num)[HMAS_VEHICLE_W] = s->work[3];
    double (*den)[HMAS_VEHICLE_W] = s->work[4];
    double norm = 0.0, c = 1.0, scale = 1.0;
    int i, j, k, q, squarings = 0;
    for (i = 0; i < HMAS_VEHICLE_W; i++) {
        for (j = 0; j < HMAS_VEHICLE_W; j++) {
            m[i][j] = i < HMAS_VEHICLE_N_X ? ABC[i][j] * h : 0.0;
        }
    }
    for (j = 0; j < HMAS_VEHICLE_W; j++) {
        double col = 0.0;
        for (i = 0; i < HMAS_VEHICLE_W; i++) {
            col += m[i][j] < 0.0 ? -m[i][j] : m[i][j];
        }
        norm = col > norm ? col : norm;
    }
    while (norm * scale > 0.5) {
        scale *= 0.5;
        squarings++;
    }
    for (i = 0; i < HMAS_VEHICLE_W; i++) {
        for (j = 0; j < HMAS_VEHICLE_W; j++) {
            m[i][j] *= scale;
            x[i][j] = i == j ? 1.0 : 0.0;
            num[i][j] = x[i][j];
            den[i][j] = x[i][j];
        }
    }
    for (q = 1; q <= 6; q++) {
        c = c * (double)(6 - q + 1) / (double)(q * (12 - q + 1));
        square_product(m, x, t);
        for (i = 0; i < HMAS_VEHICLE_W; i++) {
            for (j = 0; j < HMAS_VEHICLE_W; j++) {
                x[i][j] = t[i][j];
                num[i][j] += c * t[i][j];
                den[i][j] += (q % 2 ? -c : c) * t[i][j];
            }
        }
    }
    /* den e = num by Gaussian elimination with partial pivoting; e in num. */
    for (k = 0; k < HMAS_VEHICLE_W; k++) {
        int p = k;
        for (i = k + 1; i < HMAS_VEHICLE_W; i++) {
            double a = den[i][k] < 0.0 ? -den[i][k] : den[i][k];
            double b = den[p][k] < 0.0 ? -den[p][k] : den[p][k];
            if (a > b) {
                p = i;
            }
        }
        if (p != k) {
            for (j = 0; j < HMAS_VEHICLE_W; j++) {
                double d = den[k][j], e = num[k][j];
                den[k][j] = den[p][j];
                den[p][j] = d;
                num[k][j] = num[p][j];
                num[p][j] = e;
            }
        }
        for (i = k + 1; i < HMAS_VEHICLE_W; i++) {
            double f = den[i][k] / den[k][k];
            for (j = k; j < HMAS_VEHICLE_W; j++) {
                den[i][j] -= f * den[k][j];
            }
            for (j = 0; j < HMAS_VEHICLE_W; j++) {
                num[i][j] -= f * num[k][j];
            }
        }
    }
    for (k = HMAS_VEHICLE_W - 1; k >= 0; k--) {
        for (j = 0; j < HMAS_VEHICLE_W; j++) {
            double acc = num[k][j];
            for (i = k + 1; i < HMAS_VEHICLE_W; i++) {
                acc -= den[k][i] * num[i][j];
            }
            num[k][j] = acc / den[k][k];
        }
    }
    for (q = 0; q < squarings; q++) {
        square_product(num, num, t);
        for (i = 0; i < HMAS_VEHICLE_W; i++) {
            for (j = 0; j < HMAS_VEHICLE_W; j++) {
                num[i][j] = t[i][j];
            }
        }
    }
    for (i = 0; i < HMAS_VEHICLE_N_X; i++) {
        for (j = 0; j < HMAS_VEHICLE_W; j++) {
            s->hold[i][j] = num[i][j];
        }
    }
    s->h = h;
}

int hmas_vehicle_step(hmas_vehicle_state *s, const double w[HMAS_VEHICLE_N_W], double h)
{
    double v[HMAS_VEHICLE_W];
    const double (*hold)[HMAS_VEHICLE_W] = HOLD;
    int i, j;
    if (!(h > 0.0 && h <= 10.0)) {
        return 1;
    }
    if (h != HMAS_VEHICLE_DT) {
        if (h != s->h) {
            hold_over(s, h);
        }
        hold = (const double (*)[HMAS_VEHICLE_W])s->hold;
    }
    for (i = 0; i < HMAS_VEHICLE_N_X; i++) {
        v[i] = s->x[i];
    }
    for (i = 0; i < HMAS_VEHICLE_N_W; i++) {
        v[HMAS_VEHICLE_N_X + i] = w[i];
    }
    for (i = 0; i < HMAS_VEHICLE_N_X; i++) {
        double acc = 0.0;
        for (j = 0; j < HMAS_VEHICLE_W; j++) {
            acc += hold[i][j] * v[j];
        }
        s->x[i] = acc;
    }
    return 0;
}
"#;
