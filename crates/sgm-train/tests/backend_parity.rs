//! Every other backend against ndarray, the CPU reference: flex (the binaries' CPU default, in
//! the default build) and the GPU (`--features wgpu`, where CI uses Mesa's lavapipe, a Vulkan
//! device on the CPU; or `cuda` with `SGM_TEST_GPU=cuda`). The same weights, saved on ndarray
//! and loaded on the other backend, give, in f32 on both sides:
//!
//! | quantity                                   | tolerance                                    |
//! |--------------------------------------------|----------------------------------------------|
//! | forward: trajectories and mode logits      | \|a − b\| ≤ 1e-4 + 1e-3·\|b\|                  |
//! | the four loss terms, global gradient norm  | relative 1e-3                                |
//! | each parameter's gradient                  | \|a − b\| ≤ 1e-3·max\|g\| of that tensor + 1e-7 |
//! | each weight after one AdamW step (lr 1e-3) | 1e-6 + 1e-6 where \|g\| > 1% of its tensor's max; 2·lr + 1e-6 elsewhere |
//!
//! The differences come from the order of floating-point sums (GPU reductions, matmul tiling,
//! flex's and ndarray's GEMMs) and the shader's `exp`/`log`. AdamW's first step moves each weight by about lr·sign(g), so a
//! weight whose gradient is at rounding level may move in opposite directions on the two
//! backends: hence the two bounds of the last row. Seen on lavapipe (Mesa 22.3): forward
//! within 0.2 % of its tolerance, weights after the step within 1.2e-7.
//!
//! Mixed precision (f16 Mamba projections, see `sgm_model::precision`): the f16 forward of f32
//! weights stays within 1e-3·max|trajectory| of the f32 reference, and eight mixed steps keep
//! f32 weights, finite gradients, and lower the loss of their batch.

mod common;

use burn::module::Module;
use burn::optim::GradientsParams;
use burn::prelude::*;
#[cfg(any(feature = "wgpu", feature = "cuda"))]
use burn::tensor::DType;
#[cfg(feature = "wgpu")]
use burn::tensor::DeviceType;
use common::{flat, grads_by_param, max_abs_diff, model_config, params, windows, worst};
use sgm_data::SceneBatch;
use sgm_model::{Sgm, SgmInput, load_model, save_model};
use sgm_train::step::{batch_loss, flat_losses, model_input};
use sgm_train::train_loop::optimizer;
use sgm_train::{LossScale, Precision, StepConfig, TrainConfig, train_step};

/// The GPU backend under test: `cuda` where `SGM_TEST_GPU=cuda`, else `wgpu`.
#[cfg(any(feature = "wgpu", feature = "cuda"))]
fn gpu_name() -> &'static str {
    if std::env::var("SGM_TEST_GPU").as_deref() == Ok("cuda") {
        "cuda"
    } else {
        "wgpu"
    }
}

/// The wgpu device, or `None` (the test says SKIPPED) where the machine has no adapter, unless
/// `SGM_REQUIRE_WGPU` is set: `.ci/run` sets it after installing lavapipe, so CI cannot skip.
///
/// With `SGM_TEST_GPU=cuda` (a build with the `cuda` feature; `scripts/gpu_check.sh` sets it) the
/// same tests run on CUDA's first GPU instead.
#[cfg(any(feature = "wgpu", feature = "cuda"))]
fn gpu() -> Option<Device> {
    if std::env::var("SGM_TEST_GPU").as_deref() == Ok("cuda") {
        #[cfg(feature = "cuda")]
        return Some(Device::cuda(0));
        #[cfg(not(feature = "cuda"))]
        panic!("SGM_TEST_GPU=cuda in a build without the `cuda` feature");
    }
    #[cfg(not(feature = "wgpu"))]
    {
        println!("SKIPPED: SGM_TEST_GPU is not `cuda` and wgpu is not built");
        return None;
    }
    #[cfg(feature = "wgpu")]
    if Device::enumerate(DeviceType::Wgpu).into_vec().is_empty() {
        assert!(
            std::env::var_os("SGM_REQUIRE_WGPU").is_none(),
            "SGM_REQUIRE_WGPU is set but wgpu finds no adapter (Debian: apt-get install mesa-vulkan-drivers)"
        );
        println!(
            "SKIPPED: wgpu finds no adapter (on a CPU-only Debian machine: apt-get install mesa-vulkan-drivers)"
        );
        return None;
    }
    #[cfg(feature = "wgpu")]
    Some(Device::wgpu(DeviceKind::DefaultDevice))
}

