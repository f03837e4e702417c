//! The `sgm-eval` binary on a saved model: table, JSON, prediction export, and clear errors for
//! missing or mismatched run directories.

use std::path::Path;
use std::process::Command;

use burn::prelude::*;
use sgm_model::{SgmConfig, save_model};

fn write_tracks(path: &Path, frames: usize) {
    let mut s = String::from("frame,agent,x,y\n");
    for f in 0..frames {
        for a in 0..3 {
            s += &format!(
                "{f},{a},{:.3},{:.3}\n",
                a as f32 + f as f32 * 0.5,
                a as f32 * 2.0 + f as f32 * 0.1
            );
        }
    }
    std::fs::write(path, s).unwrap();
}

/// A run directory at `dir`: a tracks `[data]` section named `name` (dt 0.4, `t_obs` +
/// `t_pred`) in config.toml and an untrained tiny model windowed the same in best/.
fn tiny_run(dir: &Path, name: &str, t_obs: usize, t_pred: usize) -> SgmConfig {
    std::fs::write(
        dir.join("config.toml"),
        format!(
            "[data]\ndataset = \"tracks\"\nname = \"{name}\"\ntrain = [\"train.csv\"]\ntest = [\"test.csv\"]\nframe_step = 1\ndt = 0.4\nt_obs = {t_obs}\nt_pred = {t_pred}\n"
        ),
    )
    .unwrap();
    #[allow(deprecated)]
    let device = Device::ndarray();
    let cfg = SgmConfig::tiny()
        .edited(|c| c.decoder.modes = 4)
        .with_t_obs(t_obs)
        .with_t_pred(t_pred);
    save_model(dir.join("best"), &cfg, &cfg.init(&device)).unwrap();
    cfg
}

/// A run directory with an untrained tiny model on a toy tracks dataset.
fn toy_run(dir: &Path) -> SgmConfig {
    write_tracks(&dir.join("test.csv"), 12);
    write_tracks(&dir.join("train.csv"), 12);
    tiny_run(dir, "toy", 4, 3)
}

/// A temporary directory holding a [`toy_run`], and the path of a JSON report inside it.
fn toy_dir() -> (tempfile::TempDir, std::path::PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    toy_run(dir.path());
    let json = dir.path().join("r.json");
    (dir, json)
}

fn sgm_eval(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_sgm-eval"))
        .args(args)
        .output()
        .unwrap()
}

/// Runs `sgm-eval` with `args`, which must fail; its stderr.
fn sgm_eval_refused(args: &[&str]) -> String {
    let out = sgm_eval(args);
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!out.status.success(), "{args:?} succeeded: {err}");
    err
}

