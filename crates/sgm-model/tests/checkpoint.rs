//! A saved model directory reloads, in a fresh model, to the same predictions; bad directories
//! are errors that name the file.

use burn::prelude::*;
use burn::tensor::{Distribution, Tolerance};
use sgm_model::checkpoint::{Verification, load_model_checked};
use sgm_model::{SgmConfig, SgmInput, load_model, save_model};

fn device() -> Device {
    #[allow(deprecated)]
    let device = Device::ndarray();
    device
}

fn config() -> SgmConfig {
    SgmConfig::tiny()
}

#[test]
fn save_then_load_reproduces_predictions() {
    let device = device();
    device.seed(90);
    let cfg = config();
    let model = cfg.init(&device);
    let dir = tempfile::tempdir().unwrap();
    save_model(dir.path(), &cfg, &model).unwrap();
    assert!(dir.path().join("model_config.json").exists());
    assert!(dir.path().join("model.bpk").exists());

    device.seed(91); // a different init, overwritten by the record
    let (back_cfg, back) = load_model(dir.path(), &device).unwrap();
    assert_eq!(back_cfg.modes(), 3);
    let x = Tensor::<4>::random([1, 3, 8, 2], Distribution::Uniform(-3.0, 3.0), &device);
    let mask = Tensor::<2>::ones([1, 3], &device).equal_elem(1.0);
    let a = model.forward(SgmInput::new(x.clone(), mask.clone()));
    let b = back.forward(SgmInput::new(x, mask));
    a.trajectories
        .into_data()
        .assert_approx_eq::<f32>(&b.trajectories.into_data(), Tolerance::absolute(0.0));
}

#[test]
fn errors_name_the_file() {
    let device = device();
    let dir = tempfile::tempdir().unwrap();
    let e = load_model(dir.path(), &device).unwrap_err().to_string();
    assert!(e.contains("model_config.json"), "{e}");

    let zero = serde_json::to_string(&config().with_d_model(0)).unwrap();
    std::fs::write(dir.path().join("model_config.json"), zero).unwrap();
    let e = load_model(dir.path(), &device).unwrap_err().to_string();
    assert!(
        e.contains("model_config.json") && e.contains("d_model"),
        "{e}"
    );

    // Weights of another architecture do not load silently (a hand-edited config, with the
    // manifest that would catch the edit removed).
    let small = config();
    save_model(dir.path(), &small, &small.init(&device)).unwrap();
    std::fs::remove_file(dir.path().join("SHA256SUMS")).unwrap();
    let other = config().with_d_model(24);
    std::fs::write(
        dir.path().join("model_config.json"),
        serde_json::to_string(&other).unwrap(),
    )
    .unwrap();
    let e = load_model(dir.path(), &device).unwrap_err().to_string();
    assert!(e.contains("model.bpk"), "{e}");
}

#[test]
fn a_config_written_before_a_key_existed_loads_with_its_default() {
    // Checkpoints written before `community.orthogonality` (and any later key) keep loading.
    let device = device();
    device.seed(92);
    let cfg = config().edited(|c| c.community.max_communities = 5);
    let dir = tempfile::tempdir().unwrap();
    save_model(dir.path(), &cfg, &cfg.init(&device)).unwrap();
    let path = dir.path().join("model_config.json");
    let mut json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    json["community"]
        .as_object_mut()
        .unwrap()
        .remove("orthogonality")
        .expect("the key is written");
    json["graph"].as_object_mut().unwrap().remove("top_k");
    std::fs::write(&path, serde_json::to_string(&json).unwrap()).unwrap();
    // Checkpoints from before the manifest have none.
    std::fs::remove_file(dir.path().join("SHA256SUMS")).unwrap();
    let (back, _) = load_model(dir.path(), &device).unwrap();
    assert_eq!(back.community.orthogonality, 0.0);
    assert_eq!(back.graph.top_k, SgmConfig::new().graph.top_k);
    assert_eq!(back.community.max_communities, 5, "keys present are kept");
}

