//! Figures a person would rather look at than read (the paper's Figures 9–13): time histories
//! and PSDs of the compared controllers, and GA convergence. `figures_*` compute the data
//! (pure, testable); `write_figure` renders one as SVG and PNG with plotters.

use faer::Mat;
use hmas_ga::HistoryRow;
use hmas_model::closed_loop::ClosedLoop;
use hmas_model::config::{Config, EvaluatorKind, ScenarioKind};
use hmas_model::evaluator::{EvalError, Response};
use hmas_model::model::{Plant, OUTPUT_NAMES, OUTPUT_UNITS};
use hmas_model::spectral::{periodogram, welch_dense};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// Axis scaling of a figure.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Axes {
    Linear,
    LogLog,
    /// Linear axes, each series drawn as points (the first small, the others large markers).
    Scatter,
}

/// One figure: named series of (x, y) points.
#[derive(Debug, Clone)]
pub struct Figure {
    pub file_stem: String,
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub axes: Axes,
    /// Shade this x band (the 4–8 Hz band of human sensitivity on PSDs).
    pub band: Option<(f64, f64)>,
    pub series: Vec<(String, Vec<(f64, f64)>)>,
    /// Series from this index on are drawn thin, in the colours of the first ones (the Welch
    /// estimates beside the exact PSDs).
    pub thin_from: Option<usize>,
}

/// Plain-text names of the indices for figures (fonts rarely combine the diaeresis of z̈_s).
const PLOT_LABELS: [&str; 11] = [
    "body vertical acceleration",
    "motor eccentricity e_1",
    "e_2",
    "e_3",
    "e_4",
    "tyre dynamic load F_d1",
    "F_d2",
    "F_d3",
    "F_d4",
    "roll acceleration",
    "pitch acceleration",
];

/// Indices plotted (z̈_s, e_1, F_d1, φ̈, θ̈; φ̈ left out on the bump, where it is not excited).
pub fn plotted_indices(scenario: ScenarioKind) -> Vec<usize> {
    match scenario {
        ScenarioKind::Random => vec![0, 1, 5, 9, 10],
        ScenarioKind::Bump => vec![0, 1, 5, 10],
    }
}

/// One sampled run per controller: (name, dt, samples of the 11 indices).
pub type Runs = Vec<(String, f64, Vec<[f64; 15]>)>;

/// Simulates each controller on the scenario's road (time domain).
pub fn simulate(
    cfg: &Config,
    scenario: ScenarioKind,
    controllers: &[(String, Mat<f64>)],
) -> Result<Runs, EvalError> {
    let plant = Plant::from_config(cfg)?;
    let Response::Time(td) = Response::new(cfg, EvaluatorKind::Time, scenario)? else {
        unreachable!("time evaluator requested")
    };
    controllers
        .iter()
        .map(|(name, k)| {
            let tr = td.trajectory(&ClosedLoop::new(&plant, k))?;
            Ok((name.clone(), tr.dt, tr.y))
        })
        .collect()
}

/// The PSD of a signal as plotted: Welch (Hann, 75 % overlap over the whole record, 4096-sample
/// segments) for the
/// random road; one whole-record periodogram for the transient bump, where a window would
/// throw the bump away.
pub fn psd_of(x: &[f64], dt: f64, scenario: ScenarioKind) -> (Vec<f64>, Vec<f64>) {
    match scenario {
        ScenarioKind::Random => welch_dense(x, dt, 4096),
        ScenarioKind::Bump => periodogram(x, dt),
    }
}

/// At most `n` points of a long time series: min and max of each bucket, so peaks survive.
fn decimate(t0: f64, dt: f64, y: &[f64], n: usize) -> Vec<(f64, f64)> {
    if y.len() <= n {
        return y
            .iter()
            .enumerate()
            .map(|(k, v)| (t0 + k as f64 * dt, *v))
            .collect();
    }
    let bucket = y.len().div_ceil(n / 2);
    let mut out = Vec::with_capacity(n + 2);
    for (b, chunk) in y.chunks(bucket).enumerate() {
        let base = b * bucket;
        let (mut imin, mut imax) = (0, 0);
        for (i, v) in chunk.iter().enumerate() {
            if *v < chunk[imin] {
                imin = i;
            }
            if *v > chunk[imax] {
                imax = i;
            }
        }
        let (a, c) = if imin <= imax {
            (imin, imax)
        } else {
            (imax, imin)
        };
        out.push((t0 + (base + a) as f64 * dt, chunk[a]));
        if c != a {
            out.push((t0 + (base + c) as f64 * dt, chunk[c]));
        }
    }
    out
}