/// [`gpu`] where its adapter has f16 (lavapipe does), else `None` with SKIPPED.
#[cfg(any(feature = "wgpu", feature = "cuda"))]
fn gpu_f16() -> Option<Device> {
    let gpu = gpu()?;
    if let Err(e) = Precision::MixedF16.check(&gpu, gpu_name()) {
        assert!(std::env::var_os("SGM_REQUIRE_WGPU").is_none(), "{e}");
        println!("SKIPPED: this wgpu adapter has no f16 ({e})");
        return None;
    }
    Some(gpu)
}

fn ndarray() -> Device {
    #[allow(deprecated)]
    Device::ndarray()
}

fn forward(model: &Sgm, device: &Device) -> (Vec<f32>, Vec<f32>) {
    let batch = SceneBatch::from_windows(&windows(), device).unwrap();
    let out = model.forward(model_input(&batch));
    (flat(out.trajectories), flat(out.logits))
}

/// Loss terms and every parameter's gradient on the training batch.
fn gradients(model: &Sgm, device: &Device) -> (Vec<f32>, Vec<Vec<f32>>) {
    let batch = SceneBatch::from_windows(&windows(), device).unwrap();
    let terms = batch_loss(model, &batch, &TrainConfig::default().loss(), None);
    let losses = flat_losses(&terms).unwrap();
    let grads = GradientsParams::from_grads(terms.total.backward(), model);
    (losses, grads_by_param(model, &grads))
}

#[cfg(feature = "flex")]
#[test]
fn ndarray_and_flex_agree_on_forward_gradients_and_one_training_step() {
    agree(Device::flex(), "flex");
}

#[cfg(any(feature = "wgpu", feature = "cuda"))]
#[test]
fn ndarray_and_the_gpu_agree_on_forward_gradients_and_one_training_step() {
    let Some(gpu) = gpu() else { return };
    agree(gpu, gpu_name());
}

