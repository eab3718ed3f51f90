//! `import l0flow`: the Python binding. A thin layer over the `l0flow-cli` library — the
//! same loaders, solver drivers, in-between code and writers the command line runs — so a
//! flow made here is the CLI's flow, bit for bit, and every message is the CLI's.
//!
//! What this file adds is only what Python needs: NumPy arrays in and out, keyword
//! arguments with their defaults, Rust errors as Python exceptions, and long work run off
//! the interpreter (the GIL released) while the calling thread watches for Ctrl-C and
//! forwards progress.

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Duration;

use clap::Parser;
use numpy::prelude::*;
use numpy::{PyArray4, PyReadonlyArrayDyn, PyUntypedArray};
use pyo3::exceptions::{
    PyFileNotFoundError, PyKeyboardInterrupt, PyOSError, PyPermissionError, PyRuntimeError,
    PyTypeError, PyValueError,
};
use pyo3::prelude::*;
use pyo3::types::{PyList, PyString};

use l0flow_cli::backend::{with_backend, BackendChoice, Job};
use l0flow_cli::cmd::register::{self as reg_cmd, EventSink, ParamArgs, RegisterJob, SolveGrid};
use l0flow_cli::cmd::space as space_cmd;
use l0flow_cli::cmd::{self as cli_cmd, error as err_cmd, interpolate as interp_cmd, results};
use l0flow_cli::cmd::{Cli, Command, LoadArgs};
use l0flow_cli::output::Verbosity;
use l0flow_core::interpolate::Scheme;
use l0flow_core::io::{self as core_io, npy, FrameRange};
use l0flow_core::pipeline::Event;
use l0flow_core::resolution::{self, Measures};
use l0flow_core::{cancel, Backend, Dims, Field4, VecField4};

pyo3::create_exception!(
    l0flow,
    BackendError,
    PyRuntimeError,
    "The compute backend failed or is not there (no GPU adapter, a device lost)."
);
pyo3::create_exception!(
    l0flow,
    NumericalError,
    PyRuntimeError,
    "A solve produced NaN or diverged."
);

// ---------------------------------------------------------------------------------------
// Errors: the CLI's one-line messages, as the Python exception a user would catch.

/// Maps a library error to the exception its kind calls for; the message is the one the
/// CLI prints after `l0flow: error:`.
fn to_pyerr(e: anyhow::Error) -> PyErr {
    let msg = format!("{e:#}").replace('\n', " ");
    for cause in e.chain() {
        if let Some(le) = cause.downcast_ref::<l0flow_core::Error>() {
            return match le {
                l0flow_core::Error::Interrupted => PyKeyboardInterrupt::new_err(msg),
                l0flow_core::Error::File { problem, .. } => {
                    if problem == "no such file or folder" {
                        PyFileNotFoundError::new_err(msg)
                    } else if problem == "permission denied" {
                        PyPermissionError::new_err(msg)
                    } else {
                        PyOSError::new_err(msg)
                    }
                }
                l0flow_core::Error::Invalid(_) => PyValueError::new_err(msg),
                l0flow_core::Error::Numerical(_) => NumericalError::new_err(msg),
                l0flow_core::Error::Backend(_) => BackendError::new_err(msg),
            };
        }
        if let Some(io) = cause.downcast_ref::<std::io::Error>() {
            return match io.kind() {
                std::io::ErrorKind::NotFound => PyFileNotFoundError::new_err(msg),
                std::io::ErrorKind::PermissionDenied => PyPermissionError::new_err(msg),
                _ => PyOSError::new_err(msg),
            };
        }
    }
    // What is left are the commands' own checks of their arguments.
    PyValueError::new_err(msg)
}

fn value_err(msg: impl Into<String>) -> PyErr {
    PyValueError::new_err(msg.into())
}

// ---------------------------------------------------------------------------------------
// Inputs: an array (T, Z, Y, X) or a path the CLI reads.

/// An animation argument: a path, or an array copied into a field.
enum Anim {
    Path(PathBuf),
    Array(Field4),
}

/// `os.fspath(obj)` for str and path-like objects; None for anything else.
fn as_path(obj: &Bound<'_, PyAny>) -> PyResult<Option<PathBuf>> {
    if obj.is_instance_of::<PyString>() || obj.hasattr("__fspath__")? {
        let os = obj.py().import("os")?;
        let p: PathBuf = os.call_method1("fspath", (obj,))?.extract()?;
        return Ok(Some(p));
    }
    Ok(None)
}

/// Reads an array argument `name` as a (T, Z, Y, X) level set in cells.
fn field_from_array(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Field4> {
    let arr = obj.cast::<PyUntypedArray>().map_err(|_| {
        PyTypeError::new_err(format!(
            "{name}: expected a NumPy array (T, Z, Y, X) or a path, got {}",
            obj.get_type()
                .name()
                .map(|n| n.to_string())
                .unwrap_or_default()
        ))
    })?;
    let shape = arr.shape().to_vec();
    if shape.len() != 4 {
        return Err(value_err(format!(
            "{name}: array of shape {shape:?} is not 4D: an animation is (T, Z, Y, X)"
        )));
    }
    if shape.contains(&0) {
        return Err(value_err(format!("{name}: array shape {shape:?} is empty")));
    }
    if !arr.is_c_contiguous() {
        return Err(value_err(format!(
            "{name}: array is not C-contiguous (T, Z, Y, X): pass numpy.ascontiguousarray({name})"
        )));
    }
    let data: Vec<f32> = if let Ok(a) = obj.extract::<PyReadonlyArrayDyn<'_, f32>>() {
        a.as_slice()
            .map_err(|e| value_err(format!("{name}: {e}")))?
            .to_vec()
    } else if let Ok(a) = obj.extract::<PyReadonlyArrayDyn<'_, f64>>() {
        let s = a
            .as_slice()
            .map_err(|e| value_err(format!("{name}: {e}")))?;
        s.iter().map(|&v| v as f32).collect()
    } else {
        return Err(PyTypeError::new_err(format!(
            "{name}: array of dtype {} is not float32 or float64",
            arr.dtype()
        )));
    };
    let dims = Dims::new(shape[3], shape[2], shape[1], shape[0]);
    let field = Field4::from_vec(dims, data).map_err(|e| to_pyerr(e.into()))?;
    if let Some((i, v)) = field.first_non_finite() {
        let (x, y, z, t) = unravel(dims, i);
        return Err(value_err(format!(
            "{name}: holds {v} at [t={t}, z={z}, y={y}, x={x}]: a level set must be finite \
             (numpy.nan_to_num, or load the file with sanitize=True)"
        )));
    }
    Ok(field)
}

