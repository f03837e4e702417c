//! Every pretrained checkpoint under `models/` (what `sgm-eval --scene S` scores on a fresh
//! clone) loads, matches its SHA256SUMS, predicts finite trajectories with probabilities that
//! sum to one, knows the data it was trained on, and says beside it how it was made (README.md:
//! command, seed, time, scores); and the default (fused) Mamba path predicts what the tensor-op
//! reference, the code these checkpoints were trained with before the fused ops, predicts.
//! With the data present, each one scores on its test split exactly the digits models/README.md
//! prints for it, and ndarray and flex give it the same forecasts of a whole test split.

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
        let checked = sgm_model::checkpoint::verify_manifest(
            &dir,
            &["model_config.json", "model.bpk", "model.safetensors"],
        )
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
        assert_eq!(checked, sgm_model::checkpoint::Verification::Checked);
        let (cfg, model) = run.load(&device).unwrap();
        assert!(
            cfg.decoder.motion_prior,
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
        assert_eq!(out.trajectories.dims(), [b, n, cfg.modes(), cfg.t_pred, 2]);
        // The same weights on the tensor-op scan, conv, softplus and gate: the same forecast.
        let reference = cfg
            .clone()
            .edited(|c| c.mamba.scan = ScanKind::Sequential)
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

/// The cells of models/README.md's table of test scores, one row per checkpoint:
/// `[scene, checkpoint, minADE / minFDE, init, top-mode ADE, medoid ADE, CVM ADE, Col-I (CVM)]`.
fn readme_rows() -> Vec<Vec<String>> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/README.md");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let start = text
        .find("| scene | checkpoint | minADE_20 / minFDE_20 |")
        .expect("models/README.md: the table of test scores");
    text[start..]
        .lines()
        .skip(2)
        .take_while(|l| l.starts_with('|'))
        .map(|l| {
            l.trim_matches('|')
                .split('|')
                .map(|c| c.trim().to_string())
                .collect()
        })
        .collect()
}

#[test]
fn every_shipped_checkpoint_scores_the_digits_models_readme_prints() {
    let rows = readme_rows();
    assert_eq!(
        rows.len(),
        shipped().len(),
        "one row per shipped checkpoint: {rows:?}"
    );
    let Some(shared) = sgm_data::split::shared_data_for_tests(&["eth_ucy", "sdd"]) else {
        return;
    };
    // The simulated data, as `sgm-sim generate --out datasets/sim --scenarios 200 --seed 0`
    // (and models/sim's [data.generate]) makes it; the real data is linked beside it.
    let data = tempfile::tempdir().unwrap();
    for real in ["eth_ucy", "sdd"] {
        std::os::unix::fs::symlink(shared.join(real), data.path().join(real)).unwrap();
    }
    let scenario = sgm_sim::ScenarioConfig::default();
    sgm_sim::generate(&data.path().join("sim"), 200, 0, &scenario, true).unwrap();
    #[allow(deprecated)]
    let device = Device::ndarray();
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models");
    // The checkpoints score in parallel threads (each scene's loop is mostly one thread), and
    // every row's cells are compared once all have scored.
    let scored: Vec<(Vec<String>, [String; 6])> = std::thread::scope(|scope| {
        let jobs: Vec<_> = rows
            .into_iter()
            .map(|row| {
                let (root, data, device) = (&root, data.path(), &device);
                scope.spawn(move || {
                    let name = row[0].split_whitespace().next().unwrap().to_string();
                    let cells = score_like_the_readme(&root.join(&name), data, device);
                    (row, cells)
                })
            })
            .collect();
        jobs.into_iter().map(|j| j.join().unwrap()).collect()
    });
    // Every row is printed as scored, so that one run shows every cell that moved.
    let mut moved = Vec::new();
    for (row, cells) in scored {
        println!("| {} | {} | {} |", row[0], row[1], cells.join(" | "));
        for (column, value) in (2..).zip(cells) {
            if row[column] != value {
                moved.push(format!(
                    "{}, column {column}: {} → {value}",
                    row[0], row[column]
                ));
            }
        }
    }
    assert!(moved.is_empty(), "models/README.md: {moved:#?}");
}