#[test]
fn a_checkpoint_written_before_the_new_frames_loads_as_the_papers_reading() {
    // Checkpoints trained before design §13 lack its keys: they must come back as the model
    // they were (raw meters, cumsum decoder, scaled edge token), and their weights must load.
    let device = device();
    device.seed(93);
    let cfg = config().paper_reading();
    let dir = tempfile::tempdir().unwrap();
    save_model(dir.path(), &cfg, &cfg.init(&device)).unwrap();
    let path = dir.path().join("model_config.json");
    let mut json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    for key in [
        "position_scale",
        "ego_heading",
        "agent_features",
        "decoder.heading",
        "decoder.motion_prior",
        "triplet.edge_token",
        "heading_min_step",
    ] {
        let (table, key) = match key.split_once('.') {
            Some((table, key)) => (&mut json[table], key),
            None => (&mut json, key),
        };
        table
            .as_object_mut()
            .unwrap()
            .remove(key)
            .unwrap_or_else(|| panic!("{key} is written"));
    }
    std::fs::write(&path, serde_json::to_string(&json).unwrap()).unwrap();
    // Checkpoints from before the manifest have none.
    std::fs::remove_file(dir.path().join("SHA256SUMS")).unwrap();
    let (back, model) = load_model(dir.path(), &device).unwrap();
    assert!(!back.decoder.motion_prior && !back.agent_features && !back.ego_heading);
    assert_eq!(back.position_scale, 1.0);
    assert!(model.decoder.anchors.is_none());
}

#[test]
fn fitted_anchors_and_their_shares_travel_with_the_checkpoint() {
    let device = device();
    device.seed(94);
    let cfg = config();
    let mut model = cfg.init(&device);
    let (k, tp) = (cfg.modes(), cfg.t_pred);
    let anchors = sgm_model::Anchors {
        modes: k,
        t_pred: tp,
        offsets: (0..k * tp * 2).map(|v| v as f32 * 0.01).collect(),
        // Shares k, k − 1, …, 1 over their sum: distinct, and summing to 1.
        weights: (1..=k)
            .rev()
            .map(|w| w as f32 / (k * (k + 1) / 2) as f32)
            .collect(),
    };
    assert!(model.set_anchors(&anchors));
    let dir = tempfile::tempdir().unwrap();
    save_model(dir.path(), &cfg, &model).unwrap();
    let (_, back) = load_model(dir.path(), &device).unwrap();
    let offsets = back.decoder.anchors.as_ref().unwrap().val().into_data();
    assert_eq!(offsets.try_to_vec::<f32>().unwrap(), anchors.offsets);
    let last = back.decoder.prob.linears.last().unwrap();
    let bias: Vec<f32> = last
        .bias
        .as_ref()
        .unwrap()
        .val()
        .into_data()
        .try_to_vec()
        .unwrap();
    for (b, w) in bias.iter().zip(&anchors.weights) {
        assert!((b - w.ln()).abs() < 1e-6);
    }
}

#[test]
fn a_changed_byte_is_caught_by_the_manifest_and_named() {
    // Bit rot or a partial copy that kept the size: the weights would load and predict garbage.
    let device = device();
    device.seed(94);
    let cfg = config();
    let dir = tempfile::tempdir().unwrap();
    save_model(dir.path(), &cfg, &cfg.init(&device)).unwrap();
    let manifest = std::fs::read_to_string(dir.path().join("SHA256SUMS")).unwrap();
    let names: Vec<&str> = manifest
        .lines()
        .map(|l| l.split_once("  ").unwrap().1)
        .collect();
    assert_eq!(names, ["model_config.json", "model.bpk"]);
    let checked = sgm_model::checkpoint::verify_manifest(dir.path(), &[]).unwrap();
    assert_eq!(checked, Verification::Checked);

    let weights = dir.path().join("model.bpk");
    let mut bytes = std::fs::read(&weights).unwrap();
    let at = bytes.len() - 7; // inside the tensor data, past the header
    bytes[at] ^= 0x10;
    std::fs::write(&weights, &bytes).unwrap();
    let e = load_model(dir.path(), &device).unwrap_err();
    assert!(
        matches!(e, sgm_model::CheckpointError::Checksum { .. }),
        "{e}"
    );
    let msg = e.to_string();
    assert!(
        msg.contains("model.bpk: SHA-256") && msg.contains("SHA256SUMS"),
        "{msg}"
    );

    // A garbled manifest is an error naming its line, not a silent pass.
    std::fs::write(dir.path().join("SHA256SUMS"), "abc  model.bpk\n").unwrap();
    let msg = load_model(dir.path(), &device).unwrap_err().to_string();
    assert!(
        msg.contains("SHA256SUMS:1: the digest is not 64 hex digits"),
        "{msg}"
    );
    // Without a manifest (an older checkpoint, or one written by other code) it loads, and
    // says that nothing was checked: plain Burn users never need the file.
    std::fs::remove_file(dir.path().join("SHA256SUMS")).unwrap();
    bytes[at] ^= 0x10;
    std::fs::write(&weights, &bytes).unwrap();
    let (_, _, checked) = load_model_checked(dir.path(), &device).unwrap();
    assert_eq!(checked, Verification::NoManifest);
    let warning = sgm_model::checkpoint::unverified_warning(dir.path());
    assert!(
        warning.contains("has no SHA256SUMS") && warning.contains("model.bpk loaded unchecked"),
        "{warning}"
    );
}

