//! `skinfit._skinfit`, the extension module of the `skinfit` Python package: numpy arrays in
//! and out of `skinfit_core::fit` / `search` / `skeleton`, and `skinfit_cli::compress` /
//! `inspect` on files. Nothing here solves anything: it converts, calls the same functions
//! the command line calls, and converts back. The Python layer (`python/skinfit/`) gives the
//! functions their signatures, defaults and docstrings; see docs/python.md.
//!
//! **The GIL, Ctrl-C and progress.** Every solver call runs on a thread of its own while the
//! calling thread, with the GIL released, waits for it in steps of [`TICK`]. At each step the
//! caller takes the GIL back for a moment: it hands the iteration records that arrived to the
//! `progress` callable (on the caller's thread) and checks for signals. A pending
//! `KeyboardInterrupt` (or an exception from `progress`) raises a flag that the solver's
//! observer reads at its next iteration; it then unwinds the solver with [`Cancelled`]
//! (`resume_unwind`, which runs no panic hook), caught where the thread started. The core
//! keeps no state outside its call, so nothing is left half-done; an output file of
//! `compress` is a temporary until it is complete, removed as it unwinds.

use nalgebra::{Matrix3, Vector3};
use numpy::{PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::{
    PyFileNotFoundError, PyKeyboardInterrupt, PyOSError, PyPermissionError, PyRuntimeError,
    PyTypeError, PyValueError,
};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use skinfit_cli::cli::ReadArgs;
use skinfit_cli::report::{phase_name, stop_name, CurveEntry};
use skinfit_cli::{BoneSearch, CompressOptions, Observer};
use skinfit_core::skeleton::{self, RefitOptions};
use skinfit_core::{
    Animation, BoneModel, BoneTransform, Bound as Budget, FitOptions, FitResult, Init,
    IterationRecord, Method, Skeleton, Skinning, Target, Weights, MAX_INFLUENCES,
};
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::time::Duration;

/// How often a waiting caller looks for signals and hands on progress.
const TICK: Duration = Duration::from_millis(50);

/// The payload a cancelled solver unwinds with.
struct Cancelled;

/// The solver thread's side of a call: records go to the caller; `cancel` stops the solver.
struct Watch {
    events: Sender<Event>,
    cancel: AtomicBool,
}

/// What the solver thread tells the waiting caller.
enum Event {
    Iteration(IterationRecord),
    /// The solver returned (or unwound): the caller need not wait out its tick.
    Done,
}

impl Watch {
    /// Called by the solver after every iteration (possibly from several threads).
    fn iteration(&self, r: &IterationRecord) {
        if self.cancel.load(Ordering::Relaxed) {
            resume_unwind(Box::new(Cancelled));
        }
        let _ = self.events.send(Event::Iteration(*r));
    }
}

impl Observer for Watch {
    fn iteration(&self, r: &IterationRecord) {
        Watch::iteration(self, r)
    }
}

/// Runs `job` on a solver thread (in a pool of `threads` threads, or rayon's global pool) with
/// the GIL released; see the module documentation.
fn run_watched<T: Send>(
    py: Python<'_>,
    progress: Option<&Bound<'_, PyAny>>,
    threads: Option<usize>,
    job: impl FnOnce(&Watch) -> T + Send,
) -> PyResult<T> {
    let pool = match threads {
        None => None,
        Some(0) => return Err(PyValueError::new_err("threads must be at least 1")),
        Some(t) => Some(
            rayon::ThreadPoolBuilder::new()
                .num_threads(t)
                .build()
                .map_err(|e| PyRuntimeError::new_err(format!("no thread pool: {e}")))?,
        ),
    };
    let (tx, rx) = mpsc::channel();
    let watch = Watch {
        events: tx,
        cancel: AtomicBool::new(false),
    };
    std::thread::scope(|scope| {
        let handle = scope.spawn(|| {
            let run = || job(&watch);
            let outcome = catch_unwind(AssertUnwindSafe(|| match &pool {
                Some(p) => p.install(run),
                None => run(),
            }));
            let _ = watch.events.send(Event::Done);
            outcome
        });
        let mut failure: Option<PyErr> = None;
        let mut rx: Receiver<Event> = rx;
        let mut finished = false;
        loop {
            let (back, events) = py.detach(move || {
                let mut events = Vec::new();
                match rx.recv_timeout(TICK) {
                    Ok(e) => events.push(e),
                    Err(RecvTimeoutError::Timeout | RecvTimeoutError::Disconnected) => {}
                }
                events.extend(rx.try_iter());
                (rx, events)
            });
            rx = back;
            let mut batch = Vec::with_capacity(events.len());
            for e in events {
                match e {
                    Event::Iteration(r) => batch.push(r),
                    Event::Done => finished = true,
                }
            }
            if failure.is_none() {
                if let Some(cb) = progress {
                    for r in &batch {
                        if let Err(e) = record_dict(py, r).and_then(|d| cb.call1((d,))) {
                            failure = Some(e);
                            break;
                        }
                    }
                }
            }
            if failure.is_none() {
                if let Err(e) = py.check_signals() {
                    failure = Some(e);
                }
            }
            if failure.is_some() {
                watch.cancel.store(true, Ordering::Relaxed);
            }
            if finished {
                break;
            }
        }
        let joined = py.detach(|| handle.join());
        let outcome = match joined {
            Ok(outcome) => outcome,
            Err(payload) => resume_unwind(payload),
        };
        match (outcome, failure) {
            (Ok(_), Some(e)) => Err(e),
            (Ok(v), None) => Ok(v),
            (Err(payload), failure) if payload.is::<Cancelled>() => {
                Err(failure
                    .unwrap_or_else(|| PyKeyboardInterrupt::new_err("the fit was cancelled")))
            }
            (Err(payload), _) => resume_unwind(payload),
        }
    })
}

/// An iteration record as a dict.
fn record_dict<'py>(py: Python<'py>, r: &IterationRecord) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("phase", phase_name(r.phase))?;
    d.set_item("iteration", r.iteration)?;
    d.set_item("sq_error", r.sq_error)?;
    d.set_item("erms", r.erms)?;
    d.set_item("objective", r.objective)?;
    d.set_item("decrease", r.decrease)?;
    Ok(d)
}