/// Fails the test with the run's stderr unless it succeeded.
fn succeeded(out: &std::process::Output) {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Runs `sgm-eval` with `args` and `--json json`, which must succeed; its stdout and report.
fn sgm_eval_json(args: &[&str], json: &Path) -> (String, serde_json::Value) {
    let out = sgm_eval(&[args, &["--json", json.to_str().unwrap()]].concat());
    succeeded(&out);
    let report = serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    (String::from_utf8_lossy(&out.stdout).into_owned(), report)
}

#[test]
fn evaluates_a_run_and_exports_every_prediction() {
    let (dir, json) = toy_dir();
    let d = dir.path().to_str().unwrap();
    let csv = dir.path().join("p.csv");
    let (stdout, report) = sgm_eval_json(
        &[
            "--checkpoint",
            d,
            "--data-dir",
            d,
            "--k",
            "4",
            "--export-predictions",
            csv.to_str().unwrap(),
        ],
        &json,
    );
    assert!(
        stdout.contains("minADE_4") && stdout.contains("toy"),
        "{stdout}"
    );
    // 12 frames, 4 + 3 per window: 6 windows of 3 agents.
    assert_eq!(report["scenes"]["toy"]["windows"], 6);
    assert_eq!(report["scenes"]["toy"]["agents"], 18);
    // CVM and CVM-S beside the model by default, on the same windows. The toy walkers are
    // straight lines at constant speed, so constant velocity is exact and its sampled version
    // (headings rotated by N(0, 25°)) is not.
    assert!(stdout.contains("beside the baselines"), "{stdout}");
    let baselines = report["baselines"].as_array().unwrap();
    assert_eq!(baselines.len(), 2, "{report}");
    assert_eq!(baselines[0]["method"], "CVM");
    assert_eq!(baselines[0]["k"], 1);
    assert_eq!(baselines[0]["scenes"]["toy"]["agents"], 18);
    assert!(baselines[0]["scenes"]["toy"]["min_fde"].as_f64().unwrap() < 1e-4);
    assert!(
        baselines[1]["method"]
            .as_str()
            .unwrap()
            .starts_with("CVM-S")
    );
    assert_eq!(baselines[1]["k"], 4);
    assert!(baselines[1]["scenes"]["toy"]["ade"].as_f64().unwrap() > 1e-3);
    // --compare picks them (cv-anchors: fitted on the toy train split, exact on straight
    // walkers as CVM is); --no-compare drops them.
    let (_, report) = sgm_eval_json(
        &[
            "--checkpoint",
            d,
            "--data-dir",
            d,
            "--compare",
            "cv-anchors",
        ],
        &json,
    );
    let baselines = report["baselines"].as_array().unwrap();
    assert_eq!(baselines.len(), 1, "{report}");
    assert!(
        baselines[0]["method"]
            .as_str()
            .unwrap()
            .starts_with("CV + anchors")
    );
    assert!(baselines[0]["scenes"]["toy"]["min_ade"].as_f64().unwrap() < 1e-4);
    let (stdout, report) =
        sgm_eval_json(&["--checkpoint", d, "--data-dir", d, "--no-compare"], &json);
    assert!(!stdout.contains("beside the baselines"));
    assert_eq!(report["baselines"], serde_json::json!([]));
    let rows = std::fs::read_to_string(&csv).unwrap();
    let mut lines = rows.lines();
    assert_eq!(
        lines.next().unwrap(),
        "scene,window,agent,mode,prob,t,x,y,gt_x,gt_y"
    );
    assert_eq!(lines.count(), 18 * 4 * 3);
    // --plot draws the best, worst and a random window as PNG.
    let plots = dir.path().join("plots");
    let out = sgm_eval(&[
        "--checkpoint",
        d,
        "--data-dir",
        d,
        "--plot",
        plots.to_str().unwrap(),
        "--plot-count",
        "1",
    ]);
    succeeded(&out);
    let pngs: Vec<_> = std::fs::read_dir(&plots)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(pngs.len(), 3, "{pngs:?}");
    assert!(
        pngs.iter()
            .all(|p| std::fs::read(p).unwrap().starts_with(b"\x89PNG"))
    );
    // --k 2 keeps the two most probable modes.
    let out = sgm_eval(&["--checkpoint", d, "--data-dir", d, "--k", "2", "--markdown"]);
    assert!(String::from_utf8_lossy(&out.stdout).contains("minADE_2"));
}

/// The method names of a report's baseline rows.
fn baseline_names(report: &serde_json::Value) -> Vec<&str> {
    report["baselines"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| b["method"].as_str().unwrap())
        .collect()
}

#[test]
fn scene_modes_rescore_the_most_probable_modes_and_add_a_cvm_s_row() {
    let (dir, json) = toy_dir();
    let d = dir.path().to_str().unwrap();
    let (_, plain) = sgm_eval_json(&["--checkpoint", d, "--data-dir", d], &json);
    let (stdout, report) = sgm_eval_json(
        &["--checkpoint", d, "--data-dir", d, "--scene-modes"],
        &json,
    );
    assert!(stdout.contains("+ scene modes"), "{stdout}");
    assert!(
        report["method"]
            .as_str()
            .unwrap()
            .ends_with("+ scene modes"),
        "{report}"
    );
    // Each agent keeps its paths, so minADE / minFDE stay; only which path is the most probable
    // can change.
    for key in ["min_ade", "min_fde", "agents"] {
        assert_eq!(
            report["scenes"]["toy"][key], plain["scenes"]["toy"][key],
            "{key}"
        );
    }
    let names = baseline_names(&report);
    assert_eq!(names.len(), 3, "{names:?}");
    assert!(names[1].starts_with("CVM-S") && !names[1].contains("scene modes"));
    assert!(names[2].starts_with("CVM-S") && names[2].ends_with("+ scene modes"));
    let err = sgm_eval_refused(&[
        "--checkpoint",
        d,
        "--data-dir",
        d,
        "--scene-min-ratio",
        "0.5",
    ]);
    assert!(err.contains("--scene-modes"), "{err}");
}

#[test]
fn min_risk_reports_the_medoid_as_the_most_probable_mode_and_adds_a_cvm_s_row() {
    let (dir, json) = toy_dir();
    let d = dir.path().to_str().unwrap();
    let (_, plain) = sgm_eval_json(&["--checkpoint", d, "--data-dir", d], &json);
    let (stdout, report) =
        sgm_eval_json(&["--checkpoint", d, "--data-dir", d, "--min-risk"], &json);
    assert!(stdout.contains("+ min-risk"), "{stdout}");
    let (toy, plain_toy) = (&report["scenes"]["toy"], &plain["scenes"]["toy"]);
    for key in ["min_ade", "min_fde", "agents"] {
        assert_eq!(toy[key], plain_toy[key], "{key}");
    }
    // With no prior (the default weight 0) the rule's pick is the medoid the plain table scores.
    assert_eq!(toy["ade"], plain_toy["medoid_ade"]);
    assert_eq!(toy["fde"], plain_toy["medoid_fde"]);
    // With a prior the modes stay too (which pick it moves is top_mode's unit tests': the toy
    // model's modes all but coincide).
    let (_, prior) = sgm_eval_json(
        &[
            "--checkpoint",
            d,
            "--data-dir",
            d,
            "--min-risk",
            "--cv-weight",
            "100",
        ],
        &json,
    );
    assert_eq!(prior["scenes"]["toy"]["min_ade"], plain_toy["min_ade"]);
    // Both rules: the per-agent one first, and a CVM-S row with both.
    let (_, both) = sgm_eval_json(
        &[
            "--checkpoint",
            d,
            "--data-dir",
            d,
            "--min-risk",
            "--scene-modes",
        ],
        &json,
    );
    assert_eq!(
        baseline_names(&both),
        [
            "CVM",
            "CVM-S (K=20)",
            "CVM-S (K=20) + min-risk + scene modes"
        ]
    );
    assert!(
        both["method"]
            .as_str()
            .unwrap()
            .ends_with("+ min-risk + scene modes")
    );
    let err = sgm_eval_refused(&["--checkpoint", d, "--data-dir", d, "--cv-weight", "1"]);
    assert!(err.contains("--min-risk"), "{err}");
    let run = ["--checkpoint", d, "--data-dir", d];
    let err = sgm_eval_refused(&[&run[..], &["--min-risk", "--cv-weight=-1"]].concat());
    assert!(
        err.contains("--cv-weight") && err.contains("finite number >= 0"),
        "{err}"
    );
}

#[test]
fn missing_and_mismatched_runs_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().to_str().unwrap();
    let err = sgm_eval_refused(&["--checkpoint", d, "--data-dir", d]);
    assert!(err.contains("not a run directory"), "{err}");

    let cfg = toy_run(dir.path());
    // A hand-edited config (its manifest, which would name the edit, removed).
    std::fs::remove_file(dir.path().join("best/SHA256SUMS")).unwrap();
    let other = cfg.with_d_model(24);
    std::fs::write(
        dir.path().join("best/model_config.json"),
        serde_json::to_string(&other).unwrap(),
    )
    .unwrap();
    let err = sgm_eval_refused(&["--checkpoint", d, "--data-dir", d]);
    assert!(err.contains("model.bpk"), "{err}");
}

