//! Python bindings of covtrack (module `covtrack._covtrack`, re-exported by the `covtrack`
//! package): [`Tracker`] (OpenCV-style `init` / `update`), `track` (a sequence, the
//! CLI's JSON report as a dict), `metrics` and `features`.
//!
//! The tracker settings go through the CLI's own [`TrackerOpts`] (the same defaults,
//! checks and messages as `covtrack track --features .. --mode .. --set NAME=VALUE`).
//! Frames are read through the array interface (`__array_interface__`: numpy arrays,
//! PIL images), so the extension needs no numpy crate (see docs/architecture.md, "The
//! Python package"). Frames are copied into the library's RGB [`Frame`] with the GIL held;
//! the tracking itself runs with the GIL released.

use covtrack::backend::{make_engine, Backend};
use covtrack::cli::{SeqOpts, TrackerOpts};
use covtrack::engine::CovEngine;
use covtrack::error::Error;
use covtrack::geometry::BBox;
use covtrack::image::Frame;
use covtrack::runner::{run_sequence, RunOptions};
use covtrack::tracker::{TrackState, Tracker as CoreTracker, TrackerConfig};
use pyo3::exceptions::{PyOSError, PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyByteArray, PyBytes, PyDict, PyList, PyTuple};
use std::path::PathBuf;
use std::sync::Mutex;

/// The library's error as a Python exception carrying its message: bad input (a value,
/// a box, ground truth, an unreadable sequence) is `ValueError`, a failed file operation
/// `OSError`, the rest (GPU, tracking, numerics) `RuntimeError`.
fn py_err(e: Error) -> PyErr {
    let msg = e.to_string();
    match e {
        Error::Usage(_) | Error::Sequence { .. } | Error::GroundTruth { .. } | Error::File { .. } => {
            PyValueError::new_err(msg)
        }
        Error::Io { .. } => PyOSError::new_err(msg),
        _ => PyRuntimeError::new_err(msg),
    }
}

/// A `--set NAME=VALUE` value from a Python keyword argument.
fn setting_value(name: &str, v: &Bound<'_, PyAny>) -> PyResult<String> {
    if let Ok(b) = v.downcast::<pyo3::types::PyBool>() {
        return Ok(if b.is_true() { "true".into() } else { "false".into() });
    }
    if let Ok(f) = v.extract::<f64>() {
        return Ok(format!("{f}"));
    }
    Err(PyTypeError::new_err(format!(
        "setting {name}={}: expected a number or a bool",
        v.repr().map(|r| r.to_string()).unwrap_or_default()
    )))
}

/// The tracker options common to `Tracker` and `track`, as the CLI's [`TrackerOpts`].
#[allow(clippy::too_many_arguments)]
fn tracker_opts(
    features: &str,
    mode: &str,
    backend: &str,
    distance: &str,
    step: u32,
    search_factor: f64,
    predict: Option<&str>,
    scales: Option<&Bound<'_, PyAny>>,
    settings: Option<&Bound<'_, PyDict>>,
) -> PyResult<(TrackerOpts, TrackerConfig)> {
    fn parse<T: std::str::FromStr<Err = String>>(what: &str, s: &str) -> PyResult<T> {
        s.parse().map_err(|e| PyValueError::new_err(format!("{what}: {e}")))
    }
    let scales = match scales {
        None => None,
        Some(s) if s.is_none() => None,
        Some(s) => Some(match s.extract::<String>() {
            Ok(t) => t,
            Err(_) => {
                let v: Vec<f64> = s.extract().map_err(|_| {
                    PyTypeError::new_err("scales: expected a list of numbers or a string '0.95,1,1.05'")
                })?;
                v.iter().map(|x| format!("{x}")).collect::<Vec<_>>().join(",")
            }
        }),
    };
    let mut set = Vec::new();
    if let Some(d) = settings {
        for (k, v) in d.iter() {
            let k: String = k.extract()?;
            set.push(format!("{k}={}", setting_value(&k, &v)?));
        }
    }
    let opts = TrackerOpts {
        features: features.to_string(),
        distance: parse("distance", distance)?,
        step,
        predict: predict.map(|p| parse("predict", p)).transpose()?,
        scales,
        search_factor,
        backend: parse::<Backend>("backend", backend)?,
        mode: Some(parse("mode", mode)?),
        model_window: None,
        parts: None,
        scale_steps: None,
        scale_ratio: None,
        lost_ratio: None,
        max_search_factor: None,
        set,
    };
    let cfg = opts.config().map_err(py_err)?;
    Ok((opts, cfg))
}