/// Forward, loss terms, every gradient and one AdamW step on ndarray and on `gpu` (called
/// `name`), from the same saved weights, within the tolerances of the table above.
fn agree(gpu: Device, name: &str) {
    let cfg = model_config();
    let cpu = ndarray();
    cpu.seed(11);
    let ad = cpu.clone().autodiff();
    let reference = common::off_init(cfg.init(&ad), &ad);
    let dir = tempfile::tempdir().unwrap();
    save_model(dir.path(), &cfg, &reference.valid()).unwrap();
    let (_, on_gpu) = load_model(dir.path(), &gpu.clone().autodiff()).unwrap();

    // Forward (inference mode).
    let (traj_c, logit_c) = forward(&reference.valid(), &cpu);
    let (traj_g, logit_g) = forward(&on_gpu.valid(), &gpu);
    let (wt, wl) = (
        worst(&traj_g, &traj_c, 1e-4, 1e-3),
        worst(&logit_g, &logit_c, 1e-4, 1e-3),
    );
    println!(
        "forward: trajectories max |Δ| {:.2e} ({wt:.3} of tolerance), logits max |Δ| {:.2e} ({wl:.3})",
        max_abs_diff(&traj_g, &traj_c),
        max_abs_diff(&logit_g, &logit_c)
    );
    assert!(wt <= 1.0 && wl <= 1.0, "forward passes differ");
    assert!(
        traj_c.iter().any(|v| *v != 0.0),
        "a forward of zeros proves nothing"
    );

    // Loss and gradients (training mode).
    let (loss_c, grads_c) = gradients(&reference, &cpu.clone().autodiff());
    let (loss_g, grads_g) = gradients(&on_gpu, &gpu.clone().autodiff());
    println!("loss terms: ndarray {loss_c:?}, {name} {loss_g:?}");
    assert!(worst(&loss_g, &loss_c, 1e-6, 1e-3) <= 1.0, "losses differ");
    let names = params(&reference);
    let mut nonzero = 0;
    for ((gc, gg), (name, _)) in grads_c.iter().zip(&grads_g).zip(&names) {
        let scale = gc.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        nonzero += usize::from(scale > 0.0);
        let d = max_abs_diff(gg, gc);
        assert!(
            d <= 1e-3 * scale + 1e-7,
            "{name}: gradients differ by {d:.3e} (largest |g| {scale:.3e})"
        );
    }
    assert!(
        nonzero * 10 >= names.len() * 9,
        "only {nonzero} of {} gradients are non-zero",
        names.len()
    );

    // One optimiser step through the trainer's own step function.
    let tc = TrainConfig::default();
    let step = StepConfig {
        loss: tc.loss(),
        lr: 1e-3,
        clip_norm: tc.clip_norm,
        precision: Precision::F32,
        seed: 1,
    };
    let run = |model: Sgm, device: &Device| {
        let batch = SceneBatch::from_windows(&windows(), device).unwrap();
        let mut optim = optimizer(&tc).unwrap();
        train_step(
            model,
            &mut optim,
            &[batch],
            &step,
            &mut LossScale::default(),
        )
        .unwrap()
    };
    let (after_c, stats_c) = run(reference, &cpu.clone().autodiff());
    let (after_g, stats_g) = run(on_gpu, &gpu.clone().autodiff());
    println!(
        "step: grad norm ndarray {:.6} {name} {:.6}",
        stats_c.grad_norm, stats_g.grad_norm
    );
    assert!(
        ((stats_g.grad_norm - stats_c.grad_norm) / stats_c.grad_norm).abs() <= 1e-3,
        "gradient norms differ"
    );
    let (pc, pg) = (params(&after_c), params(&after_g));
    let mut worst_clear = 0.0f32;
    for (((name, c), (_, g)), grad) in pc.iter().zip(&pg).zip(&grads_c) {
        let scale = grad.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        for ((a, b), gr) in g.iter().zip(c).zip(grad) {
            let d = (a - b).abs();
            assert!(
                d <= 2.0 * 1e-3 + 1e-6,
                "{name}: weights differ by {d:.3e} after a step"
            );
            if gr.abs() > 1e-2 * scale {
                worst_clear = worst_clear.max(d);
                assert!(
                    d <= 1e-6 + 1e-3 * 1e-3,
                    "{name}: weights with a clear gradient differ by {d:.3e} after a step"
                );
            }
        }
    }
    println!("step: weights with a clear gradient differ by at most {worst_clear:.2e}");
}

