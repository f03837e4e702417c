//! End-to-end runs of the trainer on a tiny synthetic tracks dataset: an interrupted run resumed
//! from its last checkpoint ends exactly where the uninterrupted run does; a run directory is
//! never overwritten; bad numbers stop the run with a clear message.

mod common;

use std::path::Path;

use common::{config, metrics, options, serial, write_tracks};
use sgm_train::train;

#[test]
fn interrupted_and_resumed_run_matches_the_uninterrupted_one() {
    let data = tempfile::tempdir().unwrap();
    let _serial = serial();
    let cfg = config(data.path(), "epochs = 3");
    let runs = tempfile::tempdir().unwrap();
    let (a, b) = (runs.path().join("a"), runs.path().join("b"));

    let full = train(options(&cfg, data.path(), &a)).unwrap();
    assert_eq!(full.epochs_done, 3);
    for f in [
        "config.toml",
        "metrics.csv",
        "best/model.bpk",
        "best/model.safetensors",
        "best/model_config.json",
        "last/optim.bpk",
        "last/state.json",
    ] {
        assert!(a.join(f).exists(), "missing {f}");
    }

    // 33 windows / 8 = 5 steps per epoch: stop in the middle of epoch 2.
    let mut interrupted = options(&cfg, data.path(), &b);
    interrupted.stop_after_steps = Some(7);
    let err = train(interrupted).unwrap_err().to_string();
    assert!(err.contains("stopped after 7 steps"), "{err}");
    assert_eq!(metrics(&b).len(), 2, "one finished epoch was checkpointed");

    // A fresh run into the same directory is refused; resuming continues it.
    let err = train(options(&cfg, data.path(), &b))
        .unwrap_err()
        .to_string();
    assert!(err.contains("--resume"), "{err}");
    let mut resume = options(&cfg, data.path(), &b);
    resume.resume = true;
    let resumed = train(resume.clone()).unwrap();
    assert_eq!(resumed.epochs_done, 3);
    assert_eq!((full.epochs_run, resumed.epochs_run), (3, 2));
    assert_eq!(metrics(&a), metrics(&b));
    assert_eq!(full.last_val, resumed.last_val);
    // The final weights are identical: same predictions, bit for bit.
    #[allow(deprecated)]
    let device = burn::prelude::Device::ndarray();
    let predict = |dir: &Path| {
        let (_, model) = sgm_model::load_model(dir.join("last"), &device).unwrap();
        let x = burn::prelude::Tensor::<4>::from_data(
            burn::prelude::TensorData::new(
                (0..24).map(|v| v as f32 * 0.1).collect::<Vec<_>>(),
                [1, 3, 4, 2],
            ),
            &device,
        );
        let mask = burn::prelude::Tensor::<2>::ones([1, 3], &device).equal_elem(1.0);
        let out = model.forward(sgm_model::SgmInput::new(x, mask));
        out.trajectories.into_data().try_to_vec::<f32>().unwrap()
    };
    assert!(predict(&a) == predict(&b), "resumed weights differ");
    // Resuming a finished run trains nothing and reports the same validation.
    let again = train(resume).unwrap();
    assert_eq!((again.epochs_done, again.epochs_run), (3, 0));
    assert_eq!(again.last_val, resumed.last_val);
    assert_eq!(metrics(&a), metrics(&b), "metrics.csv untouched");
    // The loss went down.
    let loss = |row: &str| row.split(',').nth(1).unwrap().parse::<f64>().unwrap();
    let m = metrics(&a);
    assert!(loss(&m[3]) < loss(&m[1]), "{m:?}");
}

#[test]
fn resume_refuses_a_changed_config() {
    let data = tempfile::tempdir().unwrap();
    let _serial = serial();
    let cfg = config(data.path(), "epochs = 1");
    let out = tempfile::tempdir().unwrap();
    train(options(&cfg, data.path(), out.path())).unwrap();
    let mut changed = options(
        &config(data.path(), "epochs = 2\nseed = 7"),
        data.path(),
        out.path(),
    );
    changed.resume = true;
    let err = train(changed).unwrap_err().to_string();
    assert!(err.contains("[train] differs"), "{err}");
}

#[test]
fn non_finite_loss_stops_with_a_clear_message() {
    let data = tempfile::tempdir().unwrap();
    let _serial = serial();
    let cfg = config(data.path(), "epochs = 1");
    // Coordinates so large that the errors' squares overflow f32 (at 3e19 the model, which
    // predicts in each agent's own frame, still had finite errors of ~1e19).
    write_tracks(&data.path().join("train.csv"), 40, 0.0, 1e36);
    let out = tempfile::tempdir().unwrap();
    let err = train(options(&cfg, data.path(), out.path()))
        .unwrap_err()
        .to_string();
    assert!(err.contains("non-finite"), "{err}");
}
