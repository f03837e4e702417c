//! The offline default: a `[data]` section with `dataset = "sim"` and `generate = {..}` makes
//! the trainer generate the simulated dataset when it is missing (and only then), train on it
//! and score the run on its test split, community recovery included and the baselines beside
//! it. The same run then drives the robot of the navigation experiment for a short trial (the
//! ablation tables over a directory of runs are sgm-eval's tests).
//! `configs/sim.toml`, every `configs/ablation/*.toml` and the CPU recipe's `configs/curves/*.toml`
//! parse, each a one-key change of its set's full model.

mod common;

use sgm_data::{DatasetConfig, Split};
use sgm_model::SgmConfig;
use sgm_train::train_loop::prepare_data;
use sgm_train::{TrainFile, train};

#[test]
fn configs_sim_toml_is_the_offline_default() {
    let f = TrainFile::load(&common::configs_dir().join("sim.toml")).unwrap();
    let DatasetConfig::Sim(sim) = &f.data else {
        panic!("configs/sim.toml is not a sim config: {:?}", f.data)
    };
    assert!(sim.generate.is_some(), "it must generate its own data");
    assert!(f.train.evaluate_test);
}

#[test]
fn the_accuracy_ablation_switches_one_default_off_per_config() {
    // The full run is the offline default's job without its lambda_top (top_mode's switch).
    check_accuracy_ablation("ablation_accuracy", "sim.toml");
}

#[test]
fn the_hotel_accuracy_ablation_is_the_same_switches_on_the_quick_hotel_job() {
    check_accuracy_ablation("ablation_accuracy_hotel", "quick/hotel.toml");
    // ... and the same switches, file for file, as the simulated set.
    let configs = common::configs_dir();
    for entry in std::fs::read_dir(configs.join("ablation_accuracy_hotel")).unwrap() {
        let path = entry.unwrap().path();
        let sim = configs
            .join("ablation_accuracy")
            .join(path.file_name().unwrap());
        let (h, s) = (
            TrainFile::load(&path).unwrap(),
            TrainFile::load(&sim).unwrap(),
        );
        assert_eq!(h.model, s.model, "{}", path.display());
        assert_eq!(h.train.prob_target, s.train.prob_target);
        assert_eq!(h.train.lambda_top, s.train.lambda_top);
    }
}

/// Every config in `dir` (relative to `configs/`) is `reference`'s job with one default
/// switched off (`full`: none, `paper_reading`: all seven, `top_mode`: none, lambda_top on).
fn check_accuracy_ablation(dir: &str, reference: &str) {
    let configs = common::configs_dir();
    let dir = configs.join(dir);
    let full = TrainFile::load(&dir.join("full.toml")).unwrap();
    let job = TrainFile::load(&configs.join(reference)).unwrap();
    assert_eq!(full.data, job.data);
    assert_eq!(full.model, job.model);
    let mut job_train = job.train.clone();
    job_train.evaluate_test = false;
    job_train.lambda_top = 0.0;
    assert_eq!(full.train, job_train);
    let switches = |f: &TrainFile| {
        let m = f.model.resolve(10, 20, 0.1).unwrap();
        [
            m.ego_heading,
            m.agent_features,
            m.decoder.heading,
            m.decoder.motion_prior,
            m.triplet.edge_token == sgm_model::EdgeToken::Feature,
            m.position_scale != 1.0,
            f.train.prob_target == sgm_model::ProbTarget::Soft,
        ]
    };
    assert_eq!(switches(&full), [true; 7]);
    let mut names = Vec::new();
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let f = TrainFile::load(&path).unwrap();
        assert_eq!(f.data, full.data, "{}", path.display());
        let name = path.file_stem().unwrap().to_string_lossy().into_owned();
        // top_mode is the one config that switches an extra term *on* (lambda_top, off by
        // default and absent from the paper); every other config leaves it at 0.
        let top = f.train.lambda_top;
        if name == "top_mode" {
            assert!(top > 0.0, "{name}: lambda_top = {top}");
        } else {
            assert_eq!(top, 0.0, "{name}");
        }
        let mut train = f.train.clone();
        train.prob_target = full.train.prob_target;
        train.lambda_top = full.train.lambda_top;
        assert_eq!(train, full.train, "{}", path.display());
        let off = switches(&f).iter().filter(|&&on| !on).count();
        match name.as_str() {
            "full" | "top_mode" => assert_eq!(off, 0, "{name}"),
            "paper_reading" => assert_eq!(off, 7),
            _ => assert_eq!(off, 1, "{name}"),
        }
        names.push(name);
    }
    names.sort();
    assert_eq!(
        names,
        [
            "edge_scaled",
            "full",
            "hard_prob",
            "no_agent_features",
            "no_decoder_heading",
            "no_ego_heading",
            "no_motion_prior",
            "paper_reading",
            "top_mode",
            "unscaled"
        ]
    );
}