fn unravel(d: Dims, i: usize) -> (usize, usize, usize, usize) {
    let (x, r) = (i % d.nx, i / d.nx);
    let (y, r) = (r % d.ny, r / d.ny);
    (x, y, r % d.nz, r / d.nz)
}

fn anim_arg(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Anim> {
    match as_path(obj)? {
        Some(p) => Ok(Anim::Path(p)),
        None => Ok(Anim::Array(field_from_array(obj, name)?)),
    }
}

/// The `frames=` and `sanitize=` options as the CLI's `--frames` and `--sanitize`.
fn load_args(frames: Option<&Bound<'_, PyAny>>, sanitize: bool) -> PyResult<LoadArgs> {
    let frames = match frames {
        None => None,
        Some(f) if f.is_none() => None,
        Some(f) => {
            let text = if let Ok((first, last)) = f.extract::<(u32, u32)>() {
                format!("{first}..{last}")
            } else if let Ok(s) = f.extract::<String>() {
                s
            } else {
                return Err(PyTypeError::new_err(
                    "frames: expected (first, last) or \"FIRST..LAST\"",
                ));
            };
            Some(
                text.parse::<FrameRange>()
                    .map_err(|e| value_err(format!("frames: {e}")))?,
            )
        }
    };
    Ok(LoadArgs { frames, sanitize })
}

/// `frames=` and `sanitize=` as the CLI's flags, for a command line parsed by the CLI.
fn load_flags(load: &LoadArgs) -> Vec<std::ffi::OsString> {
    let mut flags = Vec::new();
    if let Some(r) = load.frames {
        flags.push(format!("--frames={}..{}", r.first, r.last).into());
    }
    if load.sanitize {
        flags.push("--sanitize".into());
    }
    flags
}

/// An animation as a field: an array as given, a path loaded as the CLI loads it.
fn load_anim(a: Anim, load: &LoadArgs) -> anyhow::Result<Field4> {
    match a {
        Anim::Array(f) => Ok(f),
        Anim::Path(p) => Ok(load.load(&p)?.field),
    }
}

fn backend_arg(s: &str) -> PyResult<BackendChoice> {
    match s.to_ascii_lowercase().as_str() {
        "cpu" => Ok(BackendChoice::Cpu),
        "gpu" => Ok(BackendChoice::Gpu),
        "auto" => Ok(BackendChoice::Auto),
        _ => Err(value_err(format!(
            "backend {s:?} is not one of: cpu, gpu, auto"
        ))),
    }
}

fn grid_arg(obj: Option<&Bound<'_, PyAny>>) -> PyResult<Option<Dims>> {
    let Some(g) = obj.filter(|g| !g.is_none()) else {
        return Ok(None);
    };
    if let Ok(s) = g.extract::<String>() {
        return resolution::parse_grid(&s).map(Some).map_err(value_err);
    }
    if let Ok((x, y, z, t)) = g.extract::<(usize, usize, usize, usize)>() {
        return resolution::parse_grid(&format!("{x}x{y}x{z}x{t}"))
            .map(Some)
            .map_err(value_err);
    }
    Err(PyTypeError::new_err(
        "grid: expected \"XxYxZxT\" or a tuple (X, Y, Z, T)",
    ))
}

// ---------------------------------------------------------------------------------------
// Long work: off the interpreter, with Ctrl-C and progress.

/// How a call reports its progress.
enum Progress {
    /// Nothing.
    Off,
    /// The command line's display on stderr.
    Bar,
    /// A Python callable receiving (level, iteration, error).
    Call(Py<PyAny>),
}

impl Progress {
    fn from_arg(obj: &Bound<'_, PyAny>) -> PyResult<Self> {
        if obj.is_callable() {
            return Ok(Progress::Call(obj.clone().unbind()));
        }
        match obj.extract::<bool>() {
            Ok(true) => Ok(Progress::Bar),
            Ok(false) => Ok(Progress::Off),
            Err(_) => Err(PyTypeError::new_err(
                "progress: expected True, False or a callable (level, iteration, error)",
            )),
        }
    }

    fn verbosity(&self) -> Verbosity {
        match self {
            Progress::Bar => Verbosity::Normal,
            _ => Verbosity::Quiet,
        }
    }
}

/// One progress event for a Python callable.
struct Tick {
    level: usize,
    iteration: usize,
    error: f64,
}

/// How often the calling thread looks for Ctrl-C while the work runs.
const POLL: Duration = Duration::from_millis(20);

/// Runs `work` on a worker thread with the GIL released. The calling thread (Python's
/// main thread, where signal handlers run) polls for Ctrl-C every 20 ms and hands progress
/// events to the callable; on Ctrl-C, or an exception in the callable, it asks the solve
/// to stop (the solver's loops check between kernel passes) and raises that exception once
/// the worker has returned — so no file is left half-written.
fn run_off_interpreter<T: Send>(
    py: Python<'_>,
    progress: &Progress,
    work: impl FnOnce(Option<EventSink<'static>>) -> anyhow::Result<T> + Send,
) -> PyResult<T> {
    let (tx, rx) = mpsc::channel::<Tick>();
    let callback = match progress {
        Progress::Call(c) => Some(c.clone_ref(py)),
        _ => None,
    };
    let sink: Option<EventSink<'static>> = callback.is_some().then(|| {
        let tx = tx.clone();
        let mut level = 0;
        Box::new(move |e: Event<'_>| {
            let tick = match e {
                Event::Level { index, error, .. } => {
                    level = index;
                    Tick {
                        level,
                        iteration: 0,
                        error,
                    }
                }
                Event::Iteration {
                    level,
                    iteration,
                    report,
                } => Tick {
                    level,
                    iteration,
                    error: report.error,
                },
                Event::Projection { report } => Tick {
                    level,
                    iteration: 0,
                    error: report.error_after,
                },
            };
            let _ = tx.send(tick);
        }) as EventSink<'static>
    });
    drop(tx);
    let (outcome, raised) = py.detach(move || {
        std::thread::scope(|s| {
            let worker = s.spawn(move || work(sink));
            let mut raised: Option<PyErr> = None;
            let stop = |e: PyErr, raised: &mut Option<PyErr>| {
                if raised.is_none() {
                    *raised = Some(e);
                    cancel::request();
                }
            };
            let deliver = |t: Tick, raised: &mut Option<PyErr>| -> Option<PyErr> {
                let cb = callback.as_ref()?;
                if raised.is_some() {
                    return None;
                }
                Python::attach(|py| cb.call1(py, (t.level, t.iteration, t.error)).err())
            };
            loop {
                match rx.recv_timeout(POLL) {
                    Ok(t) => {
                        if let Some(e) = deliver(t, &mut raised) {
                            stop(e, &mut raised);
                        }
                    }
                    Err(mpsc::RecvTimeoutError::Timeout) => {}
                    Err(mpsc::RecvTimeoutError::Disconnected) => std::thread::sleep(POLL),
                }
                if worker.is_finished() {
                    break;
                }
                if raised.is_none() {
                    if let Err(e) = Python::attach(|py| py.check_signals()) {
                        stop(e, &mut raised);
                    }
                }
            }
            while let Ok(t) = rx.try_recv() {
                if let Some(e) = deliver(t, &mut raised) {
                    stop(e, &mut raised);
                }
            }
            (worker.join(), raised)
        })
    });
    cancel::clear();
    if let Some(e) = raised {
        return Err(e);
    }
    match outcome {
        Ok(r) => r.map_err(to_pyerr),
        Err(panic) => {
            let what = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            Err(PyRuntimeError::new_err(format!(
                "l0flow: internal error (please report it): {what}"
            )))
        }
    }
}

