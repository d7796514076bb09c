//! `hmas._hmas`: the native core of the `hmas` Python package. It holds one evaluator built
//! from a run configuration (`hmas_runconfig`, the same layering and validation as the
//! executable) and evaluates batches of weight sets on a rayon pool with the GIL released. The
//! Python layer (`python/hmas/__init__.py`) turns dictionaries and lists into the arrays this
//! module takes, and the status codes into names.
//!
//! Nothing here panics across the FFI: every Rust panic is caught and raised as a
//! `RuntimeError`, every bad input as a `ValueError` that names it.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;

use faer::Mat;
use hmas_model::comfort::COMFORT_NAMES;
use hmas_model::config::{Knob, N_COMFORT, N_OUT};
use hmas_model::control::Weights;
use hmas_model::evaluator::{Evaluator, Outcome, Status};
use hmas_model::margins::{LoopMargins, Margin, VEHICLE_ALPHA};
use hmas_model::model::{CONTROL_NAMES, DISTURBANCE_NAMES, OUTPUT_NAMES};
use hmas_model::objectives::ObjectiveSpec;
use hmas_runconfig::RunConfig;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use rayon::prelude::*;

/// The number of weights: q1..q11, r1..r4.
const N_W: usize = 15;

/// The names of the weight columns, for error messages.
fn weight_name(j: usize) -> String {
    if j < 11 {
        format!("q{}", j + 1)
    } else {
        format!("r{}", j - 10)
    }
}

/// Runs `f`, turning a panic into a `RuntimeError` instead of unwinding into Python.
fn guarded<T>(what: &str, f: impl FnOnce() -> T) -> PyResult<T> {
    catch_unwind(AssertUnwindSafe(f)).map_err(|p| {
        let msg = p
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| p.downcast_ref::<&str>().map(|s| (*s).to_owned()))
            .unwrap_or_else(|| "unknown panic".into());
        PyRuntimeError::new_err(format!(
            "hmas: internal error in {what} (a bug: please report it with the weights and the \
             config): {msg}"
        ))
    })
}

/// A rayon pool of `threads` threads for one call: concurrent calls from several Python
/// threads each get their own, so that they run at the same time (a shared pool would queue
/// one call's batch behind the other's).
fn pool(threads: usize) -> PyResult<rayon::ThreadPool> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .thread_name(|i| format!("hmas-eval-{i}"))
        .build()
        .map_err(|e| PyRuntimeError::new_err(format!("cannot start {threads} threads: {e}")))
}

/// The weights `q` (11) and `r` (4) as one weight set; the error names the bad entry.
fn weights_of(q: &[f64], r: &[f64]) -> PyResult<Weights> {
    if q.len() != 11 || r.len() != 4 {
        return Err(PyValueError::new_err(format!(
            "weights: q has {} values and r {}, expected 11 and 4 (q1..q11 on z̈_s, e1..e4, \
             F_d1..F_d4, φ̈, θ̈; r1..r4 on the four forces)",
            q.len(),
            r.len()
        )));
    }
    let mut w = [0.0; N_W];
    for (j, x) in q.iter().chain(r).enumerate() {
        if !(x.is_finite() && *x > 0.0) {
            return Err(PyValueError::new_err(format!(
                "weights: {} = {x} must be a finite number > 0",
                weight_name(j)
            )));
        }
        w[j] = *x;
    }
    Ok(w)
}

fn mat_array<'py>(py: Python<'py>, m: &Mat<f64>) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_fn((m.nrows(), m.ncols()), |(i, j)| m[(i, j)]).into_pyarray(py)
}

fn rows_array<'py, const N: usize>(
    py: Python<'py>,
    rows: impl ExactSizeIterator<Item = [f64; N]>,
) -> Bound<'py, PyArray2<f64>> {
    let n = rows.len();
    let flat: Vec<f64> = rows.flatten().collect();
    Array2::from_shape_vec((n, N), flat)
        .expect("n rows of N")
        .into_pyarray(py)
}

fn margin_dict<'py>(py: Python<'py>, m: &Margin) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("alpha", m.alpha)?;
    // An infinite gain margin is +inf.
    d.set_item("gm_db", m.gm_db().unwrap_or(f64::INFINITY))?;
    d.set_item("pm_deg", m.pm_deg())?;
    d.set_item("f_hz", m.f_hz)?;
    Ok(d)
}

