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
    // minADE and the most probable mode's ADE recomputed here from each window's forecast and
    // ground truth (every agent of every window, in metres), beside what the scorer reports.
    let (mut min_ade, mut ade, mut agents) = (0.0f64, 0.0f64, 0usize);
    let eval = evaluate(&mut forecaster, &test, 64, |_, w, fc, _| {
        let steps = w.t_obs + w.t_pred;
        for (i, (modes, probs)) in fc.modes.iter().zip(&fc.probs).enumerate() {
            let truth = &w.positions[i * steps + w.t_obs..(i + 1) * steps];
            let mode_ade = |mode: &Vec<[f32; 2]>| {
                let sum: f64 = mode
                    .iter()
                    .zip(truth)
                    .map(|(p, q)| f64::from((p[0] - q[0]).hypot(p[1] - q[1])))
                    .sum();
                sum / truth.len() as f64
            };
            let errors: Vec<f64> = modes.iter().map(mode_ade).collect();
            min_ade += errors.iter().copied().fold(f64::INFINITY, f64::min);
            let top = (0..probs.len()).fold(0, |b, k| if probs[k] > probs[b] { k } else { b });
            ade += errors[top];
            agents += 1;
        }
        Ok(())
    })
    .unwrap();
    assert_eq!((eval.metrics.windows, eval.metrics.agents), (301, 1053));
    assert_eq!(agents, 1053);
    let (min_ade, ade) = (min_ade / agents as f64, ade / agents as f64);
    assert!((eval.metrics.min_ade - min_ade).abs() < 1e-5, "{min_ade}");
    assert!((eval.metrics.ade - ade).abs() < 1e-5, "{ade}");
    assert!(
        min_ade < ade,
        "20 modes beat the most probable one: {min_ade} vs {ade}"
    );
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