/// Frequencies of the exact PSD curves: 0.2–100 Hz, 600 log-spaced points (≈ 1 % apart:
/// the lightly damped stator mode near 80 Hz spans several of them).
pub fn psd_frequencies() -> Vec<f64> {
    let n = 600;
    let (a, b) = (0.2f64.ln(), 100f64.ln());
    (0..n)
        .map(|k| (a + (b - a) * k as f64 / (n - 1) as f64).exp())
        .collect()
}

/// One controller's stationary RMS and exact PSD on the random road (at `psd_frequencies`).
pub type ExactPsd = (hmas_model::closed_loop::Rms, Vec<[f64; 15]>);

/// Every controller's [`ExactPsd`].
pub type ExactPsds = Vec<ExactPsd>;

/// The exact stationary PSD of each controller's closed loop on the random road, at
/// `psd_frequencies`, and its stationary RMS.
pub fn exact_psds(
    cfg: &Config,
    controllers: &[(String, Mat<f64>)],
) -> Result<ExactPsds, EvalError> {
    let plant = Plant::from_config(cfg)?;
    let Response::Stationary(st) =
        Response::new(cfg, EvaluatorKind::Stationary, ScenarioKind::Random)?
    else {
        unreachable!("stationary evaluator requested")
    };
    let f = psd_frequencies();
    controllers
        .iter()
        .map(|(_, k)| {
            let cl = ClosedLoop::new(&plant, k);
            Ok((st.rms(&cl)?, st.psd(&cl, &f)?))
        })
        .collect()
}

/// Time-history and PSD figures of the plotted indices for the simulated runs. With `exact`
/// (the random road), each PSD figure shows the exact stationary PSD of every controller and
/// the Welch estimate of its time record beside it, thinner.
pub fn figures_for(runs: &Runs, scenario: ScenarioKind, exact: Option<&[ExactPsd]>) -> Vec<Figure> {
    let mut figs = Vec::new();
    let road = match scenario {
        ScenarioKind::Random => "random road",
        ScenarioKind::Bump => "speed bump",
    };
    for j in plotted_indices(scenario) {
        let label = format!("{} ({})", PLOT_LABELS[j], OUTPUT_UNITS[j]);
        let mut time = Vec::new();
        let mut psd = Vec::new();
        let mut welch = Vec::new();
        // Four overlaid 20 s records are a wall of colour: show 4 s of the random road.
        let (t0, t1) = match scenario {
            ScenarioKind::Random => (2.0, 6.0),
            ScenarioKind::Bump => (1.5, 4.5),
        };
        for (name, dt, y) in runs {
            let x: Vec<f64> = y.iter().map(|s| s[j]).collect();
            // The legend gives each trace's RMS over the whole record, so that overlapping
            // traces still compare at a glance.
            let rms = (x.iter().map(|v| v * v).sum::<f64>() / x.len().max(1) as f64).sqrt();
            let name = format!(
                "{name}: RMS {} {}",
                crate::report::num(rms),
                OUTPUT_UNITS[j]
            );
            let (k0, k1) = (
                ((t0 / dt) as usize).min(x.len()),
                ((t1 / dt) as usize + 1).min(x.len()),
            );
            time.push((
                name.clone(),
                decimate(k0 as f64 * dt, *dt, &x[k0..k1], 3000),
            ));
            let (f, p) = psd_of(&x, *dt, scenario);
            let pts: Vec<(f64, f64)> = f
                .iter()
                .zip(&p)
                .filter(|(f, p)| **f >= 0.2 && **f <= 100.0 && **p > 0.0)
                .map(|(a, b)| (*a, *b))
                .collect();
            match exact {
                Some(_) => welch.push((format!("{name} (Welch, 20 s record)"), pts)),
                None => psd.push((name, pts)),
            }
        }
        let thin_from = exact.map(|ex| {
            let f = psd_frequencies();
            for ((rms, c), (name, _, _)) in ex.iter().zip(runs) {
                let pts: Vec<(f64, f64)> = f
                    .iter()
                    .zip(c)
                    .filter(|(_, p)| p[j] > 0.0)
                    .map(|(f, p)| (*f, p[j]))
                    .collect();
                let label = format!(
                    "{name}: exact, RMS {} {}",
                    crate::report::num(rms.y[j]),
                    OUTPUT_UNITS[j]
                );
                psd.push((label, pts));
            }
            let n = psd.len();
            psd.append(&mut welch);
            n
        });
        figs.push(Figure {
            file_stem: format!("{}_{}_time", scenario.name(), OUTPUT_NAMES[j]),
            title: format!(
                "{}, {}: time history, t = {t0}–{t1} s",
                PLOT_LABELS[j], road
            ),
            x_label: "t (s)".into(),
            y_label: label.clone(),
            axes: Axes::Linear,
            band: None,
            series: time,
            thin_from: None,
        });
        figs.push(Figure {
            file_stem: format!("{}_{}_psd", scenario.name(), OUTPUT_NAMES[j]),
            title: format!(
                "{}, {}: PSD (4–8 Hz shaded){}",
                PLOT_LABELS[j],
                road,
                if exact.is_some() {
                    ", exact and Welch"
                } else {
                    ""
                }
            ),
            x_label: "f (Hz)".into(),
            y_label: format!("PSD ({}/Hz)", squared(OUTPUT_UNITS[j])),
            axes: Axes::LogLog,
            band: Some((4.0, 8.0)),
            series: psd,
            thin_from,
        });
    }
    figs
}