// ---------------------------------------------------------------------------------------
// JSON → Python.

fn json_to_py<'py>(py: Python<'py>, text: &str) -> PyResult<Bound<'py, PyAny>> {
    py.import("json")?.call_method1("loads", (text,))
}

fn value_to_py<'py>(py: Python<'py>, v: &serde_json::Value) -> PyResult<Bound<'py, PyAny>> {
    json_to_py(py, &v.to_string())
}

// ---------------------------------------------------------------------------------------
// Flow.

/// A deformation registering a source onto a target (backward convention:
/// ``W(source, u) ≈ target``), as ``register`` makes it and ``l0flow register`` writes it.
///
/// ``u`` is a NumPy array ``(4, T, Z, Y, X)``: the displacement in cells and frames
/// (components x, y, z, t) on the grid it was solved on. ``report`` is the registration's
/// report as a dict (the ``.json`` the CLI writes next to the flow).
#[pyclass(module = "l0flow", frozen)]
struct Flow {
    file: npy::FlowFile,
    /// The report as the CLI writes it, when there is one.
    report: Option<String>,
    /// The file it was read from or saved to last, for messages and reports.
    path: std::sync::Mutex<Option<PathBuf>>,
}

impl Flow {
    fn label(&self) -> PathBuf {
        self.path
            .lock()
            .ok()
            .and_then(|p| p.clone())
            .unwrap_or_else(|| PathBuf::from("(flow in memory)"))
    }
}

fn shape_of(d: Dims) -> (usize, usize, usize, usize) {
    (d.nt, d.nz, d.ny, d.nx)
}

#[pymethods]
impl Flow {
    /// The displacement, a new float32 array ``(4, T, Z, Y, X)`` (x, y, z, t components).
    #[getter]
    fn u<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        self.file.u.to_array().into_pyarray(py).into_any()
    }

    /// The registration report as a dict (``final_error``, ``initial_error``,
    /// ``pieces``, ``levels``, ``params``, ``seconds``, …), or None for a flow file
    /// without its ``.json``.
    #[getter]
    fn report<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        match &self.report {
            Some(r) => json_to_py(py, r),
            None => Ok(py.None().into_bound(py)),
        }
    }

    /// The grid it was solved on, ``(T, Z, Y, X)``.
    #[getter]
    fn shape(&self) -> (usize, usize, usize, usize) {
        shape_of(self.file.u.dims())
    }

    /// The grid of the source it maps, ``(T, Z, Y, X)``: ``shape`` unless it was solved on
    /// a coarser grid (``grid=``), when ``interpolate`` and ``error`` apply it there.
    #[getter]
    fn full_shape(&self) -> (usize, usize, usize, usize) {
        shape_of(self.file.full)
    }

    /// Writes the flow as the CLI does: ``path`` (``.npz``) and its report next to it
    /// (``.json``). Returns ``path``.
    fn save(&self, py: Python<'_>, path: &Bound<'_, PyAny>) -> PyResult<PathBuf> {
        let p = as_path(path)?.ok_or_else(|| PyTypeError::new_err("path: expected a path"))?;
        if !npy::is_npz(&p) {
            return Err(value_err(format!(
                "{}: the flow file must end in .npz",
                p.display()
            )));
        }
        let file = &self.file;
        let report = self.report.as_deref();
        py.detach(|| {
            reg_cmd::check_output_file(&p)?;
            reg_cmd::write_flow(&p, &file.u, file.full, file.refine, report)
        })
        .map_err(to_pyerr)?;
        if let Ok(mut slot) = self.path.lock() {
            *slot = Some(p.clone());
        }
        Ok(p)
    }

    fn __repr__(&self) -> String {
        let (t, z, y, x) = self.shape();
        let err = self
            .report
            .as_deref()
            .and_then(|r| serde_json::from_str::<serde_json::Value>(r).ok())
            .and_then(|v| v["final_error"].as_f64())
            .map(|e| format!(", final_error={e:.6} %"))
            .unwrap_or_default();
        format!("Flow(shape=(T={t}, Z={z}, Y={y}, X={x}){err})")
    }
}

