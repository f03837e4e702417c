//! `sgm._sgm`, the extension module under the `sgm` Python package (`python/sgm`): the
//! streaming [`sgm_model::Predictor`], batch forecasts of `[B, N, T_obs, 2]` scenes, the
//! benchmark windows and `sgm-eval`'s scores, with numpy arrays in and out.
//!
//! The Python package wraps this module: it turns ids of any integer dtype or strings into the
//! int64 ids used here, and arrays of any real dtype into float64 / float32. Every error is a
//! Python exception (`ValueError` for bad input, `FileNotFoundError` for a missing model or
//! dataset, `RuntimeError` for a backend failure) carrying the Rust message; the GIL is released
//! while a model runs.
//!
//! Dimension legend: B scenes, N agents (padded, with a mask), M tracked people, K modes,
//! T_obs observed steps, T' predicted steps.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use burn::prelude::*;
use numpy::ndarray::{Array1, Array2, Array3, Array4, Array5};
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArray3, PyArray4, PyArray5, PyReadonlyArray1,
    PyReadonlyArray2, PyReadonlyArray4,
};
use pyo3::exceptions::{PyFileNotFoundError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use sgm_data::{DatasetConfig, EthUcyConfig, EthUcyScene, SddConfig, SimConfig, Split};
use sgm_model::{Observation, PredictorSettings, Sgm, SgmConfig, SgmInput, load_model};

/// `ValueError` with `e`'s message (its causes joined by ": ").
fn value_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// The folder shipped models are looked up in: `$SGM_MODELS_DIR`, else the `models/` folder of
/// the repository this module was built from.
fn models_dir() -> PathBuf {
    std::env::var_os("SGM_MODELS_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models"))
}

/// The model directory `model` names: a directory with `model_config.json`, or a shipped
/// model's name (`"hotel"`, `"sdd"`, `"sim"`, ...).
fn model_dir(model: &str) -> PyResult<PathBuf> {
    let path = Path::new(model);
    if path.join("model_config.json").is_file() {
        return Ok(path.to_path_buf());
    }
    if path.is_dir() {
        return Err(PyFileNotFoundError::new_err(format!(
            "{model}: a directory without model_config.json, so not a model directory"
        )));
    }
    let names: Vec<&str> = sgm_core::shipped::SHIPPED.iter().map(|(n, _)| *n).collect();
    if names.contains(&model) {
        let dir = models_dir().join(model);
        if dir.join("model_config.json").is_file() {
            return Ok(dir);
        }
        return Err(PyFileNotFoundError::new_err(format!(
            "shipped model {model:?}: not found at {} (set SGM_MODELS_DIR to the repository's \
             models/ folder, or pass a model directory)",
            dir.display()
        )));
    }
    Err(PyFileNotFoundError::new_err(format!(
        "{model:?}: neither a model directory nor a shipped model ({})",
        names.join(", ")
    )))
}

/// The backend named by `device`: `"cpu"` (the fastest CPU backend built in, as in the
/// binaries), `"ndarray"`, `"flex"`, `"wgpu"` or `"cuda"`, where this module was built with it.
fn device(device: &str) -> PyResult<Device> {
    sgm_core::device(device).map_err(|e| value_error(format!("device {device:?}: {e:#}")))
}

/// A host array whose length does not match its shape: this module's own bug, never the
/// caller's input.
fn shape_error(e: numpy::ndarray::ShapeError) -> PyErr {
    PyRuntimeError::new_err(e.to_string())
}

/// Loads a model directory in eval mode.
/// The decoding rules the Python flags ask for (`--scene-modes`, `--min-risk --cv-weight`).
fn decoding(
    scene_modes: bool,
    min_risk: bool,
    cv_weight: f32,
) -> PyResult<sgm_core::decoding::Decoding> {
    let top_mode = sgm_core::top_mode::TopModeConfig::new(cv_weight).map_err(value_error)?;
    Ok(sgm_core::decoding::Decoding {
        top_mode: min_risk.then_some(top_mode),
        scene_modes: scene_modes.then(sgm_core::scene_modes::SceneModesConfig::default),
    })
}

fn load(dir: &Path, device: &Device) -> PyResult<(SgmConfig, Sgm)> {
    let (config, model) = load_model(dir, device).map_err(|e| match e {
        sgm_model::CheckpointError::Io { .. } => PyFileNotFoundError::new_err(e.to_string()),
        _ => value_error(e),
    })?;
    Ok((config, model.valid()))
}