/// A box from Python: four finite numbers `x, y, w, h`, `w, h > 0`.
fn parse_box(b: &Bound<'_, PyAny>, what: &str) -> PyResult<BBox> {
    let v: Vec<f64> = b.extract().map_err(|_| {
        PyTypeError::new_err(format!(
            "{what}: expected four numbers x, y, w, h, got {}",
            b.repr().map(|r| r.to_string()).unwrap_or_default()
        ))
    })?;
    if v.len() != 4 {
        return Err(PyValueError::new_err(format!("{what}: expected four numbers x, y, w, h, got {}", v.len())));
    }
    if let Some(x) = v.iter().find(|x| !x.is_finite()) {
        return Err(PyValueError::new_err(format!("{what} {v:?}: value {x} is not finite")));
    }
    if v[2] <= 0.0 || v[3] <= 0.0 {
        return Err(PyValueError::new_err(format!("{what} {v:?}: width and height must be positive")));
    }
    Ok(BBox::new(v[0], v[1], v[2], v[3]))
}

/// Copies an `H x W x 3` uint8 image (anything with the array interface: a numpy array,
/// any strides; a PIL RGB image) into an RGB [`Frame`], swapping channels for BGR. The
/// pixels go into `buf` (the previous frame's buffer: no allocation, no page faults, and
/// no zeroing when the size is the same).
fn read_frame(obj: &Bound<'_, PyAny>, bgr: bool, mut buf: Vec<u8>) -> PyResult<Frame> {
    let kind = || obj.get_type().name().map(|n| n.to_string()).unwrap_or_default();
    let ai = obj.getattr("__array_interface__").map_err(|_| {
        PyTypeError::new_err(format!("frame: expected a numpy array (H x W x 3, uint8), got {}", kind()))
    })?;
    let ai = ai.downcast::<PyDict>().map_err(|_| PyTypeError::new_err("frame: __array_interface__ is not a dict"))?;
    let get = |k: &str| -> PyResult<Bound<'_, PyAny>> {
        ai.get_item(k)?.ok_or_else(|| PyTypeError::new_err(format!("frame: __array_interface__ has no '{k}'")))
    };
    let typestr: String = get("typestr")?.extract()?;
    let shape: Vec<usize> = get("shape")?.extract()?;
    if typestr != "|u1" {
        let dtype = obj.getattr("dtype").map(|d| d.to_string()).unwrap_or(typestr);
        return Err(PyValueError::new_err(format!("frame: dtype {dtype}, expected uint8 (H x W x 3)")));
    }
    if shape.len() != 3 || shape[2] != 3 {
        return Err(PyValueError::new_err(format!(
            "frame: shape {shape:?}, expected (height, width, 3) (a colour image; convert grey images to 3 channels)"
        )));
    }
    let (h, w) = (shape[0], shape[1]);
    if h == 0 || w == 0 {
        return Err(PyValueError::new_err(format!("frame: empty image, shape {shape:?}")));
    }
    let n = h * w * 3;
    let strides: Option<Vec<isize>> = match ai.get_item("strides")? {
        Some(s) if !s.is_none() => Some(s.extract()?),
        _ => None,
    };
    let data = get("data")?;
    buf.resize(n, 0);
    let mut rgb = buf;
    // one pass over the pixels: a copy, or a copy swapping R and B
    let copy = |rgb: &mut [u8], src: &[u8]| {
        if bgr {
            for (d, s) in rgb.chunks_exact_mut(3).zip(src.chunks_exact(3)) {
                d[0] = s[2];
                d[1] = s[1];
                d[2] = s[0];
            }
        } else {
            rgb.copy_from_slice(src);
        }
    };
    if let Ok(b) = data.downcast::<PyBytes>() {
        // PIL's interface: the pixels as bytes, C order
        let bytes = b.as_bytes();
        if bytes.len() != n || strides.is_some() {
            return Err(PyValueError::new_err(format!("frame: {} bytes of data for shape {shape:?}", bytes.len())));
        }
        copy(&mut rgb, bytes);
    } else {
        let t = data.downcast::<PyTuple>().map_err(|_| PyTypeError::new_err("frame: unsupported array data"))?;
        let ptr: usize = t.get_item(0)?.extract()?;
        if ptr == 0 {
            return Err(PyValueError::new_err("frame: array has no data"));
        }
        let p = ptr as *const u8;
        match strides {
            None => {
                // SAFETY: a C-contiguous uint8 array of `n` bytes at `p` (its interface says
                // so); `obj` keeps it alive and the GIL is held while it is read.
                copy(&mut rgb, unsafe { std::slice::from_raw_parts(p, n) });
            }
            Some(s) => {
                if s.len() != 3 {
                    return Err(PyValueError::new_err(format!("frame: strides {s:?} for shape {shape:?}")));
                }
                let (c0, c2) = if bgr { (2, 0) } else { (0, 2) };
                for y in 0..h {
                    for x in 0..w {
                        let o = (y * w + x) * 3;
                        let at = |c: usize| y as isize * s[0] + x as isize * s[1] + c as isize * s[2];
                        // SAFETY: every offset is that of an element of the array (index
                        // within `shape`, the array's own strides); the array is alive and
                        // the GIL held, as above.
                        unsafe {
                            rgb[o] = *p.offset(at(c0));
                            rgb[o + 1] = *p.offset(at(1));
                            rgb[o + 2] = *p.offset(at(c2));
                        }
                    }
                }
            }
        }
    }
    Ok(Frame::new(w as u32, h as u32, rgb))
}

