//! One optimisation step, in full (f32) or mixed (f16) precision.
//!
//! ```text
//! f32:        L = loss(model(batch)) → finite? → ∇ → global-norm clip → AdamW
//! mixed_f16:  L = loss(half_mixers(model)(batch))  (Mamba projections in f16, rest in f32)
//!             → finite? → ∇(s·L) → g / s → finite?
//!             ├ no:  skip the step, s ← s/2                         (dynamic loss scaling)
//!             └ yes: clip, AdamW on the f32 weights; s ← 2s after 2000 good steps
//! ```
//!
//! Mixed precision keeps the weights and the AdamW moments in f32 (so a mixed run's checkpoints
//! are plain f32 checkpoints) and runs each Mamba mixer's projections in f16 through a cast
//! working copy ([`sgm_model::precision`]), as mamba_ssm does under PyTorch AMP with
//! `GradScaler` (Micikevicius et al., "Mixed Precision Training", ICLR 2018). It needs a backend
//! with f16 arithmetic (wgpu on an adapter with `shader-f16`, CUDA); on the others
//! [`Precision::check`] is an error that says so.

use anyhow::{Result, bail};
use burn::optim::{GradientsAccumulator, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use burn::tensor::{DType, FloatDType};
use serde::{Deserialize, Serialize};
pub use sgm_core::forecast::model_input;
use sgm_data::{SceneBatch, Window};
use sgm_model::precision::half_mixers;
use sgm_model::{LossConfig, LossTerms, Sgm, SgmInput, total_loss};

use crate::clip::{clip_global_norm, scale_grads};

/// Arithmetic of the forward and backward passes (`train.precision`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
#[value(rename_all = "snake_case")]
pub enum Precision {
    /// Everything in f32 (default; the only choice on ndarray and flex).
    #[default]
    F32,
    /// Mamba projections in f16, f32 weights, optimiser and scan, dynamic loss scaling.
    MixedF16,
}

impl Precision {
    /// Whether `device` can run this precision; the error names the config key.
    pub fn check(self, device: &Device, device_name: &str) -> Result<()> {
        if self == Precision::MixedF16 && !device.supports_dtype(DType::F16) {
            bail!(
                "train.precision = \"mixed_f16\": the {device_name} device has no f16 arithmetic; use --device wgpu on a GPU with shader-f16 (or precision = \"f32\")"
            );
        }
        Ok(())
    }

    /// The model the forward pass runs: `model` itself in f32; in mixed precision a copy whose
    /// Mamba projections are f16, still connected to `model` in the autodiff graph.
    pub fn working(self, model: Sgm) -> Sgm {
        match self {
            Precision::F32 => model,
            Precision::MixedF16 => half_mixers(model),
        }
    }
}

/// Dynamic loss scale of mixed precision: PyTorch `GradScaler`'s rule (halve on overflow,
/// double after 2000 finite steps), started at 2¹⁵ rather than 2¹⁶ since the gradients that
/// reach the f16 projections carry the factor and f16 ends at 65504.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LossScale {
    /// Current scale s.
    pub scale: f64,
    /// Finite steps since the last change of s.
    pub good_steps: usize,
}

impl Default for LossScale {
    fn default() -> Self {
        Self {
            scale: 32768.0,
            good_steps: 0,
        }
    }
}

impl LossScale {
    /// Good steps before the scale doubles.
    pub const GROWTH_INTERVAL: usize = 2000;
    /// Below this the gradients overflow even unscaled: the run is diverging, not the scale.
    pub const MIN_SCALE: f64 = 1.0;

    /// Records whether this step's unscaled gradients were finite; returns whether to apply
    /// the step (`false`: skip it), or an error when the scale has collapsed.
    pub fn update(&mut self, finite: bool) -> Result<bool, StepError> {
        if finite {
            self.good_steps += 1;
            if self.good_steps >= Self::GROWTH_INTERVAL {
                self.scale *= 2.0;
                self.good_steps = 0;
            }
            return Ok(true);
        }
        self.scale *= 0.5;
        self.good_steps = 0;
        if self.scale < Self::MIN_SCALE {
            return Err(StepError::ScaleCollapsed(self.scale));
        }
        Ok(false)
    }
}