// ---------------------------------------------------------------------------------------------
// errors

fn value_error(message: impl Into<String>) -> PyErr {
    PyValueError::new_err(message.into())
}

/// A core error: bad animation or options are `ValueError`, a solver failure `RuntimeError`.
fn core_error(e: skinfit_core::Error) -> PyErr {
    match e {
        skinfit_core::Error::Solver(_) => PyRuntimeError::new_err(e.to_string()),
        other => value_error(other.to_string()),
    }
}

/// A pipeline error with the command line's one-line message (option names as the library
/// spells them): files that cannot be read or written are `OSError` (`FileNotFoundError`,
/// `PermissionError` where they are), bad input or options `ValueError`, bugs `RuntimeError`.
fn cli_error(e: skinfit_cli::Error) -> PyErr {
    use skinfit_cli::Error as E;
    let message = e.to_string();
    match &e {
        E::Io { source, .. } => match source.kind() {
            std::io::ErrorKind::NotFound => PyFileNotFoundError::new_err(message),
            std::io::ErrorKind::PermissionDenied => PyPermissionError::new_err(message),
            _ => PyOSError::new_err(message),
        },
        E::Fit(inner) => core_error(inner.clone()),
        E::Internal(_) => PyRuntimeError::new_err(message),
        E::Input { .. } | E::Usage(_) | E::OverMemory { .. } => value_error(message),
    }
}

// ---------------------------------------------------------------------------------------------
// arrays in

/// `obj` as a C-contiguous array of `dtype` (copied only if it is not one already).
fn contiguous<'py, T: numpy::Element>(
    py: Python<'py>,
    obj: &Bound<'py, PyAny>,
    what: &str,
    dtype: &str,
) -> PyResult<Bound<'py, PyArrayDyn<T>>> {
    let np = py.import("numpy")?;
    let arr = np
        .call_method1("ascontiguousarray", (obj, dtype))
        .map_err(|e| value_error(format!("{what} is not an array of numbers: {e}")))?;
    Ok(arr.cast_into::<PyArrayDyn<T>>()?)
}

fn shape_text(shape: &[usize]) -> String {
    let parts: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    if parts.len() == 1 {
        format!("({},)", parts[0])
    } else {
        format!("({})", parts.join(", "))
    }
}