fn loop_dict<'py>(
    py: Python<'py>,
    l: &LoopMargins,
    names: &[String],
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("stable", l.stable)?;
    d.set_item("stability", l.stability)?;
    d.set_item("multiloop", margin_dict(py, &l.margins.multiloop)?)?;
    d.set_item("unstructured", margin_dict(py, &l.margins.unstructured)?)?;
    let loops = PyList::empty(py);
    for (i, m) in l.margins.loops.iter().enumerate() {
        let v = margin_dict(py, m)?;
        if let Some(n) = names.get(i) {
            v.set_item("channel", n)?;
        }
        loops.append(v)?;
    }
    d.set_item("loops", loops)?;
    Ok(d)
}

/// One evaluator of a run configuration.
#[pyclass(module = "hmas._hmas", frozen)]
struct Core {
    run: RunConfig,
    ev: Evaluator,
    spec: ObjectiveSpec,
}

impl Core {
    fn build(run: RunConfig, allow_implausible: bool) -> PyResult<Self> {
        let err = |e: String| PyValueError::new_err(e);
        run.check_plausible(allow_implausible)
            .map_err(|e| err(format!("{e:#}")))?;
        let spec = run.objective_spec().map_err(|e| err(format!("{e:#}")))?;
        let ev = guarded("building the evaluator", || {
            Evaluator::from_config(&run.model)
        })?
        .map_err(|e| err(e.to_string()))?;
        Ok(Core { run, ev, spec })
    }

    /// The points of an (n, 15 + tuned) array: the weights and the tuned knobs' values (the
    /// config's own where the array has no column for them).
    fn points(&self, w: &PyReadonlyArray2<'_, f64>) -> PyResult<Vec<(Weights, [f64; 2])>> {
        let tune = &self.run.model.sensing.tune;
        let shape = w.shape();
        let cols = shape[1];
        if cols != N_W && cols != N_W + tune.len() {
            let tuned = if tune.is_empty() {
                String::new()
            } else {
                format!(
                    " or {} (then the tuned {})",
                    N_W + tune.len(),
                    tune.iter().map(|k| k.name()).collect::<Vec<_>>().join(", ")
                )
            };
            return Err(PyValueError::new_err(format!(
                "W has shape ({}, {cols}): expected (n, 15){tuned} columns, q1..q11 then r1..r4 \
                 (one weight set per row)",
                shape[0]
            )));
        }
        let a = w.as_array();
        let mut out = Vec::with_capacity(shape[0]);
        for (i, row) in a.rows().into_iter().enumerate() {
            let mut wt = [0.0; N_W];
            for (j, x) in row.iter().take(N_W).enumerate() {
                if !(x.is_finite() && *x > 0.0) {
                    return Err(PyValueError::new_err(format!(
                        "W[{i}, {j}] ({}) = {x}: every weight must be a finite number > 0",
                        weight_name(j)
                    )));
                }
                wt[j] = *x;
            }
            let mut extra = [f64::NAN; 2];
            for (j, k) in tune.iter().enumerate() {
                let v = if cols > N_W {
                    row[N_W + j]
                } else {
                    self.run.model.sensing.knob(*k)
                };
                if !(v.is_finite() && v > 0.0) {
                    return Err(PyValueError::new_err(format!(
                        "W[{i}, {}] (the tuned {}) = {v} must be a finite number > 0",
                        N_W + j,
                        k.name()
                    )));
                }
                extra[j] = v;
            }
            out.push((wt, extra));
        }
        Ok(out)
    }

    fn design(
        &self,
        q: Vec<f64>,
        r: Vec<f64>,
    ) -> PyResult<(Weights, hmas_model::riccati::CareSolution)> {
        let w = weights_of(&q, &r)?;
        let sol = guarded("the Riccati solve", || self.ev.lqr(&w))?.map_err(|e| {
            PyValueError::new_err(format!(
                "the Riccati solve failed for these weights (no checked stabilising \
                 solution): {e}"
            ))
        })?;
        Ok((w, sol))
    }
}

#[pymethods]
impl Core {
    /// From a TOML text (None: the embedded defaults).
    #[staticmethod]
    #[pyo3(signature = (text=None, allow_implausible=false))]
    fn from_text(text: Option<&str>, allow_implausible: bool) -> PyResult<Self> {
        let run = match text {
            None => RunConfig::default(),
            Some(t) => {
                RunConfig::from_toml_str(t).map_err(|e| PyValueError::new_err(format!("{e:#}")))?
            }
        };
        Self::build(run, allow_implausible)
    }