#[test]
fn a_manifest_that_leaves_out_a_file_it_should_check_is_an_error() {
    // A manifest that verifies less than loading reads is a hole: the unlisted file would load
    // unchecked. Each damaged manifest must fail, naming what it lacks or its bad line, and a
    // reordered one (the same entries) still verifies.
    let device = device();
    let cfg = config();
    let dir = tempfile::tempdir().unwrap();
    save_model(dir.path(), &cfg, &cfg.init(&device)).unwrap();
    let path = dir.path().join("SHA256SUMS");
    let full = std::fs::read_to_string(&path).unwrap();
    let lines: Vec<&str> = full.lines().collect();
    assert_eq!(lines.len(), 2, "{full}");
    let (config_line, weights_line) = (lines[0], lines[1]);
    assert!(weights_line.ends_with("  model.bpk"), "{full}");
    let load = |manifest: &str| {
        std::fs::write(&path, manifest).unwrap();
        load_model_checked(dir.path(), &device).map(|(_, _, v)| v)
    };
    let fails_with = |manifest: &str, wanted: &str| {
        let msg = load(manifest).unwrap_err().to_string();
        assert!(msg.contains(wanted), "{manifest:?}: {msg}");
    };

    assert_eq!(
        load(&format!("{weights_line}\n{config_line}\n")).unwrap(),
        Verification::Checked,
        "reordered"
    );
    let unlisted = "SHA256SUMS: lists no SHA-256 for";
    fails_with("", &format!("{unlisted} model_config.json, model.bpk"));
    fails_with("\n\n", &format!("{unlisted} model_config.json, model.bpk"));
    fails_with(
        &format!("{config_line}\n"),
        &format!("{unlisted} model.bpk,"),
    );
    fails_with(
        &format!("{weights_line}\n"),
        &format!("{unlisted} model_config.json,"),
    );
    // Truncated at a line's end loses the weights' line; inside it, the digest or the name.
    fails_with(&format!("{config_line}\n"), "would load unchecked");
    let cut = full.len() - "model.bpk\n".len() - 10;
    fails_with(&full[..cut], "SHA256SUMS:2: expected `<sha256>  <file>`");
    fails_with(&full[..full.len() - 4], &format!("{unlisted} model.bpk"));
    fails_with(&full[..40], "SHA256SUMS:1: expected `<sha256>  <file>`");
    // A file listed twice, with the same or another digest.
    fails_with(
        &format!("{full}{weights_line}\n"),
        "SHA256SUMS:3: `model.bpk` is listed again (first at line 2)",
    );
    let other = format!("{}{}", "0".repeat(64), &weights_line[64..]);
    fails_with(
        &format!("{other}\n{full}"),
        "SHA256SUMS:3: `model.bpk` is listed again (first at line 1)",
    );
    // The untouched manifest still verifies, so each failure above was the manifest's.
    assert_eq!(load(&full).unwrap(), Verification::Checked);
}