/// The animation of `rest` (N, 3) and `frames` (P, N, 3), with optional `triangles` (T, 3).
fn animation(
    py: Python<'_>,
    rest: &Bound<'_, PyAny>,
    frames: &Bound<'_, PyAny>,
    triangles: Option<&Bound<'_, PyAny>>,
) -> PyResult<Animation> {
    let rest = contiguous::<f64>(py, rest, "rest", "float64")?;
    let shape = rest.shape().to_vec();
    if shape.len() != 2 || shape[1] != 3 {
        return Err(value_error(format!(
            "rest must be an (N, 3) array, got shape {}",
            shape_text(&shape)
        )));
    }
    let n = shape[0];
    let frames = contiguous::<f32>(py, frames, "frames", "float32")?;
    let fshape = frames.shape().to_vec();
    if fshape.len() != 3 || fshape[2] != 3 || fshape[1] != n {
        return Err(value_error(format!(
            "frames must be a (P, N, 3) array with N = {n} (rest's vertices), got shape {}",
            shape_text(&fshape)
        )));
    }
    let p = fshape[0];
    let rest_ro = rest.readonly();
    let rest_values = rest_ro.as_slice()?;
    let rest: Vec<Vector3<f64>> = rest_values
        .chunks_exact(3)
        .map(|c| Vector3::new(c[0], c[1], c[2]))
        .collect();
    let frames_ro = frames.readonly();
    let frames: Vec<[f32; 3]> = frames_ro
        .as_slice()?
        .chunks_exact(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect();
    let triangles = match triangles {
        None => Vec::new(),
        Some(t) => {
            let t = contiguous::<i64>(py, t, "triangles", "int64")?;
            let tshape = t.shape().to_vec();
            if tshape.len() != 2 || tshape[1] != 3 {
                return Err(value_error(format!(
                    "triangles must be a (T, 3) array of vertex indices, got shape {}",
                    shape_text(&tshape)
                )));
            }
            let ro = t.readonly();
            let mut out = Vec::with_capacity(tshape[0]);
            for c in ro.as_slice()?.chunks_exact(3) {
                let mut tri = [0u32; 3];
                for (slot, &i) in tri.iter_mut().zip(c) {
                    *slot = u32::try_from(i).map_err(|_| {
                        value_error(format!(
                            "triangle [{}, {}, {}] has a negative or too large index",
                            c[0], c[1], c[2]
                        ))
                    })?;
                }
                out.push(tri);
            }
            out
        }
    };
    let clips = Animation::single_clip("animation", p, 24.0);
    Animation::new(rest, frames, clips, triangles).map_err(core_error)
}

// ---------------------------------------------------------------------------------------------
// options

fn whole(name: &str, v: &Bound<'_, PyAny>) -> PyResult<usize> {
    if v.is_instance_of::<pyo3::types::PyBool>() {
        return Err(value_error(format!(
            "invalid option {name}: expected a whole number, got {v}"
        )));
    }
    v.extract::<usize>().map_err(|_| {
        value_error(format!(
            "invalid option {name}: expected a whole number ≥ 0, got {}",
            v.repr().map(|r| r.to_string()).unwrap_or_default()
        ))
    })
}

fn real(name: &str, v: &Bound<'_, PyAny>) -> PyResult<f64> {
    v.extract::<f64>().map_err(|_| {
        value_error(format!(
            "invalid option {name}: expected a number, got {}",
            v.repr().map(|r| r.to_string()).unwrap_or_default()
        ))
    })
}

fn flag(name: &str, v: &Bound<'_, PyAny>) -> PyResult<bool> {
    v.extract::<bool>()
        .map_err(|_| value_error(format!("invalid option {name}: expected True or False")))
}

fn choice<T: Copy>(name: &str, v: &Bound<'_, PyAny>, choices: &[(&str, T)]) -> PyResult<T> {
    let names = || {
        choices
            .iter()
            .map(|(n, _)| format!("'{n}'"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let text: String = v.extract().map_err(|_| {
        value_error(format!(
            "invalid option {name}: expected one of {}",
            names()
        ))
    })?;
    let key = text.replace('_', "-").to_lowercase();
    choices
        .iter()
        .find(|(n, _)| *n == key)
        .map(|&(_, t)| t)
        .ok_or_else(|| {
            value_error(format!(
                "invalid option {name}: '{text}' is not one of {}",
                names()
            ))
        })
}

/// Sets the `FitOptions` field `name` (the L-BFGS ones as `lbfgs_ftol`, …); false if `name`
/// is not one.
fn set_fit_option(o: &mut FitOptions, name: &str, v: &Bound<'_, PyAny>) -> PyResult<bool> {
    match name {
        "bones" => o.bones = whole(name, v)?,
        "max_influences" => o.max_influences = whole(name, v)?,
        "init" => {
            o.init = choice(
                name,
                v,
                &[
                    ("auto", Init::Auto),
                    ("random-weights", Init::RandomWeights),
                    ("given-bones", Init::GivenBones),
                    ("given-weights", Init::GivenWeights),
                ],
            )?
        }
        "bone_model" => {
            o.bone_model = choice(
                name,
                v,
                &[("rigid", BoneModel::Rigid), ("affine", BoneModel::Affine)],
            )?
        }
        "method" => {
            o.method = choice(
                name,
                v,
                &[
                    ("reduced", Method::Reduced),
                    ("linear", Method::Linear),
                    ("lbfgs", Method::Lbfgs),
                    ("both", Method::Both),
                ],
            )?
        }
        "iterations" => o.iterations = whole(name, v)?,
        "tolerance" => o.tolerance = real(name, v)?,
        "patience" => o.patience = whole(name, v)?,
        "reduced_tolerance" => o.reduced_tolerance = real(name, v)?,
        "basis_tolerance" => o.basis_tolerance = real(name, v)?,
        "swap_stage" => o.swap_stage = flag(name, v)?,
        "relocations" => o.relocations = whole(name, v)?,
        "prune" => o.prune = real(name, v)?,
        "prune_sample_vertices" => o.prune_sample_vertices = whole(name, v)?,
        "prune_sample_frames" => o.prune_sample_frames = whole(name, v)?,
        "trades" => o.trades = whole(name, v)?,
        "trade_bones" => o.trade_bones = whole(name, v)?,
        "trade_gain" => o.trade_gain = real(name, v)?,
        "splits" => o.splits = whole(name, v)?,
        "restarts" => o.restarts = whole(name, v)?,
        "seed" => {
            o.seed = v.extract::<u64>().map_err(|_| {
                value_error(format!(
                    "invalid option seed: expected a whole number ≥ 0, got {v}"
                ))
            })?
        }
        "smooth" => o.smooth = real(name, v)?,
        "lbfgs_ftol" => o.lbfgs.ftol = real(name, v)?,
        "lbfgs_lambda" => o.lbfgs.lambda = real(name, v)?,
        "lbfgs_max_iterations" => o.lbfgs.max_iterations = whole(name, v)? as u64,
        "lbfgs_memory" => o.lbfgs.memory = whole(name, v)?,
        _ => return Ok(false),
    }
    Ok(true)
}

/// The options of a call besides the fit's: what `fit`, `search` and `compress` take.
#[derive(Default)]
struct CallOptions {
    fit: FitOptions,
    threads: Option<usize>,
    skeleton: Option<RefitOptions>,
    max_error: Option<(Budget, String)>,
    max_distance: Option<(Budget, String)>,
    max_bones: usize,
    read: ReadArgs,
    force: bool,
    keep_skeleton: bool,
}

/// A search bound: a number (model units) or text as the command line takes it ("0.1%").
fn bound(name: &str, v: &Bound<'_, PyAny>) -> PyResult<(Budget, String)> {
    if let Ok(text) = v.extract::<String>() {
        let b = skinfit_cli::units::parse_bound(&text)
            .map_err(|why| value_error(format!("invalid option {name}: {why}")))?;
        return Ok((b.bound, b.text));
    }
    let x = real(name, v)?;
    if !(x.is_finite() && x > 0.0) {
        return Err(value_error(format!(
            "invalid option {name}: {x} must be greater than 0 and finite"
        )));
    }
    Ok((Budget::absolute(x), x.to_string()))
}

/// `options` (a dict of keyword arguments, `None` values meaning "the default") as a call's
/// options; `allowed` says which groups of options beyond the fit's this call takes.
fn call_options(options: &Bound<'_, PyDict>, allowed: &[&str]) -> PyResult<CallOptions> {
    let mut o = CallOptions {
        max_bones: skinfit_cli::pipeline::DEFAULT_MAX_BONES,
        ..CallOptions::default()
    };
    let mut k_given = false;
    let mut skeleton = false;
    let mut refit = RefitOptions::default();
    let group = |key: &str| -> &str {
        match key {
            "threads" => "threads",
            "skeleton" | "skeleton_iterations" | "skeleton_lbfgs_iterations" => "skeleton",
            "max_error" | "max_distance" | "max_bones" => "search",
            "clip" | "fps" | "merge" | "mesh" | "max_memory" | "force" => "files",
            "keep_skeleton" => "keep",
            _ => "",
        }
    };
    for (key, value) in options.iter() {
        let key: String = key.extract()?;
        if value.is_none() {
            continue;
        }
        if key == "max_influences" {
            k_given = true;
        }
        if set_fit_option(&mut o.fit, &key, &value)? {
            continue;
        }
        let g = group(&key);
        if g.is_empty() || !allowed.contains(&g) {
            return Err(PyTypeError::new_err(format!(
                "unexpected keyword argument '{key}'"
            )));
        }
        match key.as_str() {
            "threads" => o.threads = Some(whole(&key, &value)?),
            "skeleton" => skeleton = flag(&key, &value)?,
            "skeleton_iterations" => refit.iterations = whole(&key, &value)?,
            "skeleton_lbfgs_iterations" => refit.lbfgs_iterations = whole(&key, &value)? as u64,
            "max_error" => o.max_error = Some(bound(&key, &value)?),
            "max_distance" => o.max_distance = Some(bound(&key, &value)?),
            "max_bones" => o.max_bones = whole(&key, &value)?,
            "clip" => o.read.clip = Some(value.extract()?),
            "fps" => o.read.fps = Some(real(&key, &value)?),
            "merge" => o.read.merge = flag(&key, &value)?,
            "mesh" => o.read.mesh = Some(value.extract::<PathBuf>()?),
            "max_memory" => o.read.max_memory = Some(whole(&key, &value)? as u64),
            "force" => o.force = flag(&key, &value)?,
            "keep_skeleton" => o.keep_skeleton = flag(&key, &value)?,
            _ => unreachable!("grouped above"),
        }
    }
    // as the command line: K defaults to 4, or B when B < 4 (without keep_skeleton)
    if !k_given {
        let b = if o.keep_skeleton {
            MAX_INFLUENCES
        } else {
            o.fit.bones.max(1)
        };
        o.fit.max_influences = FitOptions::default().max_influences.min(b);
    }
    o.skeleton = skeleton.then_some(refit);
    Ok(o)
}

impl CallOptions {
    fn target(&self) -> Option<BoneSearch> {
        if self.max_error.is_none() && self.max_distance.is_none() {
            return None;
        }
        let described = [
            ("max_error", &self.max_error),
            ("max_distance", &self.max_distance),
        ]
        .iter()
        .filter_map(|(n, b)| b.as_ref().map(|(_, t)| format!("{n}={t}")))
        .collect::<Vec<_>>()
        .join(" ");
        Some(BoneSearch {
            target: Target {
                rms: self.max_error.as_ref().map(|b| b.0),
                max_distance: self.max_distance.as_ref().map(|b| b.0),
            },
            max_bones: self.max_bones,
            described,
        })
    }
}

// ---------------------------------------------------------------------------------------------
// the result

/// A fitted LBS model and how the solver got there (see `skinfit.Fit` in the stubs).
#[pyclass(module = "skinfit", name = "Fit", frozen, get_all)]
struct PyFit {
    weights: Py<PyAny>,
    indices: Py<PyAny>,
    transforms: Py<PyAny>,
    bones: usize,
    max_influences: usize,
    erms: f64,
    disper: f64,
    max_avg_dist: f64,
    rms: f64,
    max: f64,
    erms_diag: f64,
    diag: f64,
    history: Py<PyList>,
    stops: Py<PyList>,
    stop: String,
    parents: Option<Py<PyAny>>,
    joints: Option<Py<PyAny>>,
    met: Option<bool>,
    curve: Option<Py<PyAny>>,
}

#[pymethods]
impl PyFit {
    /// The bone transforms as (P, B, 4, 4) homogeneous matrices (last row 0 0 0 1).
    fn transforms_4x4<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let t = self.transforms.bind(py);
        let shape: (usize, usize, usize, usize) = t.getattr("shape")?.extract()?;
        let np = py.import("numpy")?;
        let out = np.call_method1("zeros", ((shape.0, shape.1, 4, 4),))?;
        let slice = pyo3::types::PySlice::new(py, 0, 3, 1);
        let ellipsis = py.Ellipsis();
        out.set_item((ellipsis, slice, pyo3::types::PySlice::full(py)), t)?;
        out.set_item((py.Ellipsis(), 3, 3), 1.0)?;
        Ok(out)
    }

    /// The model's positions of `rest`'s vertices in every frame, (P, N, 3) float64.
    fn reconstruct<'py>(
        &self,
        py: Python<'py>,
        rest: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        reconstruct(
            py,
            rest,
            self.weights.bind(py),
            self.indices.bind(py),
            self.transforms.bind(py),
        )
    }

    fn __repr__(&self) -> String {
        format!(
            "<skinfit.Fit bones={} max_influences={} erms={:.6} rms={:.6e} max={:.6e} stop={:?}>",
            self.bones, self.max_influences, self.erms, self.rms, self.max, self.stop
        )
    }
}

fn to_numpy<'py, T: numpy::Element>(
    py: Python<'py>,
    values: Vec<T>,
    shape: &[usize],
) -> PyResult<Py<PyAny>> {
    let flat = numpy::PyArray1::from_vec(py, values);
    Ok(flat.reshape(shape.to_vec())?.into_any().unbind())
}

/// A fit (and its skeleton, if one) as a `Fit`.
fn py_fit(
    py: Python<'_>,
    anim: &Animation,
    fitted: &FitResult,
    skeleton: Option<&Skeleton>,
    search: Option<(bool, Py<PyAny>)>,
) -> PyResult<PyFit> {
    let s = &fitted.skinning;
    let (n, k, b, p) = (
        anim.num_vertices(),
        s.weights.max_influences,
        s.num_bones,
        s.num_frames(),
    );
    let weights = to_numpy(py, s.weights.values.clone(), &[n, k])?;
    let indices = to_numpy(
        py,
        s.weights.bones.iter().map(|&i| i as i32).collect(),
        &[n, k],
    )?;
    let mut t = Vec::with_capacity(p * b * 12);
    for bt in &s.transforms {
        for r in 0..3 {
            t.extend_from_slice(&[bt.m[(r, 0)], bt.m[(r, 1)], bt.m[(r, 2)], bt.t[r]]);
        }
    }
    let transforms = to_numpy(py, t, &[p, b, 3, 4])?;
    let m = skinfit_core::metrics::measure_fit(anim, s).metrics;
    let history = PyList::empty(py);
    for r in &fitted.history {
        history.append(record_dict(py, r)?)?;
    }
    let stops = PyList::empty(py);
    for (phase, stop) in &fitted.stops {
        stops.append((phase_name(*phase), stop_name(*stop)))?;
    }
    let stop = fitted
        .stops
        .last()
        .map(|(_, s)| stop_name(*s).to_string())
        .unwrap_or_default();
    let (parents, joints) = match skeleton {
        None => (None, None),
        Some(sk) => (
            Some(to_numpy(
                py,
                sk.parents
                    .iter()
                    .map(|p| p.map_or(-1, |i| i as i64))
                    .collect(),
                &[b],
            )?),
            Some(to_numpy(
                py,
                sk.joints.iter().flat_map(|j| [j.x, j.y, j.z]).collect(),
                &[b, 3],
            )?),
        ),
    };
    let (met, curve) = match search {
        None => (None, None),
        Some((met, curve)) => (Some(met), Some(curve)),
    };
    Ok(PyFit {
        weights,
        indices,
        transforms,
        bones: b,
        max_influences: k,
        erms: m.erms,
        disper: m.disper,
        max_avg_dist: m.max_avg_dist,
        rms: m.rms,
        max: m.max,
        erms_diag: m.erms_diag,
        diag: m.diag,
        history: history.unbind(),
        stops: stops.unbind(),
        stop,
        parents,
        joints,
        met,
        curve,
    })
}

/// Rust data that serialises to JSON, as Python objects (through `json.loads`).
fn json_to_py<'py>(py: Python<'py>, value: &impl serde::Serialize) -> PyResult<Bound<'py, PyAny>> {
    let text = serde_json::to_string(value)
        .map_err(|e| PyRuntimeError::new_err(format!("internal error: {e}")))?;
    py.import("json")?.call_method1("loads", (text,))
}