#[test]
fn the_ablation_configs_are_sim_jobs_that_differ_from_full_in_one_model_key() {
    check_module_ablation(
        "ablation",
        "",
        &[
            "full",
            "k1",
            "k5",
            "minimal",
            "no_community",
            "no_global_scan",
            "no_neighbourhood",
            "no_triplet",
        ],
    );
}

#[test]
fn the_cpu_recipe_module_ablation_is_configs_cpu_sim_toml_with_one_module_off() {
    check_module_ablation("curves", "_4x", &["full_4x", "minimal_4x", "no_triplet_4x"]);
    let configs = common::configs_dir();
    let full = TrainFile::load(&configs.join("curves/full_4x.toml")).unwrap();
    let recipe = TrainFile::load(&configs.join("cpu/sim.toml")).unwrap();
    assert_eq!(
        (full.data, full.model, full.train),
        (recipe.data, recipe.model, recipe.train)
    );
}

#[test]
fn the_triplet_ablations_are_their_recipes_with_the_triplet_off() {
    let configs = common::configs_dir();
    // The real scenes' CPU recipes, and the simulated crowd's offline default.
    for (scene, recipe) in [("hotel", "cpu/hotel"), ("univ", "cpu/univ"), ("sim", "sim")] {
        let dir = format!("triplet_{scene}");
        check_module_ablation(&dir, "", &["full", "no_triplet"]);
        let full = TrainFile::load(&configs.join(&dir).join("full.toml")).unwrap();
        let recipe = TrainFile::load(&configs.join(format!("{recipe}.toml"))).unwrap();
        assert_eq!(
            (full.data, full.model, full.train),
            (recipe.data, recipe.model, recipe.train),
            "{dir}/full.toml"
        );
        let off = TrainFile::load(&configs.join(&dir).join("no_triplet.toml")).unwrap();
        assert!(
            !off.model.resolve(10, 20, 0.1).unwrap().triplet.enabled,
            "{dir}"
        );
    }
}