/// GA convergence: best and mean H per generation against the passive suspension's H
/// (`passive_h` = Σ w_j: every ratio is 1), and the feasible fraction.
pub fn convergence_figures(history: &[HistoryRow], passive_h: f64) -> Vec<Figure> {
    let best: Vec<(f64, f64)> = history
        .iter()
        .map(|r| (r.generation as f64, r.best_h))
        .collect();
    let mean: Vec<(f64, f64)> = history
        .iter()
        .filter(|r| r.mean_h.is_finite())
        .map(|r| (r.generation as f64, r.mean_h))
        .collect();
    let feas: Vec<(f64, f64)> = history
        .iter()
        .map(|r| (r.generation as f64, 100.0 * r.feasible_fraction))
        .collect();
    vec![
        Figure {
            file_stem: "convergence_h".into(),
            title: format!("GA convergence: fitness H (Eq. 34; passive = {passive_h})"),
            x_label: "generation".into(),
            y_label: "H".into(),
            axes: Axes::Linear,
            band: None,
            series: vec![
                (
                    format!("passive (H = {passive_h})"),
                    [history.first(), history.last()]
                        .into_iter()
                        .flatten()
                        .map(|r| (r.generation as f64, passive_h))
                        .collect(),
                ),
                ("best H".into(), best),
                ("mean H of the feasible".into(), mean),
            ],
            thin_from: None,
        },
        Figure {
            file_stem: "convergence_feasible".into(),
            title: "GA convergence: feasible share of the population".into(),
            x_label: "generation".into(),
            y_label: "feasible (%)".into(),
            axes: Axes::Linear,
            band: None,
            series: vec![("feasible".into(), feas)],
            thin_from: None,
        },
    ]
}

const COLORS: [RGBColor; 8] = [
    RGBColor(0, 0, 0),
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
];