// ---------------------------------------------------------------------------------------------
// the functions

/// What one solve gives: the fit, its skeleton, and for a search whether it met the target
/// and the visited curve.
type Solved = (FitResult, Option<Skeleton>, Option<(bool, Vec<CurveEntry>)>);

/// The free fit, or the search, then the skeleton if asked for: what `pipeline::compress` does
/// for one group, on arrays.
fn solve(
    anim: &Animation,
    o: &CallOptions,
    search: Option<&BoneSearch>,
    watch: &Watch,
) -> skinfit_core::error::Result<Solved> {
    let fit_opts = o.fit.clone();
    if o.skeleton.is_some() && fit_opts.bone_model == BoneModel::Affine {
        return Err(skinfit_core::Error::InvalidOption {
            name: "skeleton",
            reason:
                "a skeleton needs rigid bones (a rig turns its joints): drop bone_model='affine'"
                    .into(),
        });
    }
    let observe = |r: &IterationRecord| watch.iteration(r);
    let (mut fitted, searched) = match search {
        None => (skinfit_core::fit(anim, &fit_opts, None, &observe)?, None),
        Some(s) => {
            let found = skinfit_core::search(anim, &fit_opts, &s.target, s.max_bones, &observe)?;
            let curve = found.curve.iter().map(CurveEntry::from).collect();
            (found.fit, Some((found.met, curve)))
        }
    };
    let rig = match &o.skeleton {
        None => None,
        Some(refit) => {
            let mut records = Vec::new();
            let (s, sk, stops) =
                skeleton::rig(anim, fitted.skinning, &fit_opts, None, refit, &mut |r| {
                    watch.iteration(&r);
                    records.push(r);
                })?;
            fitted.skinning = s;
            fitted.history.extend(records);
            fitted.stops.extend(stops);
            Some(sk)
        }
    };
    Ok((fitted, rig, searched))
}