/// What one step did.
#[derive(Debug, Clone, PartialEq)]
pub struct StepStats {
    /// Total, regression, probability and community loss of the batch (unscaled).
    pub losses: [f32; 4],
    /// Global gradient norm before clipping (unscaled); NaN for a skipped step.
    pub grad_norm: f64,
    /// Mixed precision: the gradients overflowed, the step was skipped and the scale halved.
    pub skipped: bool,
}

/// Why a step stopped the run.
#[derive(Debug, Clone, PartialEq)]
pub enum StepError {
    /// The loss itself is not finite.
    NonFiniteLoss([f32; 4]),
    /// An f32 gradient is not finite.
    NonFiniteGradient,
    /// Mixed precision kept overflowing until the loss scale fell below [`LossScale::MIN_SCALE`].
    ScaleCollapsed(f64),
    /// Reading a value back from the device failed.
    Read(String),
}

impl std::fmt::Display for StepError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StepError::NonFiniteLoss(v) => write!(
                f,
                "non-finite loss (total {}, reg {}, prob {}, comm {})",
                v[0], v[1], v[2], v[3]
            ),
            StepError::NonFiniteGradient => write!(f, "non-finite gradient norm"),
            StepError::ScaleCollapsed(s) => write!(
                f,
                "f16 gradients overflow even at loss scale {s}: the run diverges (try precision = \"f32\" or a lower lr)"
            ),
            StepError::Read(e) => write!(f, "reading the loss back: {e}"),
        }
    }
}

impl std::error::Error for StepError {}

/// The fixed inputs of a step.
#[derive(Debug, Clone)]
pub struct StepConfig {
    /// Loss weights.
    pub loss: LossConfig,
    /// Learning rate of this step.
    pub lr: f64,
    /// Global-norm clip.
    pub clip_norm: f64,
    /// Arithmetic.
    pub precision: Precision,
    /// This step's seed: shard s draws its permutation noise from a seed derived from it and s
    /// (so a step draws the same noise whichever thread runs first).
    pub seed: u64,
}