#[test]
fn ablation_tables_from_a_directory_of_runs() {
    let root = tempfile::tempdir().unwrap();
    let run = root.path().join("toy");
    std::fs::create_dir(&run).unwrap();
    toy_run(&run);
    let out = sgm_eval(&[
        "--ablation",
        root.path().to_str().unwrap(),
        "--data-dir",
        run.to_str().unwrap(),
        "--markdown",
    ]);
    succeeded(&out);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("Module ablation") && stdout.contains("Number of modes"));
    // The toy data has no groups: no community scores; no metrics.csv: no training time.
    assert!(stdout.contains("| toy | 1 | ✓ | ✓ | ✓ |"), "{stdout}");
    assert!(stdout.contains("| - | - | - |"), "{stdout}");
    assert!(stdout.contains("| toy | 1 | 4 |"), "{stdout}");

    let empty = tempfile::tempdir().unwrap();
    let err = sgm_eval_refused(&["--ablation", empty.path().to_str().unwrap()]);
    assert!(err.contains("no finished runs"), "{err}");
}

#[test]
fn without_a_run_the_shipped_checkpoint_in_models_is_scored_and_named() {
    // A fresh clone has models/<scene> and no runs/: `sgm-eval --scene S` scores models/S and
    // says so; once runs/S exists, that run is scored instead.
    let dir = tempfile::tempdir().unwrap();
    let shipped = dir.path().join("models/sim");
    std::fs::create_dir_all(&shipped).unwrap();
    toy_run(&shipped);
    // The toy run's tracks live next to its config; the data directory is the run itself.
    let data = shipped.to_str().unwrap().to_string();
    let run = |cwd: &Path| {
        Command::new(env!("CARGO_BIN_EXE_sgm-eval"))
            .args(["--dataset", "sim", "--data-dir", &data])
            .current_dir(cwd)
            .output()
            .unwrap()
    };
    let out = run(dir.path());
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("runs/sim: no such run; scoring the shipped checkpoint models/sim"),
        "{stderr}"
    );
    assert!(stdout.contains("SGM (models/sim)"), "{stdout}");
    // A run of the user's own takes precedence.
    let own = dir.path().join("runs/sim");
    std::fs::create_dir_all(&own).unwrap();
    toy_run(&own);
    let out = run(dir.path());
    succeeded(&out);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("SGM (runs/sim)"), "{stdout}");
    assert!(!String::from_utf8_lossy(&out.stderr).contains("shipped"));
}