fn options_of<'py>(py: Python<'py>, options: Option<&Bound<'py, PyDict>>) -> Bound<'py, PyDict> {
    options.cloned().unwrap_or_else(|| PyDict::new(py))
}

/// Fits an LBS model to `rest` (N, 3) and `frames` (P, N, 3); see `skinfit.fit`.
#[pyfunction]
#[pyo3(signature = (rest, frames, triangles=None, options=None, progress=None))]
fn fit(
    py: Python<'_>,
    rest: &Bound<'_, PyAny>,
    frames: &Bound<'_, PyAny>,
    triangles: Option<&Bound<'_, PyAny>>,
    options: Option<&Bound<'_, PyDict>>,
    progress: Option<&Bound<'_, PyAny>>,
) -> PyResult<PyFit> {
    let o = call_options(&options_of(py, options), &["threads", "skeleton"])?;
    let anim = animation(py, rest, frames, triangles)?;
    let (fitted, rig, _) =
        run_watched(py, progress, o.threads, |w| solve(&anim, &o, None, w))?.map_err(core_error)?;
    py_fit(py, &anim, &fitted, rig.as_ref(), None)
}

/// The fewest bones that meet an error target; see `skinfit.search`.
#[pyfunction]
#[pyo3(signature = (rest, frames, triangles=None, options=None, progress=None))]
fn search(
    py: Python<'_>,
    rest: &Bound<'_, PyAny>,
    frames: &Bound<'_, PyAny>,
    triangles: Option<&Bound<'_, PyAny>>,
    options: Option<&Bound<'_, PyDict>>,
    progress: Option<&Bound<'_, PyAny>>,
) -> PyResult<PyFit> {
    let o = call_options(&options_of(py, options), &["threads", "skeleton", "search"])?;
    let target = o
        .target()
        .ok_or_else(|| value_error("a search needs max_error or max_distance"))?;
    let anim = animation(py, rest, frames, triangles)?;
    let (fitted, rig, searched) = run_watched(py, progress, o.threads, |w| {
        solve(&anim, &o, Some(&target), w)
    })?
    .map_err(core_error)?;
    let (met, curve) = searched.unwrap_or_default();
    let curve = json_to_py(py, &curve)?.unbind();
    py_fit(py, &anim, &fitted, rig.as_ref(), Some((met, curve)))
}