/// The streaming predictor of one model (`sgm.Predictor` wraps it).
#[pyclass(module = "sgm._sgm", name = "Predictor")]
struct Predictor {
    /// Boxed: the predictor (Burn's device) is over-aligned (64 bytes), and Python allocates
    /// its objects at 16.
    inner: Box<Mutex<sgm_model::Predictor>>,
    modes: usize,
    t_pred: usize,
    dt: f64,
    /// The decoding rules applied to every forecast (none unless asked for).
    decoding: sgm_core::decoding::Decoding,
}

impl Predictor {
    fn lock(&self) -> PyResult<std::sync::MutexGuard<'_, sgm_model::Predictor>> {
        self.inner
            .lock()
            .map_err(|_| PyRuntimeError::new_err("the predictor failed in another thread"))
    }
}

/// `(ids [M], paths [M, K, T', 2], probs [M, K], times [T'])`.
type ForecastArrays<'py> = (
    Bound<'py, PyArray1<i64>>,
    Bound<'py, PyArray4<f64>>,
    Bound<'py, PyArray2<f32>>,
    Bound<'py, PyArray1<f64>>,
);

#[pymethods]
impl Predictor {
    #[new]
    #[pyo3(signature = (model, device = "cpu", robot = None, max_unseen = 1.0, max_speed = 12.0, scene_modes = false, min_risk = false, cv_weight = 0.0))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        model: &str,
        device: &str,
        robot: Option<i64>,
        max_unseen: f64,
        max_speed: f64,
        scene_modes: bool,
        min_risk: bool,
        cv_weight: f32,
    ) -> PyResult<Self> {
        for (name, v) in [("max_unseen", max_unseen), ("max_speed", max_speed)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(value_error(format!(
                    "{name} must be a positive number, got {v}"
                )));
            }
        }
        let dir = model_dir(model)?;
        let device = self::device(device)?;
        let (config, model) = load(&dir, &device)?;
        let settings = PredictorSettings {
            max_unseen,
            max_speed,
            robot,
        };
        Ok(Self {
            inner: Box::new(Mutex::new(sgm_model::Predictor::new(
                model, &config, &device, settings,
            ))),
            modes: config.modes(),
            t_pred: config.t_pred,
            dt: config.dt,
            decoding: decoding(scene_modes, min_risk, cv_weight)?,
        })
    }

    /// Takes one frame: time `t` (s), ids `[N]` and positions `xy [N, 2]` (metres).
    fn update(
        &self,
        t: f64,
        ids: PyReadonlyArray1<i64>,
        xy: PyReadonlyArray2<f64>,
    ) -> PyResult<()> {
        let ids = ids.as_array();
        let xy = xy.as_array();
        if xy.ncols() != 2 || xy.nrows() != ids.len() {
            return Err(value_error(format!(
                "xy must be [N, 2] for N = {} ids, got {:?}",
                ids.len(),
                xy.shape()
            )));
        }
        let frame: Vec<Observation> = ids
            .iter()
            .zip(xy.rows())
            .map(|(&id, p)| Observation {
                id,
                x: p[0],
                y: p[1],
            })
            .collect();
        self.lock()?.update(t, &frame).map_err(value_error)
    }

    /// The forecast of everyone tracked, most probable mode first.
    fn forecast<'py>(&self, py: Python<'py>) -> PyResult<ForecastArrays<'py>> {
        let predictor = self.lock()?;
        let now = predictor.now();
        let mut forecasts = py
            .detach(|| predictor.forecast())
            .map_err(|e| PyRuntimeError::new_err(format!("reading the forecast: {e:?}")))?;
        if self.decoding.any() {
            self.decoding
                .apply_to_frame(&mut forecasts, &predictor.history());
        }
        let (m, k, tp) = (forecasts.len(), self.modes, self.t_pred);
        let mut paths = Vec::with_capacity(m * k * tp * 2);
        let mut probs = Vec::with_capacity(m * k);
        for f in &forecasts {
            for mode in &f.modes {
                probs.push(mode.probability);
                paths.extend(mode.path.iter().flatten());
            }
        }
        let times: Vec<f64> = match (forecasts.first(), now) {
            (Some(f), _) => f.times.clone(),
            (None, Some(now)) => (1..=tp).map(|s| now + s as f64 * self.dt).collect(),
            (None, None) => Vec::new(),
        };
        let ids: Vec<i64> = forecasts.iter().map(|f| f.id).collect();
        Ok((
            Array1::from(ids).into_pyarray(py),
            Array4::from_shape_vec((m, k, tp, 2), paths)
                .map_err(shape_error)?
                .into_pyarray(py),
            Array2::from_shape_vec((m, k), probs)
                .map_err(shape_error)?
                .into_pyarray(py),
            Array1::from(times).into_pyarray(py),
        ))
    }

    /// Forgets every track (the model stays loaded).
    fn reset(&self) -> PyResult<()> {
        self.lock()?.clear();
        Ok(())
    }

    /// The ids tracked now.
    fn tracked(&self) -> PyResult<Vec<i64>> {
        Ok(self.lock()?.tracked())
    }

    /// `(dt, T_obs, T', K)` of the model.
    fn grid(&self) -> PyResult<(f64, usize, usize, usize)> {
        let (dt, t_obs) = self.lock()?.grid();
        Ok((dt, t_obs, self.t_pred, self.modes))
    }
}