#[test]
fn a_checkpoint_without_a_manifest_is_scored_with_a_warning_and_one_that_lists_too_little_is_refused()
 {
    let dir = tempfile::tempdir().unwrap();
    toy_run(dir.path());
    let run = dir.path().to_str().unwrap();
    let manifest = dir.path().join("best/SHA256SUMS");
    let score = || sgm_eval(&["--checkpoint", run, "--data-dir", run, "--no-compare"]);
    let out = score();
    assert!(out.status.success());
    assert!(!String::from_utf8_lossy(&out.stderr).contains("warning"));

    let full = std::fs::read_to_string(&manifest).unwrap();
    let config_only: String = full.lines().take(1).map(|l| format!("{l}\n")).collect();
    std::fs::write(&manifest, config_only).unwrap();
    let out = score();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("best/SHA256SUMS: lists no SHA-256 for model.bpk"),
        "{stderr}"
    );

    std::fs::remove_file(&manifest).unwrap();
    let out = score();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("warning:")
            && stderr.contains(
                "best has no SHA256SUMS, so its model_config.json and model.bpk loaded unchecked"
            ),
        "{stderr}"
    );
}

/// A one-scene ETH/UCY tree (`<dir>/eth_ucy/hotel/test/walk.txt`): three walkers over 20
/// annotated frames (frame step 10, 2.5 FPS), enough for one T_obs 8 + T_pred 12 window.
fn write_hotel_test(dir: &Path) {
    let test = dir.join("eth_ucy/hotel/test");
    std::fs::create_dir_all(&test).unwrap();
    let mut s = String::new();
    for f in 0..20 {
        for a in 0..3 {
            s += &format!(
                "{}\t{}.0\t{:.3}\t{:.3}\n",
                f * 10,
                a + 1,
                f as f32 * 0.5,
                a as f32
            );
        }
    }
    std::fs::write(test.join("walk.txt"), s).unwrap();
}

#[test]
fn an_explicit_scene_is_obeyed_and_a_windowing_mismatch_names_both() {
    // --checkpoint with --scene scores the scene named, not the run's own data; a model trained
    // on other windows than the scene's is a clear error naming both windowings.
    let dir = tempfile::tempdir().unwrap();
    write_hotel_test(dir.path());
    let d = dir.path().to_str().unwrap();
    let toy = dir.path().join("toy");
    std::fs::create_dir_all(&toy).unwrap();
    toy_run(&toy); // T_obs 4, T_pred 3, its own tracks data
    let toy = toy.to_str().unwrap();
    let err = sgm_eval_refused(&["--checkpoint", toy, "--scene", "hotel", "--data-dir", d]);
    assert!(
        err.contains("trained on windows of T_obs 4 and T_pred 3")
            && err.contains("hotel test has T_obs 8 and T_pred 12"),
        "{err}"
    );
    // Without --scene the run's own data is scored, as before.
    let out = sgm_eval(&["--checkpoint", toy, "--data-dir", toy]);
    succeeded(&out);
    assert!(String::from_utf8_lossy(&out.stdout).contains("toy"));

    // A model windowed like ETH/UCY, in a run that trained on other data, scores hotel when
    // asked; `eth_ucy`, the configs' spelling of the dataset, is accepted.
    let run = dir.path().join("eth_like");
    std::fs::create_dir_all(&run).unwrap();
    tiny_run(&run, "elsewhere", 8, 12); // its tracks files do not exist: never read
    let run = run.to_str().unwrap();
    let out = sgm_eval(&[
        "--checkpoint",
        run,
        "--dataset",
        "eth_ucy",
        "--scene",
        "hotel",
        "--data-dir",
        d,
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    succeeded(&out);
    assert!(
        stdout.contains("hotel") && !stdout.contains("elsewhere"),
        "{stdout}"
    );
}