/// Positions (P, N, 3) of the model `weights`/`indices` (N, K), `transforms` (P, B, 3, 4) or
/// (P, B, 4, 4) applied to `rest` (N, 3); see `skinfit.reconstruct`.
#[pyfunction]
fn reconstruct<'py>(
    py: Python<'py>,
    rest: &Bound<'py, PyAny>,
    weights: &Bound<'py, PyAny>,
    indices: &Bound<'py, PyAny>,
    transforms: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyAny>> {
    let rest = contiguous::<f64>(py, rest, "rest", "float64")?;
    let rshape = rest.shape().to_vec();
    if rshape.len() != 2 || rshape[1] != 3 {
        return Err(value_error(format!(
            "rest must be an (N, 3) array, got shape {}",
            shape_text(&rshape)
        )));
    }
    let n = rshape[0];
    let weights = contiguous::<f64>(py, weights, "weights", "float64")?;
    let indices = contiguous::<i64>(py, indices, "indices", "int64")?;
    let wshape = weights.shape().to_vec();
    if wshape.len() != 2 || wshape[0] != n || wshape[1] == 0 {
        return Err(value_error(format!(
            "weights must be an (N, K) array with N = {n} (rest's vertices), got shape {}",
            shape_text(&wshape)
        )));
    }
    if indices.shape() != wshape.as_slice() {
        return Err(value_error(format!(
            "indices must have the shape of weights {}, got {}",
            shape_text(&wshape),
            shape_text(indices.shape())
        )));
    }
    let transforms = contiguous::<f64>(py, transforms, "transforms", "float64")?;
    let tshape = transforms.shape().to_vec();
    if tshape.len() != 4 || tshape[3] != 4 || !(tshape[2] == 3 || tshape[2] == 4) {
        return Err(value_error(format!(
            "transforms must be a (P, B, 3, 4) or (P, B, 4, 4) array, got shape {}",
            shape_text(&tshape)
        )));
    }
    let (p, b, rows) = (tshape[0], tshape[1], tshape[2]);
    let k = wshape[1];
    let w_ro = weights.readonly();
    let i_ro = indices.readonly();
    let t_ro = transforms.readonly();
    let r_ro = rest.readonly();
    let values = w_ro.as_slice()?.to_vec();
    if let Some(i) = values.iter().position(|w| !w.is_finite()) {
        return Err(value_error(format!(
            "weight {} of vertex {} is not finite",
            i % k,
            i / k
        )));
    }
    let mut bones = Vec::with_capacity(n * k);
    for (j, &i) in i_ro.as_slice()?.iter().enumerate() {
        if i < 0 || i as usize >= b {
            return Err(value_error(format!(
                "index {i} of vertex {} is not a bone (there are {b})",
                j / k
            )));
        }
        bones.push(i as u32);
    }
    let tvals = t_ro.as_slice()?;
    let stride = rows * 4;
    let transforms: Vec<BoneTransform> = tvals
        .chunks_exact(stride)
        .map(|c| {
            BoneTransform::new(
                Matrix3::new(c[0], c[1], c[2], c[4], c[5], c[6], c[8], c[9], c[10]),
                Vector3::new(c[3], c[7], c[11]),
            )
        })
        .collect();
    let rest: Vec<Vector3<f64>> = r_ro
        .as_slice()?
        .chunks_exact(3)
        .map(|c| Vector3::new(c[0], c[1], c[2]))
        .collect();
    let model = Skinning {
        num_bones: b,
        transforms,
        weights: Weights {
            max_influences: k,
            bones,
            values,
        },
    };
    let out = py.detach(|| {
        use rayon::prelude::*;
        let mut out = vec![0.0f64; p * n * 3];
        out.par_chunks_mut((n * 3).max(1))
            .enumerate()
            .for_each(|(f, chunk)| {
                let mut deformed = vec![Vector3::zeros(); n];
                model.deform_frame(f, &rest, &mut deformed);
                for (o, v) in chunk.chunks_exact_mut(3).zip(&deformed) {
                    o.copy_from_slice(&[v.x, v.y, v.z]);
                }
            });
        out
    });
    Ok(to_numpy(py, out, &[p, n, 3])?.into_bound(py))
}