/// A flow argument: a `Flow` or a path to a flow file.
fn flow_arg(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<(npy::FlowFile, PathBuf)> {
    if let Ok(f) = obj.cast::<Flow>() {
        let f = f.get();
        return Ok((f.file.clone(), f.label()));
    }
    match as_path(obj)? {
        Some(p) => {
            let file = obj
                .py()
                .detach(|| npy::read_flow_file(&p))
                .map_err(|e| to_pyerr(e.into()))?;
            Ok((file, p))
        }
        None => Err(PyTypeError::new_err(format!(
            "{name}: expected a Flow or the path of a flow file (.npz)"
        ))),
    }
}

/// Reads a flow file (``.npz``, as ``l0flow register`` writes it) and its report next to
/// it (``.json``), if there is one.
#[pyfunction]
fn load_flow(py: Python<'_>, path: &Bound<'_, PyAny>) -> PyResult<Flow> {
    let p = as_path(path)?.ok_or_else(|| PyTypeError::new_err("path: expected a path"))?;
    let file = py
        .detach(|| npy::read_flow_file(&p))
        .map_err(|e| to_pyerr(e.into()))?;
    let rp = cli_cmd::report_path(&p);
    let report = std::fs::read_to_string(&rp).ok();
    Ok(Flow {
        file,
        report,
        path: std::sync::Mutex::new(Some(p)),
    })
}

// ---------------------------------------------------------------------------------------
// register.

/// Solver parameters parsed as the CLI parses its flags (same names, same validation).
#[derive(Parser)]
struct ParamLine {
    #[command(flatten)]
    params: ParamArgs,
}

/// The CLI flags for the keyword arguments, in the CLI's spelling.
#[allow(clippy::too_many_arguments)]
fn params_from_keywords(
    method: &str,
    gradient: &str,
    levels: Option<usize>,
    floats: &[(&str, Option<f64>)],
    counts: &[(&str, usize)],
    solver: &str,
    project: bool,
    redistance: bool,
) -> PyResult<l0flow_core::Params> {
    let mut argv = vec![
        "l0flow".to_string(),
        format!("--method={method}"),
        format!("--gradient={gradient}"),
        format!("--solver={solver}"),
        if project { "--project" } else { "--no-project" }.to_string(),
        if redistance {
            "--redistance"
        } else {
            "--no-redistance"
        }
        .to_string(),
    ];
    if let Some(n) = levels {
        argv.push(format!("--levels={n}"));
    }
    for (flag, v) in floats {
        if let Some(v) = v {
            // Python's repr of a float is its shortest round-trip decimal: parsed as f32
            // the CLI's way, it gives the bits `--flag 0.02` gives.
            argv.push(format!(
                "--{}={}",
                flag.replace('_', "-"),
                py_float_repr(*v)
            ));
        }
    }
    for (flag, n) in counts {
        argv.push(format!("--{}={n}", flag.replace('_', "-")));
    }
    let line = ParamLine::try_parse_from(argv).map_err(clap_err)?;
    line.params.resolve().map_err(to_pyerr)
}

/// The shortest decimal that reads back as `v` (Python's `repr`).
fn py_float_repr(v: f64) -> String {
    format!("{v:?}")
}

/// Registers ``source`` onto ``target``: the deformation ``u`` with ``W(source, u) ≈ target``.
///
/// ``source`` and ``target`` are float32/float64 C-contiguous arrays ``(T, Z, Y, X)`` (a
/// signed distance in cells, negative inside the liquid), or paths the CLI reads (a
/// Blender/mantaflow UNI or OpenVDB cache folder, ``.npy``, ``.npz``). Every solver option
/// of ``l0flow register`` is a keyword with the same name and default (see the CLI
/// reference); ``grid`` (``"64x64x64x64"`` or ``(X, Y, Z, T)``) or ``max_cells`` solve on a
/// coarser grid of paths' full resolution. ``frames`` (``(first, last)`` or
/// ``"1..32"``) and ``sanitize`` act on loaded files. ``progress=True`` draws the CLI's
/// progress on stderr; a callable receives ``(level, iteration, error)`` after each
/// residual iteration. The GIL is released while it solves; Ctrl-C raises
/// ``KeyboardInterrupt``.
#[pyfunction]
#[pyo3(signature = (
    source, target, *, method="l0", backend="cpu", grid=None, max_cells=None,
    gradient="source", levels=None, band=5.0, beta_s=None, beta_t=0.01, beta_time=0.0, beta_a0=0.5,
    beta_max=2.0, kappa=1.0, l0_iters=6, l0_levels=1, beta_coarse=1.0, stop_patience=2,
    stop_factor_finest=0.92, l0_step_factor=0.98, l0_min_kept=0.01, tol=0.02,
    tol_finest_max=0.1, solver="pcg", max_residual_iters=8, project=true, redistance=true,
    frames=None, sanitize=false, progress=None
))]
#[allow(clippy::too_many_arguments)]
fn register(
    py: Python<'_>,
    source: &Bound<'_, PyAny>,
    target: &Bound<'_, PyAny>,
    method: &str,
    backend: &str,
    grid: Option<&Bound<'_, PyAny>>,
    max_cells: Option<usize>,
    gradient: &str,
    levels: Option<usize>,
    band: f64,
    beta_s: Option<f64>,
    beta_t: f64,
    beta_time: f64,
    beta_a0: f64,
    beta_max: f64,
    kappa: f64,
    l0_iters: usize,
    l0_levels: usize,
    beta_coarse: f64,
    stop_patience: usize,
    stop_factor_finest: f64,
    l0_step_factor: f64,
    l0_min_kept: f64,
    tol: f64,
    tol_finest_max: f64,
    solver: &str,
    max_residual_iters: usize,
    project: bool,
    redistance: bool,
    frames: Option<&Bound<'_, PyAny>>,
    sanitize: bool,
    progress: Option<&Bound<'_, PyAny>>,
) -> PyResult<Flow> {
    let params = params_from_keywords(
        method,
        gradient,
        levels,
        &[
            ("band", Some(band)),
            ("beta_s", beta_s),
            ("beta_t", Some(beta_t)),
            ("beta_time", Some(beta_time)),
            ("beta_a0", Some(beta_a0)),
            ("beta_max", Some(beta_max)),
            ("kappa", Some(kappa)),
            ("beta_coarse", Some(beta_coarse)),
            ("stop_factor_finest", Some(stop_factor_finest)),
            ("l0_step_factor", Some(l0_step_factor)),
            ("l0_min_kept", Some(l0_min_kept)),
            ("tol", Some(tol)),
            ("tol_finest_max", Some(tol_finest_max)),
        ],
        &[
            ("l0_iters", l0_iters),
            ("l0_levels", l0_levels),
            ("stop_patience", stop_patience),
            ("max_residual_iters", max_residual_iters),
        ],
        solver,
        project,
        redistance,
    )?;
    let backend = backend_arg(backend)?;
    let solve = SolveGrid {
        grid: grid_arg(grid)?,
        max_cells,
    };
    let load = load_args(frames, sanitize)?;
    let progress = match progress {
        Some(p) => Progress::from_arg(p)?,
        None => Progress::Off,
    };
    let (src, tgt) = (anim_arg(source, "source")?, anim_arg(target, "target")?);
    let v = progress.verbosity();
    let (flow, report) = run_off_interpreter(py, &progress, move |events| {
        let (src_path, tgt_path) = (path_of(&src), path_of(&tgt));
        let (s, t, full) = match (src, tgt) {
            (Anim::Path(sp), Anim::Path(tp)) => reg_cmd::load_inputs(&sp, &tp, &load, solve, v)?,
            (s, t) => {
                anyhow::ensure!(
                    solve == SolveGrid::default(),
                    "grid= and max_cells= resample files at full resolution: pass source and \
                     target as paths (or resample the arrays yourself)"
                );
                let (s, t) = (load_anim(s, &load)?, load_anim(t, &load)?);
                anyhow::ensure!(
                    s.dims() == t.dims(),
                    "source is {} but target is {}: the two animations must have the same size",
                    s.dims(),
                    t.dims()
                );
                let full = s.dims();
                (s, t, full)
            }
        };
        let mut reg = with_backend(
            backend,
            RegisterJob {
                source: std::borrow::Cow::Owned(s),
                target: std::borrow::Cow::Owned(t),
                params: &params,
                verbosity: v,
                profile: false,
                events,
            },
        )?;
        reg_cmd::describe_inputs(&mut reg, src_path.as_deref(), tgt_path.as_deref(), full);
        let report = serde_json::to_string_pretty(&reg.report)?;
        Ok((reg_cmd::flow_file(reg, full), report))
    })?;
    Ok(Flow {
        file: flow,
        report: Some(report),
        path: std::sync::Mutex::new(None),
    })
}