/// Every config in `dir` (relative to `configs/`) is `full<suffix>.toml`'s job with one model key
/// changed (`minimal<suffix>`: every module off); the file stems are `names`.
fn check_module_ablation(dir: &str, suffix: &str, names: &[&str]) {
    let dir = common::configs_dir().join(dir);
    let full = TrainFile::load(&dir.join(format!("full{suffix}.toml"))).unwrap();
    let mut seen = Vec::new();
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let f = TrainFile::load(&path).unwrap();
        assert_eq!(f.data, full.data, "{}", path.display());
        assert_eq!(f.train, full.train, "{}", path.display());
        let model = |f: &TrainFile| f.model.resolve(10, 20, 0.1).unwrap();
        let (a, b) = (model(&full), model(&f));
        let switches = |m: &SgmConfig| {
            [
                m.global_scan.enabled,
                m.community.enabled,
                m.triplet.enabled,
                m.neighbourhood.enabled,
            ]
        };
        let mut differences: Vec<bool> = switches(&a)
            .iter()
            .zip(switches(&b))
            .map(|(x, y)| *x != y)
            .collect();
        differences.push(a.modes() != b.modes());
        let name = path.file_stem().unwrap().to_string_lossy().into_owned();
        match name.strip_suffix(suffix).unwrap_or(&name) {
            "full" => assert!(!differences.iter().any(|&d| d)),
            "minimal" => {
                assert_eq!(switches(&b), [false; 4])
            }
            _ => assert_eq!(differences.iter().filter(|&&d| d).count(), 1, "{name}"),
        }
        seen.push(name);
    }
    seen.sort();
    assert_eq!(seen, names);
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

    let runs = tempfile::tempdir().unwrap();
    let out = runs.path().join("tiny");
    let summary = train(common::options(&cfg, data.path(), &out)).unwrap();
    assert_eq!(summary.epochs_done, 1);
    assert_eq!(std::fs::read(&meta).unwrap(), first);
    #[allow(deprecated)]
    let device = burn::prelude::Device::ndarray();
    let options = sgm_core::ScoreOptions {
        k: Some(20),
        batch_size: 16,
        compare: true,
        ..Default::default()
    };
    let report = sgm_core::score_run(&out, data.path(), &device, &options)
        .unwrap()
        .report;
    let scene = &report.scenes[0];
    // The bar it must clear is printed beside it, scored on the same windows.
    let names: Vec<&str> = report.baselines.iter().map(|b| b.method.as_str()).collect();
    assert_eq!(names, ["CVM", "CVM-S (K=20)"]);
    for b in &report.baselines {
        assert_eq!(b.scenes[0].metrics.windows, scene.metrics.windows);
        assert!(report.text().contains(&b.method), "{}", report.text());
    }
    assert_eq!(scene.scene, "sim");
    assert_eq!(report.k, 3, "the model's 3 modes");
    assert!(scene.metrics.windows > 0 && scene.metrics.min_ade.is_finite());
    assert!(report.text().contains("sim"));
    // Simulated windows carry true groups and the model has S: community recovery is scored.
    let community = scene.community.expect("sim windows have groups");
    assert!(community.windows > 0 && community.agents >= 2 * community.windows);
    let recovery = community.model.expect("the model's argmax S is scored");
    // The scored recovery is the model's own S, averaged over the windows with true groups:
    // recomputed here from the model's forecasts of the same windows.
    let (_, mut forecaster) = sgm_core::RunDir::open(&out)
        .unwrap()
        .forecaster(&device, Some(20))
        .unwrap();
    let test = cfg.data.load(data.path(), Split::Test).unwrap().windows;
    let (mut sum, mut windows) = (sgm_core::community::Recovery::default(), 0);
    // In the scorer's batches of 16 (above), so that padding is the same.
    let forecasts = test
        .chunks(16)
        .flat_map(|c| sgm_core::Forecaster::forecast(&mut forecaster, c).unwrap());
    for (w, f) in test.iter().zip(forecasts) {
        let Some((idx, truth)) = sgm_core::community::true_groups(w) else {
            continue;
        };
        let s = f.assignments.expect("the model has its community module");
        let found = sgm_core::community::on_scored(&idx, &sgm_core::community::argmax_labels(&s));
        sum += sgm_core::community::Recovery::between(&truth, &found);
        windows += 1;
    }
    assert_eq!(windows, community.windows);
    assert!(
        (sum.ari / windows as f64 - recovery.ari).abs() < 1e-9,
        "{recovery:?}"
    );
    assert!(
        (sum.nmi / windows as f64 - recovery.nmi).abs() < 1e-9,
        "{recovery:?}"
    );
    assert_ne!(
        recovery, community.baseline,
        "the model's S, not the baseline's"
    );
    assert!(report.text().contains("community recovery"));

    // The trained model drives the robot: one short trial, predicting every frame.
    let (model_cfg, model) = sgm_core::RunDir::open(&out).unwrap().load(&device).unwrap();
    let nav = sgm_sim::navigate::NavConfig {
        time_limit: 2.0,
        ..Default::default()
    };
    let mut sgm = sgm_sim::navigate::SgmOnline {
        predictor: sgm_model::Predictor::new(
            model,
            &model_cfg,
            &device,
            sgm_model::PredictorSettings::default(),
        ),
        decoding: Default::default(),
    };
    let world = sgm_sim::navigate::trial_world(&nav.scenario, 0, 0);
    let r = sgm_sim::navigate::run_trial(world.clone(), &nav, Some(&mut sgm), None).unwrap();
    assert_eq!(r.frames, 20, "2 s at 10 FPS, the goal being 14 m away");
    assert!(!r.reached && r.predict_ms > 0.0 && r.min_clearance.is_finite());
    // The same trial steered by the forecasts the decoding rules reorder.
    sgm.decoding = sgm_core::decoding::Decoding {
        top_mode: Some(Default::default()),
        scene_modes: Some(Default::default()),
    };
    let ruled = sgm_sim::navigate::run_trial(world, &nav, Some(&mut sgm), None).unwrap();
    assert_eq!(ruled.frames, 20);
    assert!(ruled.min_clearance.is_finite());
}