/// A box as Python sees it: `(x, y, w, h)`.
type PyBox = (f64, f64, f64, f64);

struct State {
    engine: Box<dyn CovEngine>,
    tracker: Option<CoreTracker>,
    size: (u32, u32),
    last: Option<covtrack::tracker::StepResult>,
}

/// Region-covariance tracker with OpenCV's `init` / `update` interface.
///
/// Tracker(features="all", mode="improved", backend="cpu", *, color="rgb", origin=1,
///         distance="jbld", step=2, search_factor=2.0, predict=None, scales=None,
///         **settings)
///
/// Settings are the CLI's: `features` as `covtrack track --features` (a list
/// `R,G,B,X,Y,...`, a bit string or `all`), `mode` `improved` or `original`, `backend`
/// `cpu`, `gpu` or `auto`, and any improved-mode setting NAME=VALUE (`--set`, e.g.
/// `parts=False, scale_steps=5`). Frames are H x W x 3 uint8 arrays, RGB unless
/// `color="bgr"` (OpenCV's frames). Boxes are `(x, y, w, h)`; `origin=1` (default) is the
/// OTB convention of ground-truth files, the CLI and got10k (top-left pixel is 1, 1),
/// `origin=0` OpenCV's (0, 0).
#[pyclass(module = "covtrack._covtrack", name = "Tracker")]
struct Tracker {
    cfg: TrackerConfig,
    bgr: bool,
    /// added to a box's x, y from Python to get the library's (1-based) box
    shift: f64,
    state: Mutex<State>,
    /// the last frame's pixel buffer, reused by the next (locked only briefly, never
    /// while waiting for the GIL)
    spare: Mutex<Vec<u8>>,
}

impl Tracker {
    fn lock(&self) -> PyResult<std::sync::MutexGuard<'_, State>> {
        self.state.lock().map_err(|_| PyRuntimeError::new_err("tracker state poisoned by an earlier panic"))
    }

    fn take_buffer(&self) -> Vec<u8> {
        self.spare.lock().map(|mut b| std::mem::take(&mut *b)).unwrap_or_default()
    }

    fn keep_buffer(&self, f: Frame) {
        if let Ok(mut b) = self.spare.lock() {
            *b = f.rgb;
        }
    }

    fn out_box(&self, b: &BBox) -> PyBox {
        (b.x - self.shift, b.y - self.shift, b.w, b.h)
    }
}