fn path_of(a: &Anim) -> Option<PathBuf> {
    match a {
        Anim::Path(p) => Some(p.clone()),
        Anim::Array(_) => None,
    }
}

/// The defaults of the solver parameters, as the library holds them (for tests that hold
/// the keyword defaults above to them).
#[pyfunction]
fn _default_params<'py>(py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
    let v = serde_json::to_value(l0flow_core::Params::default())
        .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    value_to_py(py, &v)
}

// ---------------------------------------------------------------------------------------
// interpolate.

/// Parses a command line for the CLI's argument structs, so that a call here takes the
/// CLI's defaults and checks.
fn parse_command(argv: Vec<std::ffi::OsString>) -> PyResult<Command> {
    Cli::try_parse_from(argv)
        .map(|c| c.command)
        .map_err(clap_err)
}

/// A command-line parse error as a `ValueError`: clap's first line, without its
/// `error: ` prefix (the rest is usage for a terminal).
fn clap_err(e: clap::Error) -> PyErr {
    let text = e.to_string();
    let first = text.lines().next().unwrap_or("");
    value_err(first.trim_start_matches("error: ").to_string())
}

/// `alpha=`: one weight (an array comes back) or a list of them (a list comes back).
#[derive(FromPyObject)]
enum Alphas {
    One(f64),
    Many(Vec<f64>),
}

impl Alphas {
    fn weights(self) -> PyResult<(Vec<f32>, bool)> {
        match self {
            Alphas::One(a) => Ok((vec![a as f32], true)),
            Alphas::Many(v) if v.is_empty() => {
                Err(value_err("alpha: the list of weights is empty"))
            }
            Alphas::Many(v) => Ok((v.into_iter().map(|a| a as f32).collect(), false)),
        }
    }
}

