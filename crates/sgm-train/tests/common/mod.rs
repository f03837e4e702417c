//! Shared by the trainer's integration tests: a tiny tracks dataset and its config (resume and
//! wgpu runs), a small synthetic batch with a model config that makes a training step
//! deterministic (no permutation noise), and helpers to compare two models.

#![allow(dead_code)]

use std::path::{Path, PathBuf};

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::prelude::*;
use sgm_data::{AgentInfo, CoordScale, Unit, Window};
use sgm_model::SgmConfig;
use sgm_train::{Precision, StepConfig, TrainConfig, TrainFile, TrainOptions};

/// Six walkers on gently curving paths, `frames` frames, written as a tracks CSV.
pub fn write_tracks(path: &Path, frames: usize, phase: f32, scale: f32) {
    let mut s = String::from("frame,agent,x,y\n");
    for f in 0..frames {
        for a in 0..6 {
            let t = f as f32 * 0.4;
            let heading = a as f32 * 1.05 + phase;
            let x = (a as f32 - 2.5) * 1.5
                + t * 1.1 * heading.cos()
                + 0.05 * (t * 0.7 + a as f32).sin();
            let y = (a % 2) as f32 * 2.0 + t * 1.1 * heading.sin();
            s += &format!("{f},{a},{:.4},{:.4}\n", x * scale, y * scale);
        }
    }
    std::fs::write(path, s).unwrap();
}

/// A `[model]` section small enough that a toy run trains in seconds.
pub const TINY_MODEL: &str = "[model]
preset = \"cpu\"
d_model = 16
d_embed = 8
d_state = 4
modes = 3
decoder_hidden = 8
max_communities = 3
";

pub fn config(dir: &Path, extra: &str) -> TrainFile {
    write_tracks(&dir.join("train.csv"), 40, 0.0, 1.0);
    write_tracks(&dir.join("val.csv"), 20, 0.3, 1.0);
    let text = format!(
        r#"
[data]
dataset = "tracks"
name = "toy"
train = ["train.csv"]
val = ["val.csv"]
frame_step = 1
dt = 0.4
t_obs = 4
t_pred = 3

{TINY_MODEL}
[train]
batch_size = 8
lr = 3e-3
min_lr = 1e-5
warmup_epochs = 1
{extra}
"#
    );
    TrainFile::parse(&text, "toy.toml").unwrap()
}

/// Burn's random generator is per process: runs in parallel test threads would interleave
/// their draws, so these tests take turns (a real run is one process).
pub fn serial() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

pub fn options(cfg: &TrainFile, data: &Path, out: &Path) -> TrainOptions {
    TrainOptions {
        config: cfg.clone(),
        data_dir: data.to_path_buf(),
        out: out.to_path_buf(),
        resume: false,
        quiet: true,
        stop_after_steps: None,
        stop: None,
    }
}

/// metrics.csv without the wall-time column.
pub fn metrics(out: &Path) -> Vec<String> {
    std::fs::read_to_string(out.join("metrics.csv"))
        .unwrap()
        .lines()
        .map(|l| l.rsplit_once(',').unwrap().0.to_string())
        .collect()
}

/// The cpu preset (d 64, K 20) at the paper's 8 + 12 steps, without permutation noise, so
/// that a training step draws no random number and two backends can be compared.
pub fn model_config() -> SgmConfig {
    SgmConfig::cpu()
        .with_t_obs(8)
        .with_t_pred(12)
        .with_dt(0.4)
        .edited(|c| c.prioritizer.perm_noise = 0.0)
}

/// A step of the default losses and clip at lr 1e-3 in f32, its permutation noise seeded by
/// `seed`.
pub fn step_config(seed: u64) -> StepConfig {
    let tc = TrainConfig::default();
    StepConfig {
        loss: tc.loss(),
        lr: 1e-3,
        clip_norm: tc.clip_norm,
        precision: Precision::F32,
        seed,
    }
}

/// `model` moved off its initialisation: the motion prior's zero-initialised layers (the mode
/// heads' and MLP_prob's last layers) drawn at random and random anchors, so that every
/// parameter upstream gets a gradient (at the exact initialisation only those layers do).
pub fn off_init(mut model: sgm_model::Sgm, device: &Device) -> sgm_model::Sgm {
    use burn::tensor::Distribution;
    let random = |shape: [usize; 3]| {
        Param::from_tensor(Tensor::<3>::random(
            shape,
            Distribution::Uniform(-0.1, 0.1),
            device,
        ))
    };
    let d = &mut model.decoder;
    d.head_w2 = random(d.head_w2.dims());
    d.head_b2 = random(d.head_b2.dims());
    let last = d.prob.linears.last_mut().unwrap();
    let [i, o] = last.weight.dims();
    last.weight = Param::from_tensor(Tensor::<2>::random(
        [i, o],
        Distribution::Uniform(-0.1, 0.1),
        device,
    ));
    let (k, tp) = (d.modes(), d.t_pred);
    let anchors = sgm_model::Anchors {
        modes: k,
        t_pred: tp,
        offsets: (0..k * tp * 2)
            .map(|v| (v as f32 * 0.7).sin() * 0.3)
            .collect(),
        weights: vec![1.0 / k as f32; k],
    };
    model.set_anchors(&anchors);
    model
}