#[pymethods]
impl Tracker {
    #[new]
    #[pyo3(signature = (features="all", mode="improved", backend="cpu", *, color="rgb", origin=1, distance="jbld",
                        step=2, search_factor=2.0, predict=None, scales=None, **settings))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        features: &str,
        mode: &str,
        backend: &str,
        color: &str,
        origin: i32,
        distance: &str,
        step: u32,
        search_factor: f64,
        predict: Option<&str>,
        scales: Option<&Bound<'_, PyAny>>,
        settings: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let bgr = match color.to_ascii_lowercase().as_str() {
            "rgb" => false,
            "bgr" => true,
            _ => return Err(PyValueError::new_err(format!("color '{color}': expected 'rgb' or 'bgr'"))),
        };
        if origin != 0 && origin != 1 {
            return Err(PyValueError::new_err(format!("origin {origin}: expected 1 (OTB boxes) or 0 (OpenCV boxes)")));
        }
        let (opts, cfg) =
            tracker_opts(features, mode, backend, distance, step, search_factor, predict, scales, settings)?;
        let engine = make_engine(opts.backend).map_err(py_err)?;
        Ok(Tracker {
            cfg,
            bgr,
            shift: 1.0 - origin as f64,
            state: Mutex::new(State { engine, tracker: None, size: (0, 0), last: None }),
            spare: Mutex::new(Vec::new()),
        })
    }

    /// init(frame, box): builds the target's model from `box` = (x, y, w, h) in `frame`.
    /// Raises ValueError for a bad frame or box (naming the value). May be called again
    /// to start a new track.
    fn init(&self, py: Python<'_>, frame: &Bound<'_, PyAny>, r#box: &Bound<'_, PyAny>) -> PyResult<()> {
        let b = parse_box(r#box, "box")?;
        let b = BBox::new(b.x + self.shift, b.y + self.shift, b.w, b.h);
        let f = read_frame(frame, self.bgr, self.take_buffer())?;
        let cfg = self.cfg.clone();
        py.allow_threads(|| {
            let mut st = self.lock()?;
            let st = &mut *st;
            st.tracker = None;
            let t = CoreTracker::new(cfg, st.engine.as_mut(), &f, b).map_err(py_err)?;
            st.size = (f.width, f.height);
            st.tracker = Some(t);
            st.last = None;
            self.keep_buffer(f);
            Ok(())
        })
    }

    /// update(frame) -> (ok, box, confidence): tracks one frame. `ok` is False while the
    /// target is lost (the box is then the last position searched around), `confidence`
    /// in (0, 1]. The GIL is released while tracking.
    fn update(&self, py: Python<'_>, frame: &Bound<'_, PyAny>) -> PyResult<(bool, PyBox, f64)> {
        let f = read_frame(frame, self.bgr, self.take_buffer())?;
        let r = py.allow_threads(|| {
            let mut st = self.lock()?;
            let st = &mut *st;
            if (f.width, f.height) != st.size && st.tracker.is_some() {
                return Err(PyValueError::new_err(format!(
                    "frame: {}x{} (width x height), but the tracker was initialised on a {}x{} frame",
                    f.width, f.height, st.size.0, st.size.1
                )));
            }
            let t = st.tracker.as_mut().ok_or_else(|| PyRuntimeError::new_err("update() before init()"))?;
            let r = t.step(st.engine.as_mut(), &f).map_err(py_err)?;
            st.last = Some(r.clone());
            self.keep_buffer(f);
            Ok(r)
        })?;
        Ok((r.state != TrackState::Lost, self.out_box(&r.bbox), r.confidence))
    }

    /// The last `update`'s details as a dict (box, distance, candidates, seconds: the Rust
    /// tracker's own time for the frame, confidence, state, model_updated), or None.
    fn last_step(&self, py: Python<'_>) -> PyResult<PyObject> {
        let st = self.lock()?;
        match &st.last {
            None => Ok(py.None()),
            Some(r) => {
                let d = PyDict::new(py);
                d.set_item("box", self.out_box(&r.bbox))?;
                d.set_item("distance", r.distance)?;
                d.set_item("candidates", r.candidates)?;
                d.set_item("seconds", r.seconds)?;
                d.set_item("confidence", r.confidence)?;
                d.set_item("state", r.state.name())?;
                d.set_item("model_updated", r.model_updated)?;
                Ok(d.into_any().unbind())
            }
        }
    }

    /// The resolved tracker configuration (the JSON report's `config`) as a dict.
    #[getter]
    fn config(&self, py: Python<'_>) -> PyResult<PyObject> {
        json_to_py(py, &serde_json::to_string(&self.cfg).map_err(|e| PyRuntimeError::new_err(e.to_string()))?)
    }

    /// The engine's device description (e.g. the CPU, or the GPU adapter).
    #[getter]
    fn device(&self) -> PyResult<String> {
        Ok(self.lock()?.engine.device())
    }

    fn __repr__(&self) -> String {
        format!(
            "covtrack.Tracker(features={}, mode={:?}, color={})",
            self.cfg.features,
            self.cfg.mode,
            if self.bgr { "bgr" } else { "rgb" }
        )
    }
}

