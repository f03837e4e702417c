//! The offline default: a `[data]` section with `dataset = "sim"` and `generate = {..}` makes
//! the trainer generate the simulated dataset when it is missing (and only then), train on it
//! and score the run on its test split. `configs/sim.toml` itself parses.

mod common;

use std::path::Path;

use sgm_data::{DatasetConfig, Split};
use sgm_train::train_loop::prepare_data;
use sgm_train::{TrainFile, train};

#[test]
fn configs_sim_toml_is_the_offline_default() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/sim.toml");
    let f = TrainFile::load(&root).unwrap();
    let DatasetConfig::Sim(sim) = &f.data else {
        panic!("configs/sim.toml is not a sim config: {:?}", f.data)
    };
    assert!(sim.generate.is_some(), "it must generate its own data");
    assert!(f.train.evaluate_test);
}

#[test]
fn generates_once_trains_and_scores_the_test_split() {
    let data = tempfile::tempdir().unwrap();
    let _serial = common::serial();
    let cfg = TrainFile::parse(
        &format!(
            r#"
[data]
dataset = "sim"
generate = {{ scenarios = 4, seed = 3 }}

{}
[train]
epochs = 1
batch_size = 8
lr = 3e-3
warmup_epochs = 0
max_train_windows = 16
max_val_windows = 8
evaluate_test = true
"#,
            common::TINY_MODEL
        ),
        "sim-tiny.toml",
    )
    .unwrap();
    let meta = data.path().join("sim/meta.json");
    assert!(!meta.exists());
    prepare_data(&cfg.data, data.path(), true).unwrap();
    let first = std::fs::read(&meta).unwrap();
    let stamp = std::fs::metadata(&meta).unwrap().modified().unwrap();
    // Present: left alone.
    prepare_data(&cfg.data, data.path(), true).unwrap();
    assert_eq!(std::fs::metadata(&meta).unwrap().modified().unwrap(), stamp);

    let out = tempfile::tempdir().unwrap();
    let summary = train(common::options(&cfg, data.path(), out.path())).unwrap();
    assert_eq!(summary.epochs_done, 1);
    assert_eq!(std::fs::read(&meta).unwrap(), first);
    #[allow(deprecated)]
    let device = burn::prelude::Device::ndarray();
    let report =
        sgm_eval::score_run(out.path(), data.path(), Split::Test, &device, 20, 16).unwrap();
    let scene = &report.scenes[0];
    assert_eq!(scene.scene, "sim");
    assert_eq!(report.k, 3, "the model's 3 modes");
    assert!(scene.metrics.windows > 0 && scene.metrics.min_ade.is_finite());
    assert!(report.text().contains("sim"));
}
