//! End-to-end runs of the trainer on a tiny synthetic tracks dataset: an interrupted run resumed
//! from its last checkpoint ends exactly where the uninterrupted run does; a run directory is
//! never overwritten; bad numbers stop the run with a clear message.

use std::path::Path;

use sgm_train::{TrainFile, TrainOptions, train};

/// Six walkers on gently curving paths, `frames` frames, written as a tracks CSV.
fn write_tracks(path: &Path, frames: usize, phase: f32, scale: f32) {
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

fn config(dir: &Path, extra: &str) -> TrainFile {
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

[model]
preset = "cpu"
d_model = 16
d_embed = 8
d_state = 4
modes = 3
decoder_hidden = 8
max_communities = 3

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
fn serial() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

fn options(cfg: &TrainFile, data: &Path, out: &Path) -> TrainOptions {
    TrainOptions {
        config: cfg.clone(),
        data_dir: data.to_path_buf(),
        out: out.to_path_buf(),
        resume: false,
        quiet: true,
        stop_after_steps: None,
    }
}

/// metrics.csv without the wall-time column.
fn metrics(out: &Path) -> Vec<String> {
    std::fs::read_to_string(out.join("metrics.csv"))
        .unwrap()
        .lines()
        .map(|l| l.rsplit_once(',').unwrap().0.to_string())
        .collect()
}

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
    let resumed = train(resume).unwrap();
    assert_eq!(resumed.epochs_done, 3);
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
    // Coordinates so large their squares overflow f32.
    write_tracks(&data.path().join("train.csv"), 40, 0.0, 3e19);
    let out = tempfile::tempdir().unwrap();
    let err = train(options(&cfg, data.path(), out.path()))
        .unwrap_err()
        .to_string();
    assert!(err.contains("non-finite"), "{err}");
}