/// One checkpoint's cells of models/README.md's table, from its test split: minADE / minFDE,
/// CV + anchors' minADE / minFDE ("init": fitted on the train split, as `sgm-eval --baseline
/// cv-anchors`), the most probable mode's ADE, the medoid's ADE, CVM's ADE, and Col-I with
/// CVM's beside it.
fn score_like_the_readme(dir: &Path, data: &Path, device: &Device) -> [String; 6] {
    let m = sgm_core::score_run(dir, data, device, &sgm_core::ScoreOptions::default())
        .unwrap_or_else(|e| panic!("{}: {e:#}", dir.display()))
        .report
        .scenes[0]
        .metrics;
    let dataset = RunDir::open(dir).unwrap().dataset().unwrap().unwrap();
    let windows = |split| dataset.load(data, split).unwrap().windows;
    let test = windows(sgm_data::Split::Test);
    let score = |f: &mut dyn sgm_core::Forecaster| {
        sgm_core::evaluate(f, &test, 64, |_, _, _, _| Ok(()))
            .unwrap()
            .metrics
    };
    let cvm = score(&mut sgm_core::ConstantVelocity::new());
    let train = windows(sgm_data::Split::Train);
    let init = score(
        &mut sgm_core::anchors::cv_anchors(&train, 20, sgm_core::anchors::SEED, device).unwrap(),
    );
    let percent = |c: Option<sgm_core::CollisionRates>| format!("{:.1}", 100.0 * c.unwrap().col_i);
    [
        format!("{:.3} / {:.3}", m.min_ade, m.min_fde),
        format!("{:.3} / {:.3}", init.min_ade, init.min_fde),
        format!("{:.3}", m.ade),
        format!("{:.3}", m.medoid_ade),
        format!("{:.3}", cvm.ade),
        format!("{} ({})", percent(m.collisions), percent(cvm.collisions)),
    ]
}

#[test]
fn ndarray_and_flex_give_every_shipped_model_the_same_forecasts_of_a_test_split() {
    // Discrete choices decided by float rounding (in a scene of two, the community seeds, the
    // ego and the agents' order, all tied in exact arithmetic) once made the backends forecast
    // some windows up to 2.4 m apart. Every model on every window of hotel's test split (the
    // simulated crowd's model, which reads a robot, on a small simulated test split) must agree
    // to 1e-4 in every mode's every position and every probability.
    let Some(data) = sgm_data::split::shared_data_for_tests(&["eth_ucy/hotel"]) else {
        return;
    };
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models");
    let test_windows = |model: &str, data: &Path| {
        RunDir::open(&root.join(model))
            .unwrap()
            .dataset()
            .unwrap()
            .unwrap()
            .load(data, sgm_data::Split::Test)
            .unwrap()
            .windows
    };
    let hotel = test_windows("hotel", &data);
    let sim_data = tempfile::tempdir().unwrap();
    let scenario = sgm_sim::ScenarioConfig::default();
    sgm_sim::generate(&sim_data.path().join("sim"), 20, 0, &scenario, true).unwrap();
    let sim = test_windows("sim", sim_data.path());
    let devices = [sgm_core::device("ndarray"), sgm_core::device("flex")].map(|d| d.unwrap());
    std::thread::scope(|scope| {
        for dir in shipped() {
            let simulated = dir.ends_with("sim");
            let (hotel, devices) = (if simulated { &sim } else { &hotel }, &devices);
            scope.spawn(move || {
                let [a, b] = devices.each_ref().map(|device| {
                    let (_, mut f) = RunDir::open(&dir).unwrap().forecaster(device, None).unwrap();
                    hotel
                        .chunks(64)
                        .flat_map(|c| sgm_core::Forecaster::forecast(&mut f, c).unwrap())
                        .collect::<Vec<_>>()
                });
                let (mut worst, mut differing) = (0.0f32, Vec::new());
                for (w, (fa, fb)) in a.iter().zip(&b).enumerate() {
                    let mut gap = 0.0f32;
                    for (ma, mb) in fa.modes.iter().flatten().zip(fb.modes.iter().flatten()) {
                        for (p, q) in ma.iter().zip(mb) {
                            gap = gap.max((p[0] - q[0]).abs()).max((p[1] - q[1]).abs());
                        }
                    }
                    for (p, q) in fa.probs.iter().flatten().zip(fb.probs.iter().flatten()) {
                        gap = gap.max((p - q).abs());
                    }
                    worst = worst.max(gap);
                    if gap > 1e-4 {
                        differing.push((w, fa.modes.len(), gap));
                    }
                }
                println!("{}: largest gap {worst:.2e}", dir.display());
                assert!(
                    differing.is_empty(),
                    "{}: {} of {} windows differ by more than 1e-4 (window, agents, gap): {differing:?}",
                    dir.display(),
                    differing.len(),
                    hotel.len()
                );
            });
        }
    });
}