fn array_of(py: Python<'_>, f: Field4) -> PyResult<Bound<'_, PyAny>> {
    let (t, z, y, x) = shape_of(f.dims());
    let a = ndarray::Array4::from_shape_vec((t, z, y, x), f.into_vec())
        .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    Ok(PyArray4::from_owned_array(py, a).into_any())
}

/// The in-between of ``a`` (α = 0) and ``b`` (α = 1) at ``alpha``.
///
/// ``flow_ab`` registers a onto b (a ``Flow`` or a flow file); ``flow_ba``, b onto a, gives
/// the two-way blend. ``alpha`` is a weight in [0, 1] (an array comes back) or a list of
/// them (a list comes back). ``scheme`` is ``"material"`` (the flow carried to time α, so
/// drops travel whole) or ``"scaled"`` (the paper's scaled backward warp). With
/// ``keep_volume`` each frame's level set is shifted so its volume is (1 − α)·V_A + α·V_B.
///
/// Without ``out`` the in-betweens are returned as float32 arrays ``(T, Z, Y, X)``; ``a``
/// and ``b`` may be arrays or paths. With ``out`` (a folder), ``a`` and ``b`` are paths and
/// the in-betweens are written as ``l0flow interpolate -o out`` writes them
/// (``out/alpha_0.50/…`` in ``format`` ``"uni"``, ``"vdb"``, ``"npy"``, ``"obj"`` or
/// ``"ply"``), frame by frame for flows solved on a coarser grid, ``output_frames``
/// (``(first, last)``) writing only those frames; the run's report
/// (``interpolate.json``) is returned as a dict.
#[pyfunction]
#[pyo3(
    signature = (
        a, b, flow_ab, flow_ba=None, *, alpha=Alphas::One(0.5), scheme="material",
        keep_volume=true, backend="cpu", out=None, format="uni", output_frames=None,
        frames=None, sanitize=false, progress=false
    ),
    text_signature = "(a, b, flow_ab, flow_ba=None, *, alpha=0.5, scheme='material', \
        keep_volume=True, backend='cpu', out=None, format='uni', output_frames=None, \
        frames=None, sanitize=False, progress=False)"
)]
#[allow(clippy::too_many_arguments)]
fn interpolate<'py>(
    py: Python<'py>,
    a: &Bound<'py, PyAny>,
    b: &Bound<'py, PyAny>,
    flow_ab: &Bound<'py, PyAny>,
    flow_ba: Option<&Bound<'py, PyAny>>,
    alpha: Alphas,
    scheme: &str,
    keep_volume: bool,
    backend: &str,
    out: Option<&Bound<'py, PyAny>>,
    format: &str,
    output_frames: Option<&Bound<'py, PyAny>>,
    frames: Option<&Bound<'py, PyAny>>,
    sanitize: bool,
    progress: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let (alphas, single) = alpha.weights()?;
    interp_cmd::check_alphas(&alphas).map_err(to_pyerr)?;
    let scheme: Scheme = scheme.parse().map_err(|e: String| value_err(e))?;
    let choice = backend_arg(backend)?;
    let load = load_args(frames, sanitize)?;
    let (fab, pab) = flow_arg(flow_ab, "flow_ab")?;
    let fba = flow_ba
        .filter(|f| !f.is_none())
        .map(|f| flow_arg(f, "flow_ba"))
        .transpose()?;
    let progress = if progress {
        Progress::Bar
    } else {
        Progress::Off
    };
    let v = progress.verbosity();
    if let Some(out) = out.filter(|o| !o.is_none()) {
        let out = as_path(out)?.ok_or_else(|| PyTypeError::new_err("out: expected a folder"))?;
        let (Some(pa), Some(pb)) = (as_path(a)?, as_path(b)?) else {
            return Err(PyTypeError::new_err(
                "with out=, a and b are the paths of the takes (for arrays, call without out= \
                 and write the result with l0flow.save)",
            ));
        };
        let mut argv: Vec<std::ffi::OsString> = vec![
            "l0flow".into(),
            "interpolate".into(),
            pa.into(),
            pb.into(),
            "--flow-ab".into(),
            pab.into(),
            "--output".into(),
            out.clone().into(),
            format!("--format={format}").into(),
            format!("--backend={backend}").into(),
            format!("--scheme={scheme}").into(),
            format!(
                "--alpha={}",
                alphas
                    .iter()
                    .map(|x| format!("{x:?}"))
                    .collect::<Vec<_>>()
                    .join(",")
            )
            .into(),
            if keep_volume {
                "--keep-volume"
            } else {
                "--no-keep-volume"
            }
            .into(),
        ];
        if let Some((_, p)) = &fba {
            argv.push("--flow-ba".into());
            argv.push(p.clone().into());
        }
        if let Some(of) = output_frames.filter(|o| !o.is_none()) {
            let LoadArgs {
                frames: Some(r), ..
            } = load_args(Some(of), false)?
            else {
                unreachable!("a given range parses to Some")
            };
            argv.push(format!("--output-frames={}..{}", r.first, r.last).into());
        }
        argv.extend(load_flags(&load));
        let Command::Interpolate(args) = parse_command(argv)? else {
            unreachable!("parsed as interpolate")
        };
        let report_name = match args.output_frames {
            None => "interpolate.json".to_string(),
            Some(r) => format!("interpolate_{:04}-{:04}.json", r.first, r.last),
        };
        let fba = fba.map(|f| f.0);
        run_off_interpreter(py, &progress, move |_| {
            interp_cmd::run_with_flows(args, v, fab, fba)
        })?;
        let text = std::fs::read_to_string(out.join(&report_name))
            .map_err(|e| to_pyerr(l0flow_core::Error::io(out.join(&report_name), e).into()))?;
        return json_to_py(py, &text);
    }
    if output_frames.is_some_and(|o| !o.is_none()) || format != "uni" {
        return Err(value_err(
            "format= and output_frames= choose how files are written: pass out= too",
        ));
    }
    let (fa, fb) = (anim_arg(a, "a")?, anim_arg(b, "b")?);
    let made = run_off_interpreter(py, &progress, move |_| {
        let (fa, fb) = (load_anim(fa, &load)?, load_anim(fb, &load)?);
        let d = fa.dims();
        anyhow::ensure!(
            fb.dims() == d,
            "a is {d} but b is {}: in-betweens in memory need takes of one size (for takes \
             registered on a common grid, pass paths and out=)",
            fb.dims()
        );
        let same = |f: npy::FlowFile, p: &Path| -> anyhow::Result<VecField4> {
            anyhow::ensure!(
                f.full == f.u.dims(),
                "{}: this flow was solved on a coarser grid ({}): pass paths and out= to make \
                 the in-between frame by frame at full resolution",
                p.display(),
                f.u.dims()
            );
            l0flow_cli::cmd::flows::same_size(p, f.u, d)
        };
        let u12 = same(fab, &pab)?;
        let u21 = fba.map(|(f, p)| same(f, &p)).transpose()?;
        interp_cmd::make_inbetweens(
            choice,
            &fa,
            &fb,
            &u12,
            u21.as_ref(),
            &alphas,
            scheme,
            keep_volume,
            false,
        )
    })?;
    let mut arrays = Vec::with_capacity(made.len());
    for m in made {
        arrays.push(array_of(py, m.field)?);
    }
    if single {
        Ok(arrays.pop().expect("one weight, one array"))
    } else {
        Ok(PyList::new(py, arrays)?.into_any())
    }
}