fn json_to_py(py: Python<'_>, s: &str) -> PyResult<PyObject> {
    Ok(py.import("json")?.call_method1("loads", (s,))?.unbind())
}

/// track(path, *, init=None, gt=None, frames=None, features="all", mode="improved",
///       backend="cpu", distance="jbld", step=2, search_factor=2.0, predict=None,
///       scales=None, **settings) -> dict
///
/// Tracks a sequence (OTB folder, folder of frames, or video) as `covtrack track` does
/// and returns its JSON report (`--json`) as a dict: `per_frame[i]["bbox"]` are the boxes
/// (OTB convention, 1-based), `metrics` the accuracy against ground truth if any. `init`
/// is the first box (default: the first ground-truth box). The GIL is released while
/// tracking. A run that stops on a bad frame raises RuntimeError, as the CLI exits 1.
#[pyfunction]
#[pyo3(signature = (path, *, init=None, gt=None, frames=None, features="all", mode="improved", backend="cpu",
                    distance="jbld", step=2, search_factor=2.0, predict=None, scales=None, **settings))]
#[allow(clippy::too_many_arguments)]
fn track(
    py: Python<'_>,
    path: PathBuf,
    init: Option<&Bound<'_, PyAny>>,
    gt: Option<PathBuf>,
    frames: Option<usize>,
    features: &str,
    mode: &str,
    backend: &str,
    distance: &str,
    step: u32,
    search_factor: f64,
    predict: Option<&str>,
    scales: Option<&Bound<'_, PyAny>>,
    settings: Option<&Bound<'_, PyDict>>,
) -> PyResult<PyObject> {
    let (opts, cfg) = tracker_opts(features, mode, backend, distance, step, search_factor, predict, scales, settings)?;
    let init = match init {
        Some(b) if !b.is_none() => {
            let b = parse_box(b, "init")?;
            Some(format!("{},{},{},{}", b.x, b.y, b.w, b.h))
        }
        _ => None,
    };
    let seq_opts = SeqOpts { seq: path, init, gt, frames };
    let json = py.allow_threads(|| -> covtrack::Result<String> {
        let (seq, init) = seq_opts.open()?;
        let mut engine = make_engine(opts.backend)?;
        let r = run_sequence(&seq, &cfg, engine.as_mut(), RunOptions { init, ..Default::default() })?;
        if let Some(e) = &r.error {
            return Err(Error::Tracking(format!("stopped after {} frames: {e}", r.frames)));
        }
        Ok(serde_json::to_string(&r)?)
    });
    json_to_py(py, &json.map_err(py_err)?)
}

