//! The training op that runs each Mamba mixer as one op with its own backward
//! (`fused_mixer`, the default) against Burn's autodiff over the mixer's ops
//! (`fused_mixer = false`, the reference path): the whole model's gradients agree on both CPU
//! backends, and a seeded run of the trainer ends at the reference's metrics to float
//! rounding.

mod common;

use burn::prelude::*;
use common::{
    config, grads_by_param, model_config, off_init, options, serial, step_config, windows, worst,
};
use sgm_train::step::{gradients, shard_batches};
use sgm_train::train;

fn devices() -> Vec<Device> {
    #[allow(deprecated)]
    let ndarray = Device::ndarray();
    vec![ndarray, Device::flex()]
}

/// The losses and every parameter's gradient of one batch (two scenes, one padded) on the cpu
/// preset's model, moved off its initialisation so that every parameter gets a gradient.
#[test]
fn the_whole_models_gradients_equal_the_reference_paths_on_both_cpu_backends() {
    let _serial = serial();
    for device in devices() {
        let ad = device.clone().autodiff();
        let run = |fused: bool| {
            ad.seed(11);
            let model = off_init(
                model_config()
                    .edited(|c| c.mamba.fused_mixer = fused)
                    .init(&ad),
                &ad,
            );
            let batches = shard_batches(&windows(), 1, &ad).unwrap();
            let (losses, grads) = gradients(&model, &batches, &step_config(3), 1.0).unwrap();
            (losses, grads_by_param(&model, &grads))
        };
        let (fused, reference) = (run(true), run(false));
        assert!(
            worst(&fused.0, &reference.0, 1e-6, 1e-5) <= 1.0,
            "{device:?} losses: {:?} vs {:?}",
            fused.0,
            reference.0
        );
        let mut nonzero = 0;
        for (k, (g, r)) in fused.1.iter().zip(&reference.1).enumerate() {
            let w = worst(g, r, 1e-5, 1e-4);
            assert!(w <= 1.0, "{device:?} parameter {k}: worst {w}");
            nonzero += usize::from(g.iter().any(|v| *v != 0.0));
        }
        // Most parameters are downstream of a mixer: the comparison covers them.
        assert!(
            nonzero * 10 >= fused.1.len() * 9,
            "{nonzero} of {}",
            fused.1.len()
        );
    }
}

/// Three epochs of the toy tracks run, seeded, once on each path: every loss and validation
/// score in metrics.csv agrees to float rounding (the paths sum in other orders, and three
/// epochs of updates carry those differences along).
#[test]
fn a_seeded_run_on_the_fused_path_ends_at_the_reference_paths_metrics() {
    let data = tempfile::tempdir().unwrap();
    let _serial = serial();
    let runs = tempfile::tempdir().unwrap();
    let rows = |fused: bool, name: &str| {
        let mut cfg = config(data.path(), "epochs = 3");
        cfg.model
            .keys
            .insert("fused_mixer".into(), toml::Value::Boolean(fused));
        let out = runs.path().join(name);
        train(options(&cfg, data.path(), &out)).unwrap();
        common::metrics(&out)
    };
    let (fused, reference) = (rows(true, "fused"), rows(false, "reference"));
    assert_eq!(fused.len(), 4, "a header and three epochs");
    assert_eq!(fused[0], reference[0], "headers");
    let numbers = |row: &str| -> Vec<f64> {
        row.split(',')
            .filter_map(|v| v.parse::<f64>().ok())
            .collect()
    };
    for (f, r) in fused[1..].iter().zip(&reference[1..]) {
        let (f, r) = (numbers(f), numbers(r));
        assert_eq!(f.len(), r.len());
        for (a, b) in f.iter().zip(&r) {
            assert!(
                (a - b).abs() <= 1e-3 * (1.0 + b.abs()),
                "fused {f:?}\nreference {r:?}"
            );
        }
    }
}
