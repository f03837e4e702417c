//! Data-parallel steps: a batch split into shards, each shard's loss and gradient computed in
//! its own thread on a fork of the model and summed with its share of the loss's means, gives
//! the unsplit batch's losses and gradient (to float rounding), whatever the shards' padding;
//! and with permutation noise on, the same step twice gives the same bits.

mod common;

use burn::prelude::*;
use common::{grads_by_param, max_abs_diff, model_config, params, step_config, windows};
use sgm_data::Window;
use sgm_model::Sgm;
use sgm_train::step::{gradients, shard_batches};

fn ndarray() -> Device {
    #[allow(deprecated)]
    Device::ndarray()
}

/// Five scenes of 5, 3, 4, 2 and 5 walkers: the shards {5, 3, 4} and {2, 5} of a two-way split
/// pad to 5 agents, the three-way {5, 3}, {4, 2}, {5} to 5, 4 and 5.
fn scenes() -> Vec<Window> {
    let base = windows();
    let mut out = base.clone();
    for (i, keep) in [(0usize, 4usize), (1, 2), (0, 5)] {
        let mut w = base[i].clone();
        let t = w.frames.len();
        w.scene = format!("{}-{keep}", w.scene);
        w.agents.truncate(keep);
        w.positions.truncate(keep * t);
        for p in &mut w.positions {
            p[0] += 0.3 * keep as f32;
            p[1] -= 0.2;
        }
        out.push(w);
    }
    out
}

fn run(model: &Sgm, shards: usize, seed: u64, device: &Device) -> ([f32; 4], Vec<Vec<f32>>) {
    let batches = shard_batches(&scenes(), shards, device).unwrap();
    assert_eq!(batches.len(), shards);
    let (losses, grads) = gradients(model, &batches, &step_config(seed), 1.0).unwrap();
    (losses, grads_by_param(model, &grads))
}

#[test]
fn shards_give_the_whole_batchs_losses_and_gradient() {
    let device = ndarray();
    device.seed(5);
    let ad = device.autodiff();
    let cfg = model_config(); // no permutation noise: the split draws nothing
    let model = common::off_init(cfg.init(&ad), &ad);
    let (loss1, grads1) = run(&model, 1, 0, &ad);
    let names = params(&model);
    for shards in [2, 3] {
        let (loss, grads) = run(&model, shards, 0, &ad);
        for (a, b) in loss.iter().zip(&loss1) {
            assert!(
                (a - b).abs() <= 1e-5 * b.abs().max(1e-3),
                "{shards} shards: losses {loss:?} vs {loss1:?}"
            );
        }
        let mut compared = 0;
        for ((g, g1), (name, _)) in grads.iter().zip(&grads1).zip(&names) {
            let scale = g1.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            compared += usize::from(scale > 0.0);
            let d = max_abs_diff(g, g1);
            assert!(
                d <= 1e-4 * scale + 1e-8,
                "{shards} shards, {name}: gradient off by {d:.3e} (largest |g| {scale:.3e})"
            );
        }
        assert!(
            compared * 10 >= names.len() * 9,
            "only {compared} non-zero gradients"
        );
    }
}

#[test]
fn a_sharded_step_with_permutation_noise_is_deterministic() {
    let device = ndarray();
    device.seed(6);
    let ad = device.autodiff();
    let cfg = model_config().edited(|c| c.prioritizer.perm_noise = 0.5);
    let model = common::off_init(cfg.init(&ad), &ad);
    let (loss_a, grads_a) = run(&model, 2, 9, &ad);
    for _ in 0..3 {
        let (loss_b, grads_b) = run(&model, 2, 9, &ad);
        assert_eq!(loss_a, loss_b);
        assert_eq!(grads_a, grads_b);
    }
    // Another step seed draws other noise, hence another ordering and another gradient.
    let (_, grads_c) = run(&model, 2, 10, &ad);
    assert_ne!(grads_a, grads_c);
}