fn bounds(fig: &Figure) -> ((f64, f64), (f64, f64)) {
    let pts = fig.series.iter().flat_map(|s| s.1.iter());
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for (x, y) in pts {
        x0 = x0.min(*x);
        x1 = x1.max(*x);
        y0 = y0.min(*y);
        y1 = y1.max(*y);
    }
    if !x0.is_finite() {
        return ((0.0, 1.0), (0.0, 1.0));
    }
    match fig.axes {
        Axes::LogLog => {
            // Keep 6 decades of PSD below the peak: enough to read, without numerical dust.
            let y0 = y0.max(y1 * 1e-6);
            ((x0, x1), (y0 / 2.0, y1 * 2.0))
        }
        Axes::Linear | Axes::Scatter => {
            let pad = if y1 > y0 {
                0.05 * (y1 - y0)
            } else {
                y0.abs().max(1.0) * 0.05
            };
            if fig.axes == Axes::Scatter {
                let xpad = if x1 > x0 { 0.05 * (x1 - x0) } else { 0.05 };
                return ((x0 - xpad, x1 + xpad), (y0 - pad, y1 + pad));
            }
            ((x0, x1.max(x0 + 1e-9)), (y0 - pad, y1 + pad))
        }
    }
}

/// "N" → "N²", "m/s²" → "(m/s²)²".
fn squared(unit: &str) -> String {
    if unit.contains('/') {
        format!("({unit})²")
    } else {
        format!("{unit}²")
    }
}

/// Labelled ticks of a log axis over [lo, hi]: 1, 2 and 5 of every decade when the range
/// spans at most four decades, else the decades alone; and the light grid lines at 1–9 of each.
fn log_ticks(lo: f64, hi: f64) -> (Vec<f64>, Vec<f64>) {
    let (k0, k1) = (lo.log10().floor() as i32, hi.log10().ceil() as i32);
    let mantissas: &[f64] = if k1 - k0 <= 4 {
        &[1.0, 2.0, 5.0]
    } else {
        &[1.0]
    };
    let inside = |v: &f64| *v >= lo * (1.0 - 1e-9) && *v <= hi * (1.0 + 1e-9);
    let mut bold = Vec::new();
    let mut light = Vec::new();
    for k in k0..=k1 {
        let decade = 10f64.powi(k);
        bold.extend(mantissas.iter().map(|m| m * decade).filter(inside));
        light.extend((1..10).map(|m| m as f64 * decade).filter(inside));
    }
    (bold, light)
}

/// Tick labels: powers of ten as 1e-3 on log axes, short decimals on linear ones.
fn tick(v: f64, axes: Axes) -> String {
    if v == 0.0 {
        return "0".into();
    }
    match axes {
        Axes::LogLog if !(0.01..1000.0).contains(&v.abs()) => format!("{v:.0e}"),
        Axes::LogLog => format!("{}", (v * 1000.0).round() / 1000.0),
        Axes::Linear | Axes::Scatter if v.abs() < 1e-2 || v.abs() >= 1e4 => format!("{v:.1e}"),
        Axes::Linear | Axes::Scatter => format!("{}", (v * 1000.0).round() / 1000.0),
    }
}