/// The pipeline on files, as `skinfit compress`; returns the report (JSON text).
#[pyfunction]
#[pyo3(signature = (inputs, output, options=None, progress=None))]
fn compress<'py>(
    py: Python<'py>,
    inputs: Vec<PathBuf>,
    output: PathBuf,
    options: Option<&Bound<'py, PyDict>>,
    progress: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    let o = call_options(
        &options_of(py, options),
        &["threads", "skeleton", "search", "files", "keep"],
    )?;
    let opts = CompressOptions {
        fit: o.fit.clone(),
        read: o.read.read_options(),
        force: o.force,
        search: o.target(),
        skeleton: o.skeleton,
        keep_skeleton: o.keep_skeleton,
    };
    let done = run_watched(py, progress, o.threads, |w| {
        skinfit_cli::compress(&inputs, &output, &opts, w)
    })?
    .map_err(cli_error)?;
    json_to_py(py, &done.report)
}

/// What an input holds, as `skinfit inspect` prints it.
#[pyfunction]
#[pyo3(signature = (path, options=None))]
fn inspect(py: Python<'_>, path: PathBuf, options: Option<&Bound<'_, PyDict>>) -> PyResult<String> {
    let options = options_of(py, options).copy()?;
    let bones = match options.get_item("bones")? {
        Some(b) if !b.is_none() => whole("bones", &b)?,
        _ => FitOptions::default().bones,
    };
    options.del_item("bones").ok();
    let o = call_options(&options, &["files"])?;
    let read = o.read.read_options();
    py.detach(|| skinfit_cli::inspect::inspect(&path, &read, bones))
        .map_err(cli_error)
}