/// `(paths [B, N, K, T', 2], probs [B, N, K])`.
type BatchArrays<'py> = (Bound<'py, PyArray5<f32>>, Bound<'py, PyArray3<f32>>);

/// Forecasts of `[B, N, T_obs, 2]` scenes: `(paths [B, N, K, T', 2], probs [B, N, K])`.
#[pyfunction]
#[pyo3(signature = (model, positions, mask, device = "cpu", batch_size = 64))]
fn predict<'py>(
    py: Python<'py>,
    model: &str,
    positions: PyReadonlyArray4<'py, f32>,
    mask: PyReadonlyArray2<'py, bool>,
    device: &str,
    batch_size: usize,
) -> PyResult<BatchArrays<'py>> {
    let positions = positions.as_array();
    let mask = mask.as_array();
    let [b, n, t, two] = [0, 1, 2, 3].map(|i| positions.shape()[i]);
    if two != 2 || mask.shape() != [b, n] {
        return Err(value_error(format!(
            "positions must be [B, N, T_obs, 2] and mask [B, N]; got {:?} and {:?}",
            positions.shape(),
            mask.shape()
        )));
    }
    if batch_size == 0 {
        return Err(value_error("batch_size must be at least 1"));
    }
    for (s, row) in mask.rows().into_iter().enumerate() {
        let real = row.iter().filter(|&&m| m).count();
        if row.iter().skip(real).any(|&m| m) {
            return Err(value_error(format!(
                "mask[{s}]: padded agents must come after the real ones"
            )));
        }
    }
    if let Some((i, v)) = positions.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        let (s, rest) = (i / (n * t * 2), i % (n * t * 2));
        return Err(value_error(format!(
            "positions[{s}, {}, {}, {}] is {v}, not a finite number",
            rest / (t * 2),
            (rest / 2) % t,
            rest % 2
        )));
    }
    let dir = model_dir(model)?;
    let device = self::device(device)?;
    let (config, model) = load(&dir, &device)?;
    if t != config.t_obs {
        return Err(value_error(format!(
            "positions has T_obs = {t} steps, but {} observes {}",
            dir.display(),
            config.t_obs
        )));
    }
    let flat: Vec<f32> = positions.iter().copied().collect();
    let mask: Vec<bool> = mask.iter().copied().collect();
    let (k, tp) = (config.modes(), config.t_pred);
    let run = || -> Result<(Vec<f32>, Vec<f32>), String> {
        let mut paths = Vec::with_capacity(b * n * k * tp * 2);
        let mut probs = Vec::with_capacity(b * n * k);
        for start in (0..b).step_by(batch_size) {
            let len = batch_size.min(b - start);
            let x = &flat[start * n * t * 2..(start + len) * n * t * 2];
            let m = &mask[start * n..(start + len) * n];
            let x = Tensor::<4>::from_data(TensorData::new(x.to_vec(), [len, n, t, 2]), &device);
            let m = Tensor::<2, Bool>::from_data(TensorData::new(m.to_vec(), [len, n]), &device);
            let out = model.forward(SgmInput::new(x, m));
            let read = |t: TensorData| {
                t.convert::<f32>()
                    .try_into_vec::<f32>()
                    .map_err(|e| format!("{e:?}"))
            };
            probs.extend(read(out.probabilities().into_data())?);
            paths.extend(read(out.trajectories.into_data())?);
        }
        Ok((paths, probs))
    };
    let (paths, probs) = py.detach(run).map_err(PyRuntimeError::new_err)?;
    Ok((
        Array5::from_shape_vec((b, n, k, tp, 2), paths)
            .map_err(shape_error)?
            .into_pyarray(py),
        Array3::from_shape_vec((b, n, k), probs)
            .map_err(shape_error)?
            .into_pyarray(py),
    ))
}