/// One row of boxes from Python: None, or four numbers.
fn rows(v: &Bound<'_, PyAny>, what: &str) -> PyResult<Vec<Option<[f64; 4]>>> {
    let v: Vec<Option<Vec<f64>>> = v.extract().map_err(|_| {
        PyTypeError::new_err(format!("{what}: expected a sequence of boxes (x, y, w, h) or None, e.g. an N x 4 array"))
    })?;
    v.into_iter()
        .enumerate()
        .map(|(i, r)| match r {
            None => Ok(None),
            Some(r) if r.len() == 4 => Ok(Some([r[0], r[1], r[2], r[3]])),
            Some(r) => Err(PyValueError::new_err(format!("{what}[{i}]: {} values, expected x, y, w, h", r.len()))),
        })
        .collect()
}

/// metrics(gt, boxes) -> dict
///
/// The accuracy of `boxes` against `gt` as `covtrack eval` computes it (OTB: centre
/// error, precision at 20 px, success AUC over IoU thresholds 0, 0.05, ..., 1, mean IoU,
/// normalised precision). Both are sequences of (x, y, w, h) of the same length (N x 4
/// arrays work); `gt` may also be a ground-truth file's path. Ground-truth rows with a
/// NaN or all zeros (or None) are unlabelled and skipped; a result row that is None or
/// not a valid box counts as a miss.
#[pyfunction]
fn metrics(py: Python<'_>, gt: &Bound<'_, PyAny>, boxes: &Bound<'_, PyAny>) -> PyResult<PyObject> {
    let g: Vec<Option<BBox>> = if let Ok(p) = gt.extract::<PathBuf>() {
        covtrack::sequence::parse_ground_truth(&p).map_err(py_err)?
    } else {
        rows(gt, "gt")?
            .into_iter()
            .enumerate()
            .map(|(i, r)| match r {
                None => Ok(None),
                Some(v) => covtrack::sequence::ground_truth_label(v)
                    .map_err(|e| PyValueError::new_err(format!("gt[{i}] {v:?}: {e}"))),
            })
            .collect::<PyResult<_>>()?
    };
    let r: Vec<Option<BBox>> =
        rows(boxes, "boxes")?.into_iter().map(|r| r.map(|v| BBox::new(v[0], v[1], v[2], v[3]))).collect();
    if r.len() != g.len() {
        return Err(PyValueError::new_err(format!("{} result boxes for {} ground-truth boxes", r.len(), g.len())));
    }
    let m = covtrack::metrics::evaluate(&r, &g);
    json_to_py(py, &serde_json::to_string(&m).map_err(|e| PyRuntimeError::new_err(e.to_string()))?)
}

/// features() -> list of dict: the feature catalogue (`covtrack features`): bit, name,
/// description, depth (whether the feature needs a depth plane).
#[pyfunction]
fn features(py: Python<'_>) -> PyResult<Bound<'_, PyList>> {
    let out = PyList::empty(py);
    for (i, f) in covtrack::features::Feature::ALL.iter().enumerate() {
        let d = PyDict::new(py);
        d.set_item("bit", i)?;
        d.set_item("name", f.name())?;
        d.set_item("description", f.description())?;
        d.set_item("depth", f.is_depth())?;
        out.append(d)?;
    }
    Ok(out)
}

/// _read_image(path) -> (bytearray, height, width): an image decoded as the CLI decodes a
/// sequence's frames, RGB, row-major (`covtrack.read_image` makes it an array).
#[pyfunction]
fn _read_image(py: Python<'_>, path: PathBuf) -> PyResult<(Bound<'_, PyByteArray>, u32, u32)> {
    let f = py.allow_threads(|| covtrack::sequence::load_image(&path)).map_err(py_err)?;
    Ok((PyByteArray::new(py, &f.rgb), f.height, f.width))
}

#[pymodule]
fn _covtrack(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Tracker>()?;
    m.add_function(wrap_pyfunction!(track, m)?)?;
    m.add_function(wrap_pyfunction!(metrics, m)?)?;
    m.add_function(wrap_pyfunction!(features, m)?)?;
    m.add_function(wrap_pyfunction!(_read_image, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