fn draw<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, fig: &Figure) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let e = |x: &dyn std::fmt::Display| x.to_string();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let ((x0, x1), (y0, y1)) = bounds(fig);
    let mut cb = ChartBuilder::on(&root);
    cb.caption(&fig.title, ("sans-serif", 26))
        .margin(18)
        .x_label_area_size(55)
        .y_label_area_size(95);
    macro_rules! body {
        ($chart:expr) => {{
            let mut chart = $chart;
            chart
                .configure_mesh()
                .x_desc(fig.x_label.as_str())
                .y_desc(fig.y_label.as_str())
                .label_style(("sans-serif", 18))
                .axis_desc_style(("sans-serif", 20))
                .light_line_style(RGBColor(235, 235, 235))
                .x_label_formatter(&|v| tick(*v, fig.axes))
                .y_label_formatter(&|v| tick(*v, fig.axes))
                .draw()
                .map_err(|x| e(&x))?;
            if let Some((a, b)) = fig.band {
                chart
                    .draw_series(std::iter::once(Rectangle::new(
                        [(a, y0), (b, y1)],
                        RGBColor(255, 200, 0).mix(0.25).filled(),
                    )))
                    .map_err(|x| e(&x))?;
            }
            for (i, (name, pts)) in fig.series.iter().enumerate() {
                let thin = fig.thin_from.is_some_and(|t| i >= t);
                let group = match fig.thin_from {
                    Some(t) if i >= t => i - t,
                    _ => i,
                };
                let color = COLORS[group % COLORS.len()];
                if fig.axes == Axes::Scatter {
                    let size = if i == 0 { 3 } else { 8 };
                    chart
                        .draw_series(pts.iter().map(|p| Circle::new(*p, size, color.filled())))
                        .map_err(|x| e(&x))?
                        .label(name.as_str())
                        .legend(move |(x, y)| Circle::new((x + 12, y), size, color.filled()));
                    continue;
                }
                let width = if fig.file_stem.ends_with("_time") || thin {
                    1
                } else {
                    2
                };
                chart
                    .draw_series(LineSeries::new(
                        pts.iter().copied(),
                        color.stroke_width(width),
                    ))
                    .map_err(|x| e(&x))?
                    .label(name.as_str())
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(3))
                    });
            }
            // The baseline (first series) again on top, dashed: where the controllers'
            // traces cover it, it still shows.
            let dashed = fig.series.len() > 1 && fig.axes != Axes::Scatter;
            if let Some((_, pts)) = fig.series.first().filter(|_| dashed) {
                chart
                    .draw_series(DashedLineSeries::new(
                        pts.iter().copied(),
                        6,
                        4,
                        COLORS[0].stroke_width(2),
                    ))
                    .map_err(|x| e(&x))?;
            }
            chart
                .configure_series_labels()
                .label_font(("sans-serif", 18))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .position(SeriesLabelPosition::UpperRight)
                .draw()
                .map_err(|x| e(&x))?;
        }};
    }
    match fig.axes {
        Axes::Linear | Axes::Scatter => {
            body!(cb.build_cartesian_2d(x0..x1, y0..y1).map_err(|x| e(&x))?)
        }
        Axes::LogLog => {
            let (xb, xl) = log_ticks(x0, x1);
            let (yb, yl) = log_ticks(y0, y1);
            body!(cb
                .build_cartesian_2d(
                    (x0..x1)
                        .log_scale()
                        .with_key_points(xb)
                        .with_light_points(xl),
                    (y0..y1)
                        .log_scale()
                        .with_key_points(yb)
                        .with_light_points(yl),
                )
                .map_err(|x| e(&x))?)
        }
    }
    root.present().map_err(|x| e(&x))?;
    Ok(())
}

/// Renders a figure as `<stem>.svg` and `<stem>.png` in `dir`; returns both paths.
pub fn write_figure(dir: &Path, fig: &Figure) -> Result<(PathBuf, PathBuf), String> {
    let svg = dir.join(format!("{}.svg", fig.file_stem));
    let png = dir.join(format!("{}.png", fig.file_stem));
    draw(SVGBackend::new(&svg, (1200, 700)).into_drawing_area(), fig)?;
    draw(
        BitMapBackend::new(&png, (1200, 700)).into_drawing_area(),
        fig,
    )?;
    Ok((svg, png))
}

#[cfg(test)]
mod tests {
    use super::*;
    use hmas_model::control::skyhook_gain;

    fn runs(scenario: ScenarioKind) -> Runs {
        let mut cfg = Config::default();
        // A long random record: Welch's estimate converges to the record's mean square as the
        // edge segments' share of the record shrinks (the plotted 20 s runs use the same code).
        cfg.scenario.random.duration = 200.0;
        let plant = Plant::from_config(&cfg).unwrap();
        let ctrls = vec![
            ("passive".to_string(), plant.passive_gain()),
            (
                "skyhook".to_string(),
                skyhook_gain(&plant, cfg.control.c_sky),
            ),
        ];
        simulate(&cfg, scenario, &ctrls).unwrap()
    }

    /// The plotted PSD integrates to the mean square of the same (mean-removed) signal.
    #[test]
    fn psd_integrates_to_the_mean_square() {
        for scenario in [ScenarioKind::Random, ScenarioKind::Bump] {
            for (name, dt, y) in runs(scenario) {
                for j in plotted_indices(scenario) {
                    let x: Vec<f64> = y.iter().map(|s| s[j]).collect();
                    let mean = x.iter().sum::<f64>() / x.len() as f64;
                    let ms = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / x.len() as f64;
                    let (f, p) = psd_of(&x, dt, scenario);
                    let var = hmas_model::spectral::integrate(&f, &p);
                    assert!(
                        (var / ms - 1.0).abs() < 0.02,
                        "{scenario:?} {name} {}: {var} vs {ms}",
                        OUTPUT_NAMES[j]
                    );
                }
            }
        }
    }