    /// From a file; the error names it.
    #[staticmethod]
    #[pyo3(signature = (path, allow_implausible=false))]
    fn from_path(path: &str, allow_implausible: bool) -> PyResult<Self> {
        let run = RunConfig::load(Path::new(path))
            .map_err(|e| PyValueError::new_err(format!("{e:#}")))?;
        Self::build(run, allow_implausible)
    }

    /// The complete configuration, as `hmas config --config F` prints it (without comments).
    fn config_text(&self) -> String {
        self.run.to_toml_string()
    }

    fn index_names(&self) -> Vec<&'static str> {
        OUTPUT_NAMES.to_vec()
    }

    fn comfort_names(&self) -> Vec<&'static str> {
        COMFORT_NAMES.to_vec()
    }

    fn knob_names(&self) -> Vec<&'static str> {
        self.run
            .model
            .sensing
            .tune
            .iter()
            .map(|k: &Knob| k.name())
            .collect()
    }

    /// The passive suspension's RMS of the 11 indices, one row per operating condition.
    fn passive_rms<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        rows_array(py, self.ev.conditions.iter().map(|c| c.passive.y))
    }

    /// The caps c of the 11 indices and of the 4 ISO 2631-1 ones (inf: none).
    fn caps<'py>(&self, py: Python<'py>) -> (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>) {
        let f = &self.run.model.fitness;
        (
            f.c.to_vec().into_pyarray(py),
            f.c_comfort.to_vec().into_pyarray(py),
        )
    }

    /// The weight box [w_min, w_max] of the searches.
    fn weight_bounds(&self) -> (f64, f64) {
        (self.run.model.fitness.w_min, self.run.model.fitness.w_max)
    }

    /// `[pareto]`'s objective names and hypervolume reference point.
    fn objective_names(&self) -> Vec<String> {
        self.spec.names.clone()
    }

    fn objective_reference(&self) -> Vec<f64> {
        self.spec.reference.clone()
    }

    /// Evaluates every row of `w` on `threads` threads (0: one per core) with the GIL
    /// released; a dict of arrays, one row per weight set.
    #[pyo3(signature = (w, threads=0))]
    fn evaluate<'py>(
        &self,
        py: Python<'py>,
        w: PyReadonlyArray2<'py, f64>,
        threads: usize,
    ) -> PyResult<Bound<'py, PyDict>> {
        let points = self.points(&w)?;
        drop(w);
        let threads = if threads == 0 {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        } else {
            threads
        };
        let ev = &self.ev;
        let one = |(w, extra): &(Weights, [f64; 2])| ev.evaluate_point(w, extra);
        let outcomes: Vec<Outcome> = if threads == 1 || points.len() < 2 {
            // One thread: the calling thread itself, the GIL released.
            py.detach(|| guarded("evaluate", || points.iter().map(one).collect()))?
        } else {
            let pool = pool(threads.min(points.len()))?;
            py.detach(|| {
                guarded("evaluate", || {
                    pool.install(|| points.par_iter().map(one).collect())
                })
            })?
        };
        let d = PyDict::new(py);
        let col = |f: &dyn Fn(&Outcome) -> f64| -> Vec<f64> { outcomes.iter().map(f).collect() };
        d.set_item("h", col(&|o| o.h).into_pyarray(py))?;
        d.set_item("fitness", col(&|o| o.fitness).into_pyarray(py))?;
        d.set_item("violation", col(&|o| o.violation).into_pyarray(py))?;
        d.set_item("margin", col(&|o| o.margin).into_pyarray(py))?;
        let feasible: Vec<bool> = outcomes.iter().map(|o| o.feasible).collect();
        d.set_item("feasible", feasible.into_pyarray(py))?;
        let status: Vec<u32> = outcomes.iter().map(|o| o.status as u32).collect();
        d.set_item("status_code", status.into_pyarray(py))?;
        d.set_item(
            "rms",
            rows_array::<N_OUT>(py, outcomes.iter().map(|o| o.rms)),
        )?;
        d.set_item(
            "ratios",
            rows_array::<N_OUT>(py, outcomes.iter().map(|o| o.ratios)),
        )?;
        d.set_item(
            "force_rms",
            rows_array(py, outcomes.iter().map(|o| o.force_rms)),
        )?;
        d.set_item(
            "force_peak",
            rows_array(py, outcomes.iter().map(|o| o.force_peak)),
        )?;
        d.set_item(
            "force_rate_rms",
            rows_array(py, outcomes.iter().map(|o| o.force_rate_rms)),
        )?;
        d.set_item(
            "power_pos",
            rows_array(py, outcomes.iter().map(|o| o.power_pos)),
        )?;
        d.set_item(
            "comfort",
            rows_array::<N_COMFORT>(py, outcomes.iter().map(|o| o.comfort)),
        )?;
        d.set_item(
            "comfort_ratios",
            rows_array::<N_COMFORT>(py, outcomes.iter().map(|o| o.comfort_ratios)),
        )?;
        let m = self.spec.names.len();
        let flat: Vec<f64> = outcomes
            .iter()
            .flat_map(|o| self.spec.objectives(o))
            .collect();
        let objectives = Array2::from_shape_vec((outcomes.len(), m), flat).expect("n × m");
        d.set_item("objectives", objectives.into_pyarray(py))?;
        Ok(d)
    }

    /// The LQR design of one weight set: K, X, the closed-loop poles and the design plant.
    fn gain<'py>(&self, py: Python<'py>, q: Vec<f64>, r: Vec<f64>) -> PyResult<Bound<'py, PyDict>> {
        let (_, sol) = self.design(q, r)?;
        let p = &self.ev.plant;
        let d = PyDict::new(py);
        d.set_item("K", mat_array(py, &sol.k))?;
        d.set_item("X", mat_array(py, &sol.x))?;
        let poles: Vec<(f64, f64)> = sol.closed_loop_poles.clone();
        d.set_item("poles", poles)?;
        d.set_item("residual", sol.residual)?;
        d.set_item("A", mat_array(py, &p.a))?;
        d.set_item("B_u", mat_array(py, &p.b_u))?;
        d.set_item("B_w", mat_array(py, &p.b_w))?;
        d.set_item("C", mat_array(py, &p.c))?;
        d.set_item("D_u", mat_array(py, &p.d_u))?;
        d.set_item("D_w", mat_array(py, &p.d_w))?;
        d.set_item("state_names", p.state_names())?;
        d.set_item("control_names", CONTROL_NAMES.to_vec())?;
        d.set_item("disturbance_names", DISTURBANCE_NAMES.to_vec())?;
        d.set_item("output_names", OUTPUT_NAMES.to_vec())?;
        d.set_item("law", self.ev.law.name())?;
        Ok(d)
    }

    /// The stability margins of one weight set's gain on the design plant, by the config's
    /// law (what `hmas export` states as `margins`).
    fn margins<'py>(
        &self,
        py: Python<'py>,
        q: Vec<f64>,
        r: Vec<f64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let (_, sol) = self.design(q, r)?;
        let ev = &self.ev;
        let m = py
            .detach(|| guarded("the margins", || ev.design_margins(&sol.k)))?
            .map_err(|e| {
                PyValueError::new_err(format!("the margins could not be computed: {e}"))
            })?;
        let d = PyDict::new(py);
        let inputs: Vec<String> = CONTROL_NAMES.iter().map(|s| (*s).to_owned()).collect();
        d.set_item("input", loop_dict(py, &m.input, &inputs)?)?;
        if let Some(o) = &m.output {
            d.set_item("output", loop_dict(py, o, &m.sensors)?)?;
        }
        d.set_item("alpha", m.alpha())?;
        d.set_item("meets_vehicle_requirement", m.alpha() >= VEHICLE_ALPHA)?;
        d.set_item("law", ev.law.name())?;
        Ok(d)
    }
}

/// The names of the status codes, by code.
fn status_names() -> Vec<&'static str> {
    (0..)
        .map_while(Status::from_code)
        .map(Status::name)
        .collect()
}

/// A test hook: a panic inside the guard, on the calling thread or on a pool thread, which must
/// reach Python as a `RuntimeError` (python/tests/test_model.py).
#[pyfunction]
fn _panic_inside(py: Python<'_>, in_pool: bool) -> PyResult<()> {
    let p = pool(2)?;
    py.detach(|| {
        guarded("a test hook", || {
            if in_pool {
                p.install(|| {
                    (0..4_u32)
                        .into_par_iter()
                        .for_each(|i| assert!(i != 3, "a test panic on a pool thread"))
                });
            } else {
                panic!("a test panic on the calling thread");
            }
        })
    })
}

#[pymodule]
fn _hmas(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Core>()?;
    m.add_function(wrap_pyfunction!(_panic_inside, m)?)?;
    m.add("STATUS_NAMES", status_names())?;
    m.add("N_WEIGHTS", N_W)?;
    Ok(())
}