#[test]
fn a_directory_parked_by_an_interrupted_swap_is_put_back() {
    // A crash between `best` → `.best.old` and `.best.staging` → `best` leaves no `best`:
    // loading it restores the parked directory.
    let device = device();
    let cfg = config();
    let root = tempfile::tempdir().unwrap();
    let best = root.path().join("best");
    save_model(&best, &cfg, &cfg.init(&device)).unwrap();
    std::fs::rename(&best, root.path().join(".best.old")).unwrap();
    save_model(root.path().join(".best.staging"), &cfg, &cfg.init(&device)).unwrap();
    let (back, _) = load_model(&best, &device).unwrap();
    assert_eq!(back.modes(), cfg.modes());
    assert!(best.is_dir() && !root.path().join(".best.old").exists());
}

/// Every distinct `model_config.json` the shipped models have had (tests/fixtures/model_configs,
/// one per format change, named by date and model) still loads: its keys keep their values
/// (enum names in either spelling), keys it lacks take the paper's reading, and the config
/// round-trips through a fresh save.
#[test]
fn every_model_config_written_so_far_still_loads() {
    let fixtures =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/model_configs");
    let mut files: Vec<_> = std::fs::read_dir(&fixtures)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    assert!(files.len() >= 6, "{} fixtures", files.len());
    let paper = SgmConfig::paper().to_keys();
    for file in files {
        let dir = tempfile::tempdir().unwrap();
        std::fs::copy(&file, dir.path().join("model_config.json")).unwrap();
        let config = sgm_model::checkpoint::load_config(dir.path())
            .unwrap_or_else(|e| panic!("{}: {e}", file.display()));
        let written: sgm_model::Keys =
            serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
        let loaded = leaves(&config.to_keys());
        let spelled = |v: &serde_json::Value| match v {
            serde_json::Value::String(s) => {
                serde_json::Value::String(s.to_lowercase().replace('_', ""))
            }
            other => other.clone(),
        };
        // Every value written, flat keys read where they now live.
        let mut set = Vec::new();
        for (key, value) in &written {
            let path = sgm_model::keys::current_path(key, value);
            let mut one = sgm_model::Keys::new();
            one.insert(path, value.clone());
            for (path, v) in leaves(&one) {
                let got = loaded
                    .iter()
                    .find(|(p, _)| *p == path)
                    .unwrap_or_else(|| panic!("{}: {key} lands on no key", file.display()));
                assert_eq!(
                    spelled(&got.1),
                    spelled(&v),
                    "{}: {key} ({path})",
                    file.display()
                );
                set.push(path);
            }
        }
        // Every key it lacks takes the paper's.
        for (path, value) in leaves(&paper) {
            if !set.contains(&path) {
                let got = &loaded.iter().find(|(p, _)| *p == path).unwrap().1;
                assert_eq!(got, &value, "{}: {path} takes the paper's", file.display());
            }
        }
        let again = tempfile::tempdir().unwrap();
        std::fs::write(
            again.path().join("model_config.json"),
            serde_json::to_string(&config).unwrap(),
        )
        .unwrap();
        let back = sgm_model::checkpoint::load_config(again.path()).unwrap();
        assert_eq!(back.to_keys(), config.to_keys(), "{}", file.display());
    }
}

/// Every leaf of a key table as (dotted path, value); a path with dots is split into tables.
fn leaves(keys: &sgm_model::Keys) -> Vec<(String, serde_json::Value)> {
    fn walk(prefix: &str, v: &serde_json::Value, out: &mut Vec<(String, serde_json::Value)>) {
        match v {
            serde_json::Value::Object(map) => {
                for (k, v) in map {
                    let path = if prefix.is_empty() {
                        k.clone()
                    } else {
                        format!("{prefix}.{k}")
                    };
                    walk(&path, v, out);
                }
            }
            other => out.push((prefix.to_string(), other.clone())),
        }
    }
    let mut out = Vec::new();
    walk("", &serde_json::Value::Object(keys.clone()), &mut out);
    out
}

/// A key this version does not know is refused, naming it, rather than dropped.
#[test]
fn an_unknown_model_config_key_is_an_error_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("model_config.json"),
        r#"{"d_model": 64, "flux_capacitor": true}"#,
    )
    .unwrap();
    let e = sgm_model::checkpoint::load_config(dir.path())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("model_config.json") && e.contains("model.flux_capacitor: unknown key"),
        "{e}"
    );
}