/// The dataset of `scene`: an ETH/UCY scene, `"sdd"` or `"sim"`, with its default settings.
fn dataset(scene: &str) -> PyResult<DatasetConfig> {
    Ok(match scene {
        "sdd" => DatasetConfig::Sdd(SddConfig::default()),
        "sim" => DatasetConfig::Sim(SimConfig::default()),
        scene => DatasetConfig::EthUcy(EthUcyConfig::new(
            scene.parse::<EthUcyScene>().map_err(value_error)?,
        )),
    })
}

fn split(name: &str) -> PyResult<Split> {
    Split::ALL
        .into_iter()
        .find(|s| s.name() == name)
        .ok_or_else(|| {
            value_error(format!(
                "split {name:?}: expected \"train\", \"val\" or \"test\""
            ))
        })
}

/// A dataset error: `FileNotFoundError` where a file is missing, else `ValueError`.
fn data_error(e: anyhow::Error) -> PyErr {
    let missing = e.chain().any(|c| {
        matches!(
            c.downcast_ref::<sgm_data::DataError>(),
            Some(sgm_data::DataError::Missing { .. })
        ) || c
            .downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::NotFound)
    });
    if missing {
        PyFileNotFoundError::new_err(format!("{e:#}"))
    } else {
        value_error(format!("{e:#}"))
    }
}

/// `sgm-eval`'s scores of a model on a split, as the JSON text `sgm-eval --json` writes;
/// `min_risk` and `cv_weight` are `sgm-eval --min-risk --cv-weight W` (the most probable mode of
/// least expected ADE) and `scene_modes` is `sgm-eval --scene-modes` (most probable modes that
/// do not collide).
#[pyfunction]
#[pyo3(signature = (model, data_dir, scene = None, split = "test", device = "cpu", compare = true, scene_modes = false, min_risk = false, cv_weight = 0.0))]
#[allow(clippy::too_many_arguments)]
fn evaluate(
    py: Python<'_>,
    model: &str,
    data_dir: &str,
    scene: Option<&str>,
    split: &str,
    device: &str,
    compare: bool,
    scene_modes: bool,
    min_risk: bool,
    cv_weight: f32,
) -> PyResult<String> {
    let dir = model_dir(model)?;
    let data = scene.map(dataset).transpose()?;
    let split = self::split(split)?;
    let device = self::device(device)?;
    let data_dir = PathBuf::from(data_dir);
    let decoding = decoding(scene_modes, min_risk, cv_weight)?;
    let run = || -> anyhow::Result<String> {
        let options = sgm_core::ScoreOptions {
            dataset: data,
            split,
            compare,
            decoding,
            ..Default::default()
        };
        let scored = sgm_core::score_run(&dir, &data_dir, &device, &options)?;
        Ok(serde_json::to_string(&scored.report.json())?)
    };
    py.detach(run).map_err(data_error)
}

/// `(positions [W, N, T_obs + T', 2], mask [W, N], coord_scale [W])` of a split's windows,
/// padded to the largest; positions in model units (native units × coord_scale).
type WindowArrays<'py> = (
    Bound<'py, PyArray4<f32>>,
    Bound<'py, PyArray2<bool>>,
    Bound<'py, PyArray1<f64>>,
);