/// Two scenes of 5 and 3 walkers on gently curving paths (the second is padded in a batch).
pub fn windows() -> Vec<Window> {
    (0..2)
        .map(|s| {
            let n = if s == 0 { 5 } else { 3 };
            let t_len = 20;
            let mut positions = Vec::new();
            for a in 0..n {
                for t in 0..t_len {
                    let tt = t as f32 * 0.4;
                    let heading = a as f32 * 1.3 + s as f32 * 0.4;
                    positions.push([
                        (a as f32 - 2.0) * 1.2
                            + tt * 1.1 * heading.cos()
                            + 0.1 * (0.8 * tt + a as f32).sin(),
                        (a % 2) as f32 * 1.5 + tt * 1.1 * heading.sin(),
                    ]);
                }
            }
            Window {
                scene: format!("toy{s}"),
                source: "synthetic".into(),
                frames: (0..t_len as i64).collect(),
                t_obs: 8,
                t_pred: 12,
                dt: 0.4,
                unit: Unit::Meters,
                coord_scale: CoordScale::IDENTITY,
                agents: (0..n as i64).map(AgentInfo::pedestrian).collect(),
                positions,
            }
        })
        .collect()
}

struct Collect(Vec<(String, Vec<f32>)>, Vec<String>);

impl ModuleVisitor for Collect {
    fn enter_module(&mut self, name: &str, _: &str) {
        self.1.push(name.to_string());
    }
    fn exit_module(&mut self, _: &str, _: &str) {
        self.1.pop();
    }
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let v = param
            .val()
            .into_data()
            .convert::<f32>()
            .try_to_vec::<f32>()
            .unwrap();
        self.0.push((self.1.join("."), v));
    }
}

struct GradOf<'a>(&'a GradientsParams, Vec<Vec<f32>>);

impl ModuleVisitor for GradOf<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let n = param.val().shape().num_elements();
        self.1
            .push(self.0.get::<D>(param.id).map_or(vec![0.0; n], flat));
    }
}

/// The gradient of every float parameter of `module`, in [`params`]' order (zeros where
/// `grads` has none).
pub fn grads_by_param<M: Module>(module: &M, grads: &GradientsParams) -> Vec<Vec<f32>> {
    let mut v = GradOf(grads, Vec::new());
    module.visit(&mut v);
    v.1
}

/// Every float parameter of `module`, by path, as f32.
pub fn params<M: Module>(module: &M) -> Vec<(String, Vec<f32>)> {
    let mut c = Collect(Vec::new(), Vec::new());
    module.visit(&mut c);
    c.0
}

/// A tensor as a flat f32 vector.
pub fn flat<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_to_vec::<f32>().unwrap()
}

/// The largest of `values`, NaN if any is NaN (so that a NaN never passes a `<=` check;
/// `f32::max` would drop it).
fn largest(values: impl Iterator<Item = f32>) -> f32 {
    values.fold(0.0, |m, v| {
        if v.is_nan() || m.is_nan() {
            f32::NAN
        } else {
            m.max(v)
        }
    })
}

/// Largest |a - b| / (atol + rtol·|b|) over two equally long vectors; ≤ 1 means "within".
pub fn worst(a: &[f32], b: &[f32], atol: f32, rtol: f32) -> f32 {
    assert_eq!(a.len(), b.len(), "lengths differ");
    largest(
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs() / (atol + rtol * y.abs())),
    )
}

/// Largest absolute difference.
pub fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len(), "lengths differ");
    largest(a.iter().zip(b).map(|(x, y)| (x - y).abs()))
}

/// Every config the repository ships (`configs/**/*.toml`), sorted.
pub fn shipped_configs() -> Vec<PathBuf> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                walk(&path, out);
            } else if path.extension().is_some_and(|e| e == "toml") {
                out.push(path);
            }
        }
    }
    let mut paths = Vec::new();
    walk(&configs_dir(), &mut paths);
    paths.sort();
    paths
}

/// The repository's `configs/`.
pub fn configs_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs")
}
