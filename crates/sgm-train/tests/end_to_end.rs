//! Train a small config on a real leave-one-out scene, then evaluate the run on its test split
//! through sgm-eval, as `sgm-train` and `sgm-eval --scene hotel` do. Needs the shared data
//! (SGM_DATA_DIR); says SKIPPED without it, unless SGM_REQUIRE_DATA is set.

use sgm_core::{ConstantVelocity, RunDir, evaluate};
use sgm_data::Split;
use sgm_train::{TrainFile, TrainOptions, train};

#[test]
fn train_then_evaluate_hotel() {
    let Some(data) = sgm_data::split::shared_data_for_tests(&["eth_ucy/hotel"]) else {
        return;
    };
    let cfg = TrainFile::parse(
        r#"
[data]
dataset = "eth_ucy"
scene = "hotel"
[model]
preset = "cpu"
d_model = 32
[train]
epochs = 1
batch_size = 32
lr = 1e-3
warmup_epochs = 0
max_train_windows = 64
max_val_windows = 32
"#,
        "e2e.toml",
    )
    .unwrap();
    let out = tempfile::tempdir().unwrap();
    let summary = train(TrainOptions {
        config: cfg.clone(),
        data_dir: data.clone(),
        out: out.path().to_path_buf(),
        resume: false,
        quiet: true,
        stop_after_steps: None,
        stop: None,
    })
    .unwrap();
    assert_eq!(summary.epochs_done, 1);

    // What sgm-eval --checkpoint does: the run directory knows its dataset and its model.
    let run = RunDir::open(out.path()).unwrap();
    let dataset = run.dataset().unwrap().expect("config.toml has [data]");
    assert_eq!(dataset, cfg.data);
    #[allow(deprecated)]
    let device = burn::prelude::Device::ndarray();
    let (_, model) = run.load(&device).unwrap();
    let test = dataset.load(&data, Split::Test).unwrap().windows;
    let mut forecaster = sgm_core::ModelForecaster {
        model,
        device,
        label: "e2e".into(),
    };
    let eval = evaluate(&mut forecaster, &test, 64, |_, _, _, _| Ok(())).unwrap();
    assert_eq!((eval.metrics.windows, eval.metrics.agents), (301, 1053));
    assert!(eval.metrics.min_ade.is_finite() && eval.metrics.min_ade <= eval.metrics.ade);
    // The same code scores the constant-velocity row.
    let cvm = evaluate(&mut ConstantVelocity::new(), &test, 64, |_, _, _, _| Ok(())).unwrap();
    assert!(
        (cvm.metrics.min_ade - 0.323).abs() < 1e-3,
        "{}",
        cvm.metrics.min_ade
    );
    println!(
        "hotel after 2 steps: minADE {:.3} (CVM {:.3})",
        eval.metrics.min_ade, cvm.metrics.min_ade
    );
}