// ---------------------------------------------------------------------------------------
// error.

/// W(A, u) against B on any backend.
struct WarpedMeasures<'x> {
    a: &'x Field4,
    b: &'x Field4,
    u: &'x VecField4,
}

impl Job for WarpedMeasures<'_> {
    type Output = Measures;
    fn run<B: Backend>(self, be: &B) -> anyhow::Result<Measures> {
        Ok(resolution::measure_warped(be, self.a, self.b, self.u)?)
    }
}

/// The misalignment of ``a`` and ``b`` as ``l0flow error --json`` reports it: ``error``
/// (percent of the 4D domain where exactly one of them is liquid) and ``pieces`` (how many
/// of b's separate liquid pieces, and of their cells, a covers), before and — with
/// ``flow`` registering a onto b — after warping a.
#[pyfunction]
#[pyo3(signature = (a, b, flow=None, *, backend="cpu", frames=None, sanitize=false))]
fn error<'py>(
    py: Python<'py>,
    a: &Bound<'py, PyAny>,
    b: &Bound<'py, PyAny>,
    flow: Option<&Bound<'py, PyAny>>,
    backend: &str,
    frames: Option<&Bound<'py, PyAny>>,
    sanitize: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let choice = backend_arg(backend)?;
    let load = load_args(frames, sanitize)?;
    let flow = flow
        .filter(|f| !f.is_none())
        .map(|f| flow_arg(f, "flow"))
        .transpose()?;
    let (pa, pb) = (as_path(a)?, as_path(b)?);
    let describe = |p: &Option<PathBuf>| match p {
        Some(p) => serde_json::json!(p),
        None => serde_json::json!("(array)"),
    };
    let (ja, jb) = (describe(&pa), describe(&pb));
    let jflow = flow.as_ref().map(|(_, p)| serde_json::json!(p));
    let errors = if let (Some(pa), Some(pb)) = (pa, pb) {
        // Paths: the CLI's own route, frame by frame where the flow needs it.
        let mut argv: Vec<std::ffi::OsString> = vec![
            "l0flow".into(),
            "error".into(),
            pa.into(),
            pb.into(),
            format!("--backend={backend}").into(),
        ];
        if let Some((_, p)) = &flow {
            argv.push("--flow".into());
            argv.push(p.clone().into());
        }
        argv.extend(load_flags(&load));
        let Command::Error(args) = parse_command(argv)? else {
            unreachable!("parsed as error")
        };
        let file = flow.map(|f| f.0);
        run_off_interpreter(py, &Progress::Off, move |_| err_cmd::measure(&args, file))?
    } else {
        let (fa, fb) = (anim_arg(a, "a")?, anim_arg(b, "b")?);
        run_off_interpreter(py, &Progress::Off, move |_| {
            let (fa, fb) = (load_anim(fa, &load)?, load_anim(fb, &load)?);
            anyhow::ensure!(
                fa.dims() == fb.dims(),
                "a is {} but b is {}: the two animations must have the same size",
                fa.dims(),
                fb.dims()
            );
            let initial = Measures::of(&fa, &fb);
            let after = match flow {
                Some((f, p)) => {
                    let u = l0flow_cli::cmd::flows::same_size(&p, f.u, fa.dims())?;
                    Some(with_backend(
                        choice,
                        WarpedMeasures {
                            a: &fa,
                            b: &fb,
                            u: &u,
                        },
                    )?)
                }
                None => None,
            };
            Ok(err_cmd::Errors {
                initial,
                after,
                dims: fa.dims(),
            })
        })?
    };
    value_to_py(py, &err_cmd::errors_json(&errors, ja, jb, jflow))
}

// ---------------------------------------------------------------------------------------
// load / save.

/// Reads an animation as the CLI does — a Blender/mantaflow cache folder (UNI or OpenVDB),
/// a folder of ``phi_####.uni``, a ``.uni``/``.vdb`` frame, ``.npy`` or ``.npz`` — as a
/// float32 array ``(T, Z, Y, X)`` in cells, negative inside the liquid.
#[pyfunction]
#[pyo3(signature = (path, *, frames=None, sanitize=false))]
fn load<'py>(
    py: Python<'py>,
    path: &Bound<'py, PyAny>,
    frames: Option<&Bound<'py, PyAny>>,
    sanitize: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let p = as_path(path)?.ok_or_else(|| PyTypeError::new_err("path: expected a path"))?;
    let load = load_args(frames, sanitize)?;
    let field = run_off_interpreter(py, &Progress::Off, move |_| Ok(load.load(&p)?.field))?;
    array_of(py, field)
}