#[cfg(any(feature = "wgpu", feature = "cuda"))]
#[test]
fn mixed_f16_matches_f32_and_trains() {
    let cfg = model_config();
    let cpu = ndarray();
    let Some(gpu) = gpu_f16() else { return };
    cpu.seed(5);
    // Off its initialisation: at it the trajectories are the motion prior alone (the heads'
    // last layer is zero), so f16 and f32 would agree whatever the Mamba blocks computed.
    let reference = common::off_init(cfg.init(&cpu), &cpu);
    let dir = tempfile::tempdir().unwrap();
    save_model(dir.path(), &cfg, &reference).unwrap();
    let ad = gpu.clone().autodiff();
    let (_, master) = load_model(dir.path(), &ad).unwrap();

    let in_proj = |m: &Sgm| {
        let scan = m
            .global_scan
            .as_ref()
            .expect("the cpu preset has the global scan");
        scan.layer.mixer.in_proj.weight.val().dtype()
    };
    assert_eq!(in_proj(&master), DType::F32);

    // f16 inference of the same weights against f32 on ndarray.
    let run = |model: &Sgm, device: &Device| {
        let batch = SceneBatch::from_windows(&windows(), device).unwrap();
        let out = model.forward(model_input(&batch));
        assert_eq!(out.trajectories.dtype(), DType::F32);
        flat(out.trajectories)
    };
    let want = run(&reference, &cpu);
    let half = Precision::MixedF16.working(master.valid());
    assert_eq!(in_proj(&half), DType::F16);
    assert_eq!(half.decoder.head_w1.val().dtype(), DType::F32);
    let got = run(&half, &gpu);
    let scale = want.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    let err = max_abs_diff(&got, &want);
    println!("f16 forward: max |Δ| {err:.3e} with trajectories up to {scale:.2} m");
    assert!(err <= 1e-3 * scale, "f16 forward too far from f32: {err}");
    assert!(
        err > 0.0,
        "an f16 forward equal to f32 to the bit: the f16 blocks do not reach the trajectories"
    );

    // Mixed-precision steps on one batch lower its loss.
    let tc = TrainConfig::default();
    let step = StepConfig {
        loss: tc.loss(),
        lr: 3e-3,
        clip_norm: tc.clip_norm,
        precision: Precision::MixedF16,
        seed: 1,
    };
    let batch = SceneBatch::from_windows(&windows(), &ad).unwrap();
    let mut optim = optimizer(&tc).unwrap();
    let mut scale = LossScale::default();
    let mut model = master;
    let mut losses = Vec::new();
    for _ in 0..8 {
        let (next, stats) = train_step(
            model,
            &mut optim,
            std::slice::from_ref(&batch),
            &step,
            &mut scale,
        )
        .unwrap();
        model = next;
        if !stats.skipped {
            assert!(stats.grad_norm.is_finite() && stats.grad_norm > 0.0);
        }
        losses.push(stats.losses[0]);
    }
    println!(
        "mixed f16 losses: {losses:?}, final loss scale {}",
        scale.scale
    );
    assert_eq!(in_proj(&model), DType::F32, "the trained weights stay f32");
    assert!(scale.scale >= 1.0);
    assert!(
        losses[7] < 0.9 * losses[0],
        "8 mixed-precision steps did not lower the loss: {losses:?}"
    );
}

#[cfg(any(feature = "wgpu", feature = "cuda"))]
#[test]
fn a_mixed_precision_run_on_the_gpu_validates_and_saves_f32_checkpoints() {
    if gpu_f16().is_none() {
        return;
    }
    let data = tempfile::tempdir().unwrap();
    let _serial = common::serial();
    let cfg = common::config(
        data.path(),
        &format!(
            "epochs = 2\ndevice = \"{}\"\nprecision = \"mixed_f16\"",
            gpu_name()
        ),
    );
    let out = tempfile::tempdir().unwrap();
    let summary = sgm_train::train(common::options(&cfg, data.path(), out.path())).unwrap();
    assert_eq!(summary.epochs_done, 2);
    let val = summary.last_val;
    assert!(val.min_ade.is_finite() && val.min_ade > 0.0, "{val:?}");
    let rows = common::metrics(out.path());
    assert!(rows[0].contains("skipped_steps"), "{rows:?}");
    assert_eq!(rows.len(), 3);
    // The checkpoint is plain f32: it loads and predicts on ndarray.
    let (saved, model) = load_model(out.path().join("best"), &ndarray()).unwrap();
    let batch = SceneBatch::from_windows(&windows()[..1], &ndarray()).unwrap();
    // The toy run observes 4 steps (its motion skip reads T_obs steps): the last 4 of the 8.
    let observed = batch.observed().narrow(2, 8 - saved.t_obs, saved.t_obs);
    let y = flat(
        model
            .forward(SgmInput::new(observed, batch.mask.clone()))
            .trajectories,
    );
    assert!(y.iter().all(|v| v.is_finite()));
}