/// The noise seed of shard `s` of a step seeded `seed` (SplitMix64's finaliser, so nearby
/// steps and shards get unrelated streams).
pub fn shard_seed(seed: u64, s: usize) -> u64 {
    let mut z = seed ^ (s as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The training loss of `model` on `batch` (design §8); `noise_seed` seeds the permutation
/// noise (`None`: the device's generator).
pub fn batch_loss(
    model: &Sgm,
    batch: &SceneBatch,
    loss: &LossConfig,
    noise_seed: Option<u64>,
) -> LossTerms {
    let out = model.forward(SgmInput {
        noise_seed,
        ..model_input(batch)
    });
    total_loss(
        out.trajectories,
        out.logits,
        out.community_loss,
        batch.future(),
        batch.mask.clone(),
        loss,
    )
}

/// Total, regression, probability and community loss, read back to the host.
pub fn flat_losses(terms: &LossTerms) -> Result<Vec<f32>, String> {
    Tensor::cat(
        vec![
            terms.total.clone().detach(),
            terms.regression.clone().detach(),
            terms.probability.clone().detach(),
            terms.community.clone().detach(),
        ],
        0,
    )
    .into_data()
    .convert::<f32>()
    .try_to_vec::<f32>()
    .map_err(|e| format!("{e:?}"))
}

/// The batch of `windows` split into at most `shards` contiguous parts of nearly equal scene
/// counts (each padded to its own largest scene), for [`train_step`].
pub fn shard_batches(
    windows: &[Window],
    shards: usize,
    device: &Device,
) -> sgm_data::Result<Vec<SceneBatch>> {
    let mut start = 0;
    shard_sizes(windows.len(), shards)
        .into_iter()
        .map(|len| {
            let part = &windows[start..start + len];
            start += len;
            SceneBatch::from_windows(part, device)
        })
        .collect()
}

/// The scene counts of the contiguous parts [`shard_batches`] splits `scenes` scenes into: at
/// most `shards` parts (at least one), the first `scenes % parts` one scene larger.
pub fn shard_sizes(scenes: usize, shards: usize) -> Vec<usize> {
    let parts = shards.clamp(1, scenes.max(1));
    (0..parts)
        .map(|p| scenes / parts + usize::from(p < scenes % parts))
        .collect()
}

/// One shard's contribution to a step: its share-weighted loss values and its gradients.
struct ShardGrads {
    /// Total, regression, probability and community loss, each weighted by its share, so that
    /// the shards' values sum to the batch's.
    losses: [f64; 4],
    grads: GradientsParams,
}

/// The real agents and the scenes of each shard, and of the batch.
fn shares(shards: &[SceneBatch]) -> Vec<(f64, f64)> {
    let agents = |b: &SceneBatch| b.num_agents.iter().sum::<usize>().max(1) as f64;
    let all_agents: f64 = shards.iter().map(agents).sum();
    let all_scenes: usize = shards.iter().map(|b| b.num_agents.len()).sum();
    shards
        .iter()
        .map(|b| {
            (
                agents(b) / all_agents,
                b.num_agents.len() as f64 / all_scenes as f64,
            )
        })
        .collect()
}

/// Loss and gradients of `model` on shard `index`; `share` is (agent share, scene share),
/// (1, 1) for an unsplit batch.
fn shard_grads(
    model: &Sgm,
    batch: &SceneBatch,
    (index, share): (usize, (f64, f64)),
    cfg: &StepConfig,
    scale: f64,
) -> Result<ShardGrads, StepError> {
    let working = cfg.precision.working(model.clone());
    let mut terms = batch_loss(
        &working,
        batch,
        &cfg.loss,
        Some(shard_seed(cfg.seed, index)),
    );
    let (a, c) = share;
    if share != (1.0, 1.0) {
        // The shard's part of the batch's L, read back and differentiated below.
        terms.total = terms.shard_objective(a, c, &cfg.loss);
    }
    let read = flat_losses(&terms).map_err(StepError::Read)?;
    if read.iter().any(|v| !v.is_finite()) {
        return Err(StepError::NonFiniteLoss([
            read[0], read[1], read[2], read[3],
        ]));
    }
    let objective = if cfg.precision == Precision::MixedF16 {
        terms.total.cast(FloatDType::F32) * scale
    } else {
        terms.total
    };
    Ok(ShardGrads {
        losses: [
            read[0] as f64,
            a * read[1] as f64,
            a * read[2] as f64,
            c * read[3] as f64,
        ],
        grads: GradientsParams::from_grads(objective.backward(), model),
    })
}

/// The batch's losses (total, regression, probability, community) and its gradient, the sum
/// of its shards'. Several shards run in parallel, one thread each on its own fork of the
/// model (Burn merges autodiff graphs that share parameter nodes under one lock), weighted by
/// [`LossTerms::shard_objective`] so that the summed gradient is the whole batch's; the sum
/// runs in shard order and each shard's noise has its own seed, so the result is deterministic
/// for a given split. In mixed precision the gradient is still multiplied by `scale`.
///
/// [`LossTerms::shard_objective`]: sgm_model::LossTerms::shard_objective
pub fn gradients(
    model: &Sgm,
    shards: &[SceneBatch],
    cfg: &StepConfig,
    scale: f64,
) -> Result<([f32; 4], GradientsParams), StepError> {
    assert!(!shards.is_empty(), "gradients: no shard");
    let results: Vec<Result<ShardGrads, StepError>> = if shards.len() == 1 {
        vec![shard_grads(model, &shards[0], (0, (1.0, 1.0)), cfg, scale)]
    } else {
        let device = shards[0].positions.device();
        let forks: Vec<Sgm> = shards.iter().map(|_| model.clone().fork(&device)).collect();
        std::thread::scope(|scope| {
            let handles: Vec<_> = forks
                .into_iter()
                .zip(shards)
                .zip(shares(shards).into_iter().enumerate())
                .map(|((fork, batch), share)| {
                    scope.spawn(move || shard_grads(&fork, batch, share, cfg, scale))
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
                .collect()
        })
    };
    let mut losses = [0.0f64; 4];
    let mut sum = GradientsAccumulator::<Sgm>::new();
    for r in results {
        let shard = r?;
        for (l, v) in losses.iter_mut().zip(shard.losses) {
            *l += v;
        }
        sum.accumulate(model, shard.grads);
    }
    Ok((losses.map(|v| v as f32), sum.grads()))
}

/// Runs one step on a batch given as one or more shards of its scenes (batches on the
/// autodiff device; see [`gradients`]) and returns the updated model. `scale` is used and
/// updated in mixed precision only. On an error the model is dropped: the caller's last
/// checkpoint is the state to go back to.
pub fn train_step(
    model: Sgm,
    optim: &mut ModuleOptimizer,
    shards: &[SceneBatch],
    cfg: &StepConfig,
    scale: &mut LossScale,
) -> Result<(Sgm, StepStats), StepError> {
    let loss_scale = scale.scale;
    let (losses, mut grads) = gradients(&model, shards, cfg, loss_scale)?;

    let mixed = cfg.precision == Precision::MixedF16;
    if mixed {
        scale_grads(&model, &mut grads, 1.0 / loss_scale);
    }
    let norm = clip_global_norm(&model, &mut grads, cfg.clip_norm);
    if !mixed && !norm.is_finite() {
        return Err(StepError::NonFiniteGradient);
    }
    if mixed && !scale.update(norm.is_finite())? {
        return Ok((
            model,
            StepStats {
                losses,
                grad_norm: f64::NAN,
                skipped: true,
            },
        ));
    }
    let model = optim.step(cfg.lr, model, grads);
    Ok((
        model,
        StepStats {
            losses,
            grad_norm: norm,
            skipped: false,
        },
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loss_scale_halves_on_overflow_grows_after_the_interval_and_collapses_below_one() {
        let mut s = LossScale::default();
        assert_eq!(s.update(false), Ok(false));
        assert_eq!(s.scale, 16384.0);
        for _ in 0..LossScale::GROWTH_INTERVAL - 1 {
            assert_eq!(s.update(true), Ok(true));
        }
        assert_eq!(s.scale, 16384.0);
        assert_eq!(s.update(true), Ok(true));
        assert_eq!((s.scale, s.good_steps), (32768.0, 0));
        // An overflow resets the count of good steps.
        s.update(true).unwrap();
        s.update(false).unwrap();
        assert_eq!((s.scale, s.good_steps), (16384.0, 0));
        let mut tiny = LossScale {
            scale: 1.0,
            good_steps: 3,
        };
        assert_eq!(tiny.update(false), Err(StepError::ScaleCollapsed(0.5)));
    }

    #[test]
    fn mixed_precision_on_ndarray_is_an_error_naming_the_key() {
        #[allow(deprecated)]
        let device = Device::ndarray();
        assert!(Precision::F32.check(&device, "ndarray").is_ok());
        let e = Precision::MixedF16.check(&device, "ndarray").unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("train.precision") && msg.contains("ndarray"),
            "{msg}"
        );
    }

    #[test]
    fn working_copy_in_f32_is_the_model_itself() {
        #[allow(deprecated)]
        let device = Device::ndarray();
        let model = sgm_model::SgmConfig::tiny().init(&device);
        let scan = |m: &Sgm| {
            m.global_scan
                .as_ref()
                .unwrap()
                .layer
                .mixer
                .in_proj
                .weight
                .id
        };
        let id = scan(&model);
        let w = Precision::F32.working(model);
        assert_eq!(scan(&w), id);
        assert_eq!(
            w.global_scan
                .unwrap()
                .layer
                .mixer
                .in_proj
                .weight
                .val()
                .dtype(),
            DType::F32
        );
    }
}
