//! A real `sgm-train` process killed at the moments that matter (SGM_FAULT: SIGKILL in the
//! middle of an epoch, in its first epoch, while a checkpoint is half-staged, between the two
//! renames of a checkpoint swap, between metrics.csv and last/) or stopped by SIGINT/SIGTERM,
//! then resumed with `--resume`: every time, best/ and last/ load, and the resumed run ends
//! with the metrics, the train state and the weights (every parameter, bit for bit) of a run
//! that was never interrupted. (The burnpack files themselves are not byte-identical across
//! processes: their metadata order varies, so the test compares what they hold.)

mod common;

use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use common::{config, metrics, params};

/// The toy run (33 windows, batch 8: 5 steps per epoch, 3 epochs) as a config file in `data`.
fn write_config(data: &Path) -> PathBuf {
    let cfg = config(data, "epochs = 3");
    let path = data.join("toy.toml");
    std::fs::write(&path, cfg.to_toml().unwrap()).unwrap();
    path
}

fn sgm_train(config: &Path, data: &Path, out: &Path, resume: bool, fault: Option<&str>) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_sgm-train"));
    cmd.arg("--config")
        .arg(config)
        .arg("--data-dir")
        .arg(data)
        .arg("--out")
        .arg(out)
        .arg("--quiet")
        .env_remove(sgm_train::fault::ENV);
    if resume {
        cmd.arg("--resume");
    }
    if let Some(f) = fault {
        cmd.env(sgm_train::fault::ENV, f);
    }
    cmd.output().unwrap()
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Every parameter of a checkpoint directory, by path.
fn weights(dir: &Path) -> Vec<(String, Vec<f32>)> {
    #[allow(deprecated)]
    let device = burn::prelude::Device::ndarray();
    let (_, model) =
        sgm_model::load_model(dir, &device).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
    params(&model)
}

/// The run ended where `reference` did: metrics.csv (less the wall time), last/state.json, and
/// every parameter of best/ and last/.
fn assert_same_run(run: &Path, reference: &Path, what: &str) {
    assert_eq!(metrics(run), metrics(reference), "{what}: metrics.csv");
    let state = |r: &Path| std::fs::read_to_string(r.join("last/state.json")).unwrap();
    assert_eq!(state(run), state(reference), "{what}: last/state.json");
    for dir in ["best", "last"] {
        assert!(
            weights(&run.join(dir)) == weights(&reference.join(dir)),
            "{what}: {dir}/ differs from the uninterrupted run's"
        );
    }
}

/// Every checkpoint directory the run has (or has parked) loads.
fn checkpoints_load(run: &Path) {
    #[allow(deprecated)]
    let device = burn::prelude::Device::ndarray();
    for name in ["best", "last"] {
        let dir = run.join(name);
        let parked = run.join(format!(".{name}.old"));
        if dir.exists() || parked.exists() {
            sgm_model::load_model(&dir, &device)
                .unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
            let checked = sgm_model::checkpoint::verify_manifest(&dir, &[]).unwrap();
            assert_eq!(checked, sgm_model::checkpoint::Verification::Checked);
        }
    }
}

/// The toy data and config, a folder for runs, and in it the uninterrupted reference run.
fn reference_run() -> (tempfile::TempDir, PathBuf, tempfile::TempDir, PathBuf) {
    let data = tempfile::tempdir().unwrap();
    let config = write_config(data.path());
    let runs = tempfile::tempdir().unwrap();
    let reference = runs.path().join("reference");
    let out = sgm_train(&config, data.path(), &reference, false, None);
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(metrics(&reference).len(), 4, "header + 3 epochs");
    (data, config, runs, reference)
}

#[test]
fn killed_runs_resume_to_the_uninterrupted_result() {
    let (data, config, runs, reference) = reference_run();
    // A fresh run writes best/ once per improvement and last/ every epoch: 3 + up to 3 passes
    // through "checkpoint" and "swap"; these hit both kinds, in several epochs.
    let faults = [
        "step:2",       // in the first epoch: no checkpoint yet, --resume starts afresh
        "step:7",       // in the middle of epoch 2
        "checkpoint:1", // epoch 1's best/ half-staged
        "checkpoint:4", // a later one
        "swap:1",       // epoch 1's best/ parked as .best.old, the new one not in place
        "swap:4",
        "epoch_end:2", // epoch 2's metrics.csv row written, its last/ not
    ];
    for fault in faults {
        let run = runs.path().join(fault.replace(':', "_"));
        let out = sgm_train(&config, data.path(), &run, false, Some(fault));
        assert_eq!(
            out.status.signal(),
            Some(9),
            "{fault}: the process was to die by SIGKILL: {:?} {}",
            out.status,
            stderr(&out)
        );
        checkpoints_load(&run);
        let out = sgm_train(&config, data.path(), &run, true, None);
        assert!(out.status.success(), "{fault}: {}", stderr(&out));
        if fault == "step:2" {
            assert!(
                stderr(&out).contains("starting it from the beginning"),
                "{}",
                stderr(&out)
            );
        }
        assert_same_run(&run, &reference, fault);
        for parked in [".best.old", ".best.staging", ".last.old", ".last.staging"] {
            assert!(!run.join(parked).exists(), "{fault}: {parked} left behind");
        }
    }

    // A run whose directory is gone entirely (killed before it wrote anything): `--resume`
    // in a retry loop starts it.
    let run = runs.path().join("never_started");
    let out = sgm_train(&config, data.path(), &run, true, None);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("nothing to resume"),
        "{}",
        stderr(&out)
    );
    assert_same_run(&run, &reference, "never started");
}

#[test]
fn sigint_and_sigterm_write_last_and_say_how_to_resume() {
    let (data, config, runs, reference) = reference_run();
    // SIGINT after step 7 (inside epoch 2): last/ holds the half epoch; SIGTERM after step 5
    // (epoch 1's last batch): the epoch finishes, is validated and checkpointed, then it stops.
    for (fault, said) in [
        (
            "step:7:int",
            "stopped on request at epoch 2 step 7 (2 of its 5 batches)",
        ),
        ("step:5:term", "stopped on request after epoch 1 (step 5)"),
    ] {
        let run = runs.path().join(fault.replace(':', "_"));
        let out = sgm_train(&config, data.path(), &run, false, Some(fault));
        assert!(
            !out.status.success(),
            "{fault}: a stopped run exits non-zero"
        );
        assert_eq!(out.status.signal(), None, "{fault}: handled, not killed");
        let err = stderr(&out);
        assert!(
            err.contains(said) && err.contains("--resume"),
            "{fault}: {err}"
        );
        checkpoints_load(&run);
        let out = sgm_train(&config, data.path(), &run, true, None);
        assert!(out.status.success(), "{fault}: {}", stderr(&out));
        assert_same_run(&run, &reference, fault);
    }
}
