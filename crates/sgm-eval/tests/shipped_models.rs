//! Every pretrained checkpoint under `models/` (what `sgm-eval --scene S` scores on a fresh
//! clone) loads, matches its SHA256SUMS, predicts finite trajectories with probabilities that
//! sum to one, knows the data it was trained on, and says beside it how it was made (README.md:
//! command, seed, time, scores); and the default (fused) Mamba path predicts what the tensor-op
//! reference, the code these checkpoints were trained with before the fused ops, predicts.

use std::path::{Path, PathBuf};

use burn::prelude::*;
use burn::tensor::Distribution;
use sgm_core::RunDir;
use sgm_model::{ScanKind, SgmInput};

fn shipped() -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models");
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(&root)
        .unwrap_or_else(|e| panic!("{}: {e}", root.display()))
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.join(sgm_model::checkpoint::CONFIG_FILE).exists())
        .collect();
    dirs.sort();
    dirs
}

#[test]
fn every_shipped_checkpoint_loads_and_predicts_finite_trajectories() {
    let dirs = shipped();
    let names: Vec<String> = dirs
        .iter()
        .map(|d| d.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().any(|n| n == "hotel"), "models/: {names:?}");
    #[allow(deprecated)]
    let device = Device::ndarray();
    for dir in dirs {
        let run = RunDir::open(&dir).unwrap();
        let data = run.dataset().unwrap();
        assert!(
            data.is_some(),
            "{}: no config.toml with [data]",
            dir.display()
        );
        let readme = std::fs::read_to_string(dir.join("README.md"))
            .unwrap_or_else(|e| panic!("{}/README.md: {e}", dir.display()));
        for needle in ["sgm-train --config", "seed", "minADE"] {
            assert!(
                readme.contains(needle),
                "{}/README.md lacks {needle:?}",
                dir.display()
            );
        }
        let manifest = std::fs::read_to_string(dir.join("SHA256SUMS"))
            .unwrap_or_else(|e| panic!("{}/SHA256SUMS: {e}", dir.display()));
        for file in ["model_config.json", "model.bpk", "model.safetensors"] {
            assert!(
                manifest.contains(&format!("  {file}\n")),
                "{}/SHA256SUMS lacks {file}",
                dir.display()
            );
        }
        sgm_model::checkpoint::verify_manifest(&dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
        let (cfg, model) = run.load(&device).unwrap();
        assert!(
            cfg.motion_prior,
            "{}: trained with the current defaults",
            dir.display()
        );
        let anchors = model.decoder.anchors.as_ref().unwrap().val();
        assert!(
            anchors.abs().sum().into_scalar::<f32>() > 0.0,
            "{}: the anchors were fitted",
            dir.display()
        );
        device.seed(5);
        let (b, n, t) = (2, 6, cfg.t_obs);
        let start = Tensor::<4>::random([b, n, 1, 2], Distribution::Uniform(-5.0, 5.0), &device);
        let vel = Tensor::<4>::random([b, n, 1, 2], Distribution::Uniform(-0.5, 0.5), &device);
        let steps = Tensor::<1, Int>::arange(0..t as i64, &device)
            .float()
            .reshape([1, 1, t, 1]);
        let positions = start + vel * steps;
        let mask = Tensor::<2>::ones([b, n], &device).equal_elem(1.0);
        let input = SgmInput::new(positions, mask);
        let out = model.forward(input.clone());
        assert_eq!(out.trajectories.dims(), [b, n, cfg.modes, cfg.t_pred, 2]);
        // The same weights on the tensor-op scan, conv, softplus and gate: the same forecast.
        let reference = cfg
            .clone()
            .with_scan(ScanKind::Sequential)
            .init(&device)
            .load_record(model.clone().into_record())
            .forward(input);
        let values = |t: Tensor<3>| t.into_data().try_to_vec::<f32>().unwrap();
        for (what, got, want) in [
            (
                "trajectories",
                values(out.trajectories.clone().flatten(2, 4)),
                values(reference.trajectories.flatten(2, 4)),
            ),
            (
                "logits",
                values(out.logits.clone()),
                values(reference.logits),
            ),
        ] {
            for (k, (g, w)) in got.iter().zip(&want).enumerate() {
                assert!(
                    (g - w).abs() <= 1e-4 * (1.0 + w.abs()),
                    "{}: {what}[{k}] fused {g} vs tensor-op {w}",
                    dir.display()
                );
            }
        }
        let traj: Vec<f32> = out.trajectories.clone().into_data().try_to_vec().unwrap();
        assert!(traj.iter().all(|v| v.is_finite()), "{}", dir.display());
        let sums: Vec<f32> = out
            .probabilities()
            .sum_dim(2)
            .into_data()
            .try_to_vec()
            .unwrap();
        assert!(
            sums.iter().all(|s| (s - 1.0).abs() < 1e-4),
            "{}",
            dir.display()
        );
    }
}