/// The defaults of every option, by its Python name: the fit options as a report names them
/// ([`skinfit_cli::report::options_of`] of `FitOptions::default()`) and the pipeline's. The
/// Python signatures are tested against these.
#[pyfunction]
fn defaults(py: Python<'_>) -> PyResult<Bound<'_, PyAny>> {
    let mut d = skinfit_cli::report::options_of(&FitOptions::default());
    let refit = RefitOptions::default();
    d.insert(
        "max_bones".into(),
        skinfit_cli::pipeline::DEFAULT_MAX_BONES.into(),
    );
    d.insert("skeleton_iterations".into(), refit.iterations.into());
    d.insert(
        "skeleton_lbfgs_iterations".into(),
        refit.lbfgs_iterations.into(),
    );
    json_to_py(py, &d)
}

#[pymodule]
fn _skinfit(m: &Bound<'_, PyModule>) -> PyResult<()> {
    // the core's stages (prunings, trades, splits, relocations) as `logging` records at INFO;
    // uncached, so a level set after import holds (a fit logs a few dozen at most)
    let stages = pyo3_log::Logger::new(m.py(), pyo3_log::Caching::Nothing)?;
    // a second import (another interpreter) finds the logger installed: that one serves
    let _ = stages.install();
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<PyFit>()?;
    m.add_function(wrap_pyfunction!(fit, m)?)?;
    m.add_function(wrap_pyfunction!(search, m)?)?;
    m.add_function(wrap_pyfunction!(reconstruct, m)?)?;
    m.add_function(wrap_pyfunction!(compress, m)?)?;
    m.add_function(wrap_pyfunction!(inspect, m)?)?;
    m.add_function(wrap_pyfunction!(defaults, m)?)?;
    Ok(())
}