/// The benchmark windows of a split, as the model and `sgm-eval` read them.
#[pyfunction]
#[pyo3(signature = (data_dir, scene, split = "test"))]
fn windows<'py>(
    py: Python<'py>,
    data_dir: &str,
    scene: &str,
    split: &str,
) -> PyResult<WindowArrays<'py>> {
    let data = dataset(scene)?;
    let split = self::split(split)?;
    let data_dir = PathBuf::from(data_dir);
    let windows = py
        .detach(|| data.load(&data_dir, split))
        .map_err(|e| data_error(e.into()))?
        .windows;
    let w = windows.len();
    let n = windows.iter().map(|w| w.num_agents()).max().unwrap_or(0);
    let t = windows.first().map_or(0, |w| w.t_obs + w.t_pred);
    let mut positions = Vec::with_capacity(w * n * t * 2);
    let mut mask = Vec::with_capacity(w * n);
    let mut scale = Vec::with_capacity(w);
    for window in &windows {
        let real = window.num_agents();
        for i in 0..real {
            let track = window.track(i);
            positions.extend(track.iter().flat_map(|p| window.coord_scale.to_model(*p)));
        }
        positions.extend(std::iter::repeat_n(0.0, (n - real) * t * 2));
        mask.extend((0..n).map(|i| i < real));
        scale.push(f64::from(window.coord_scale.0));
    }
    Ok((
        Array4::from_shape_vec((w, n, t, 2), positions)
            .map_err(shape_error)?
            .into_pyarray(py),
        Array2::from_shape_vec((w, n), mask)
            .map_err(shape_error)?
            .into_pyarray(py),
        Array1::from(scale).into_pyarray(py),
    ))
}

/// The names of the shipped models and the folder they are looked up in.
#[pyfunction]
fn shipped_models() -> (Vec<&'static str>, String) {
    (
        sgm_core::shipped::SHIPPED.iter().map(|(n, _)| *n).collect(),
        models_dir().display().to_string(),
    )
}

/// The Rust side of the package's parity test: `path`'s `time,id,x,y` CSV read here and fed,
/// frame by frame, to [`sgm_model::Predictor`] with its default settings but `robot`; one JSON
/// object per frame, `{"time", "people": [{"id", "times", "modes": [{"probability", "path"}]}]}`,
/// at full precision.
#[pyfunction]
#[pyo3(signature = (model, path, device = "cpu", robot = None))]
fn reference_stream(
    py: Python<'_>,
    model: &str,
    path: &str,
    device: &str,
    robot: Option<i64>,
) -> PyResult<String> {
    let dir = model_dir(model)?;
    let device = self::device(device)?;
    let text = std::fs::read_to_string(path)
        .map_err(|e| PyFileNotFoundError::new_err(format!("{path}: {e}")))?;
    let mut frames: Vec<(f64, Vec<Observation>)> = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let parse = |j: usize| -> PyResult<f64> {
            f.get(j)
                .and_then(|v| v.trim().parse().ok())
                .ok_or_else(|| value_error(format!("{path}:{}: field {j} is not a number", i + 1)))
        };
        let (t, id, x, y) = (parse(0)?, parse(1)? as i64, parse(2)?, parse(3)?);
        match frames.last_mut() {
            Some((time, rows)) if *time == t => rows.push(Observation { id, x, y }),
            _ => frames.push((t, vec![Observation { id, x, y }])),
        }
    }
    let (config, model) = load(&dir, &device)?;
    let run = || -> Result<String, String> {
        let settings = PredictorSettings {
            robot,
            ..PredictorSettings::default()
        };
        let mut p = sgm_model::Predictor::new(model, &config, &device, settings);
        let mut out = String::new();
        for (t, rows) in &frames {
            p.update(*t, rows).map_err(|e| e.to_string())?;
            let people: Vec<serde_json::Value> = p
                .forecast()
                .map_err(|e| format!("{e:?}"))?
                .iter()
                .map(|f| {
                    let modes: Vec<serde_json::Value> = f
                        .modes
                        .iter()
                        .map(|m| serde_json::json!({"probability": m.probability, "path": m.path}))
                        .collect();
                    serde_json::json!({"id": f.id, "times": f.times, "modes": modes})
                })
                .collect();
            out += &serde_json::json!({"time": t, "people": people}).to_string();
            out.push('\n');
        }
        Ok(out)
    };
    py.detach(run).map_err(value_error)
}

/// The extension module.
#[pymodule]
fn _sgm(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Predictor>()?;
    m.add_function(wrap_pyfunction!(predict, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(windows, m)?)?;
    m.add_function(wrap_pyfunction!(shipped_models, m)?)?;
    m.add_function(wrap_pyfunction!(reference_stream, m)?)?;
    Ok(())
}