    /// On the random road each PSD figure holds every controller's exact curve (labelled with
    /// its stationary RMS) and, after them, the Welch estimates drawn thin.
    #[test]
    fn random_road_psds_show_the_exact_curve_and_the_estimate() {
        let cfg = Config::default();
        let plant = Plant::from_config(&cfg).unwrap();
        let ctrls = vec![
            ("passive".to_string(), plant.passive_gain()),
            (
                "skyhook".to_string(),
                skyhook_gain(&plant, cfg.control.c_sky),
            ),
        ];
        let runs = simulate(&cfg, ScenarioKind::Random, &ctrls).unwrap();
        let exact = exact_psds(&cfg, &ctrls).unwrap();
        let figs = figures_for(&runs, ScenarioKind::Random, Some(&exact));
        let psd: Vec<&Figure> = figs
            .iter()
            .filter(|f| f.file_stem.ends_with("_psd"))
            .collect();
        assert_eq!(psd.len(), plotted_indices(ScenarioKind::Random).len());
        for f in psd {
            assert_eq!(f.series.len(), 4);
            assert_eq!(f.thin_from, Some(2));
            assert!(f.series[0].0.starts_with("passive: exact, RMS "));
            assert!(f.series[2].0.contains("Welch"));
            assert_eq!(f.series[0].1.len(), psd_frequencies().len());
        }
        let zs = &figs
            .iter()
            .find(|f| f.file_stem == "random_zs_acc_psd")
            .unwrap()
            .series[0]
            .0;
        assert!(zs.contains(&crate::report::num(exact[0].0.y[0])), "{zs}");
    }

    #[test]
    fn log_axes_label_every_decade() {
        let (bold, light) = log_ticks(0.2, 100.0);
        assert_eq!(bold, vec![0.2, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0]);
        assert_eq!(light.len(), 8 + 9 + 9 + 1);
        let (bold, _) = log_ticks(3e-9, 2e-2);
        let want: Vec<f64> = (-8..=-2).map(|k| 10f64.powi(k)).collect();
        assert_eq!(bold, want);
    }

    #[test]
    fn files_are_valid_with_one_line_per_controller() {
        let dir = std::env::temp_dir().join(format!("hmas-plot-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let figs = figures_for(&runs(ScenarioKind::Bump), ScenarioKind::Bump, None);
        assert_eq!(figs.len(), 8); // 4 indices × (time, PSD); no roll on the bump
        for fig in &figs[..2] {
            let (svg, png) = write_figure(&dir, fig).unwrap();
            let text = std::fs::read_to_string(&svg).unwrap();
            assert!(text.starts_with("<svg") && text.trim_end().ends_with("</svg>"));
            // Each controller: its line and its legend mark, in its colour; the baseline
            // (first) also dashed on top, many short strokes.
            for (i, c) in COLORS[..2].iter().enumerate() {
                let stroke = format!("stroke=\"#{:02X}{:02X}{:02X}\"", c.0, c.1, c.2);
                let n = text
                    .split("<polyline")
                    .filter(|p| p.split('>').next().unwrap_or("").contains(&stroke))
                    .count();
                if i == 0 {
                    assert!(n > 10, "{n} strokes of {stroke} in {}", svg.display());
                } else {
                    assert_eq!(n, 2, "{stroke} in {}", svg.display());
                }
            }
            // The legend gives the RMS of each record.
            assert!(text.contains("passive: RMS "), "legend without RMS");
            let other = format!(
                "stroke=\"#{:02X}{:02X}{:02X}\"",
                COLORS[2].0, COLORS[2].1, COLORS[2].2
            );
            assert!(!text.contains(&other));
            let b = std::fs::read(&png).unwrap();
            assert_eq!(&b[..8], b"\x89PNG\r\n\x1a\n");
            let w = u32::from_be_bytes(b[16..20].try_into().unwrap());
            let h = u32::from_be_bytes(b[20..24].try_into().unwrap());
            assert_eq!((w, h), (1200, 700));
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