/// Writes an animation ``phi`` (``(T, Z, Y, X)``, cells) in the layouts the CLI writes:
/// ``"uni"`` a Blender cache folder ``path/data/phi_####.uni``; ``"vdb"`` Blender's
/// OpenVDB cache ``path/data/fluid_data_####.vdb``; ``"npy"`` one file; ``"obj"``/``"ply"``
/// one mesh per frame in ``path``. Frames are numbered from ``first_frame``, or like the
/// animation at ``like`` (whose OpenVDB placement is kept too). Returns what was written.
#[pyfunction]
#[pyo3(signature = (path, phi, *, format=None, like=None, first_frame=None))]
fn save(
    py: Python<'_>,
    path: &Bound<'_, PyAny>,
    phi: &Bound<'_, PyAny>,
    format: Option<&str>,
    like: Option<&Bound<'_, PyAny>>,
    first_frame: Option<u32>,
) -> PyResult<PathBuf> {
    let p = as_path(path)?.ok_or_else(|| PyTypeError::new_err("path: expected a path"))?;
    let format = match format {
        Some(f) => f.to_ascii_lowercase(),
        None if npy::is_npy(&p) => "npy".into(),
        None => "uni".into(),
    };
    let fmt = <results::Format as clap::ValueEnum>::from_str(&format, true).map_err(|_| {
        value_err(format!(
            "format {format:?} is not one of: uni, vdb, npy, obj, ply"
        ))
    })?;
    let field = field_from_array(phi, "phi")?;
    let like = like
        .filter(|l| !l.is_none())
        .map(|l| as_path(l)?.ok_or_else(|| PyTypeError::new_err("like: expected a path")))
        .transpose()?;
    py.detach(move || -> anyhow::Result<PathBuf> {
        let src = like
            .map(|l| core_io::FrameReader::open(&l, Default::default()))
            .transpose()?
            .map(|r| r.source);
        let first = first_frame.unwrap_or_else(|| match &src {
            Some(s) if s.folder.is_some() => s.first_frame,
            _ => 1,
        });
        let d = field.dims();
        match fmt {
            results::Format::Npy => {
                reg_cmd::check_output_file(&p)?;
                npy::write_field(&p, &field)?;
                Ok(p)
            }
            results::Format::Vdb => {
                let opts = l0flow_cli::cmd::vdb_out::VdbOutArgs::default().options(
                    src.as_ref().and_then(|s| s.vdb.as_ref()),
                    [d.nx, d.ny, d.nz],
                    1.0,
                )?;
                results::write_vdb_sequence(&p, &field, first, &opts)
            }
            results::Format::Uni => {
                let dir = p.join("data");
                core_io::anim::write_uni_sequence(&dir, &field, first)?;
                Ok(dir)
            }
            results::Format::Obj | results::Format::Ply => {
                cli_cmd::ensure_dir(&p)?;
                let at = l0flow_core::io::mesh::Placement::blender_default([d.nx, d.ny, d.nz]);
                results::write_meshes(
                    &p,
                    fmt.mesh_ext().expect("a mesh format"),
                    &field,
                    first,
                    at,
                )?;
                Ok(p)
            }
        }
    })
    .map_err(to_pyerr)
}

// ---------------------------------------------------------------------------------------
// Parameter spaces (the package's l0flow.Space is Python over these).

/// Runs ``l0flow space ARGS…`` (``build``, ``at`` or ``sheet``) with the GIL released:
/// ``l0flow.Space`` makes the command line from its keywords, so every option, default and
/// message is the CLI's. ``progress`` is ``True`` (the CLI's bar), ``False``, or a callable
/// receiving ``(level, iteration, error)`` as each of a build's registrations goes (an
/// exception it raises stops the build at once; the registrations made are kept, and the
/// next build of the same takes goes on from there).
#[pyfunction]
#[pyo3(signature = (args, *, progress=None))]
fn _space(py: Python<'_>, args: Vec<String>, progress: Option<&Bound<'_, PyAny>>) -> PyResult<()> {
    let mut argv: Vec<std::ffi::OsString> = vec!["l0flow".into(), "space".into()];
    argv.extend(args.into_iter().map(Into::into));
    let Command::Space(a) = parse_command(argv)? else {
        unreachable!("parsed as space")
    };
    let progress = match progress {
        Some(p) => Progress::from_arg(p)?,
        None => Progress::Off,
    };
    let v = progress.verbosity();
    run_off_interpreter(py, &progress, move |events| {
        space_cmd::run_with_events(a, v, events)
    })
}

/// The in-between at ``point`` of the built space at ``space``, as an array (what ``space
/// at`` writes).
#[pyfunction]
#[pyo3(signature = (space, point, *, scheme=None, keep_volume=true, backend=None, frames=None, sanitize=false))]
#[allow(clippy::too_many_arguments)]
fn _space_at<'py>(
    py: Python<'py>,
    space: PathBuf,
    point: Vec<f64>,
    scheme: Option<&str>,
    keep_volume: bool,
    backend: Option<&str>,
    frames: Option<&Bound<'py, PyAny>>,
    sanitize: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let scheme = scheme
        .map(|s| s.parse::<l0flow_core::space::Scheme>())
        .transpose()
        .map_err(value_err)?;
    let backend = backend.map(backend_arg).transpose()?;
    let load = load_args(frames, sanitize)?;
    let p = l0flow_core::space::Point(point);
    let field = run_off_interpreter(py, &Progress::Off, move |_| {
        space_cmd::at_in_memory(&space, &p, scheme, keep_volume, backend, &load)
    })?;
    array_of(py, field)
}

/// The weights of the space's takes at ``point``.
#[pyfunction]
fn _space_weights(space: PathBuf, point: Vec<f64>) -> PyResult<Vec<f32>> {
    space_cmd::weights_at(&space, &l0flow_core::space::Point(point)).map_err(to_pyerr)
}

// ---------------------------------------------------------------------------------------
// The console script.

/// The ``l0flow`` command (``pip install l0flow`` puts it on the PATH): the CLI itself, on
/// ``sys.argv``.
#[pyfunction]
fn main(py: Python<'_>) -> PyResult<i32> {
    let argv: Vec<String> = py.import("sys")?.getattr("argv")?.extract()?;
    let mut args: Vec<std::ffi::OsString> = vec!["l0flow".into()];
    args.extend(argv.into_iter().skip(1).map(Into::into));
    Ok(py.detach(move || l0flow_cli::main_with_args(args)))
}

#[pymodule]
fn _l0flow(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<Flow>()?;
    m.add_function(wrap_pyfunction!(register, m)?)?;
    m.add_function(wrap_pyfunction!(interpolate, m)?)?;
    m.add_function(wrap_pyfunction!(error, m)?)?;
    m.add_function(wrap_pyfunction!(load, m)?)?;
    m.add_function(wrap_pyfunction!(save, m)?)?;
    m.add_function(wrap_pyfunction!(load_flow, m)?)?;
    m.add_function(wrap_pyfunction!(main, m)?)?;
    m.add_function(wrap_pyfunction!(_default_params, m)?)?;
    m.add_function(wrap_pyfunction!(_space, m)?)?;
    m.add_function(wrap_pyfunction!(_space_at, m)?)?;
    m.add_function(wrap_pyfunction!(_space_weights, m)?)?;
    m.add("BackendError", m.py().get_type::<BackendError>())?;
    m.add("NumericalError", m.py().get_type::<NumericalError>())?;
    Ok(())
}
