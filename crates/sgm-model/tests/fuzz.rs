//! Fuzzed checkpoint loading: a model directory whose `model_config.json` was edited
//! at random (values of every type, keys removed, text truncated or with bytes flipped), whose
//! `SHA256SUMS` is arbitrary text, or whose `model.bpk` has bytes changed, seeded and bounded
//! (`CASES` cases per property, a fixed RNG seed, no failure files written).
//!
//! The properties: nothing panics; a load fails with an error naming the file at fault, or
//! succeeds with a model whose forecast of a small scene is finite with probabilities summing
//! to one; an arbitrary manifest is an error naming it; with the true manifest present, any
//! change to the weights' bytes is caught and named.

use std::path::Path;
use std::sync::OnceLock;

use burn::prelude::*;
use burn::tensor::Distribution;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};
use serde_json::{Value, json};
use sgm_model::checkpoint::{CONFIG_FILE, MANIFEST_FILE, WEIGHTS_FILE};
use sgm_model::{SgmConfig, SgmInput, load_model, save_model};

/// Cases per property.
const CASES: u32 = 96;

fn device() -> Device {
    #[allow(deprecated)]
    let device = Device::ndarray();
    device
}

/// A small saved model: its directory (kept for the whole test binary) and config JSON.
fn base() -> &'static (tempfile::TempDir, Value) {
    static BASE: OnceLock<(tempfile::TempDir, Value)> = OnceLock::new();
    BASE.get_or_init(|| {
        let device = device();
        device.seed(5);
        let cfg = SgmConfig::tiny().with_t_obs(4).with_t_pred(3);
        let dir = tempfile::tempdir().unwrap();
        save_model(dir.path(), &cfg, &cfg.init(&device)).unwrap();
        let text = std::fs::read_to_string(dir.path().join(CONFIG_FILE)).unwrap();
        (dir, serde_json::from_str(&text).unwrap())
    })
}

/// A copy of the base directory with `config` (text) and `weights` (bytes), and the manifest
/// when `manifest` is set.
fn write_dir(config: &[u8], weights: &[u8], manifest: Option<&[u8]>) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join(CONFIG_FILE), config).unwrap();
    std::fs::write(dir.path().join(WEIGHTS_FILE), weights).unwrap();
    if let Some(m) = manifest {
        std::fs::write(dir.path().join(MANIFEST_FILE), m).unwrap();
    }
    dir
}

fn base_weights() -> Vec<u8> {
    std::fs::read(base().0.path().join(WEIGHTS_FILE)).unwrap()
}

/// JSON values a hand edit, a bad tool or a damaged file might leave.
fn value() -> impl Strategy<Value = Value> {
    prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::Bool),
        prop::sample::select(vec![0i64, 1, 2, 3, 5, 7, 65, -1, 100_000, i64::MAX])
            .prop_map(|v| json!(v)),
        prop::sample::select(vec![0.0f64, -0.5, 0.25, 3.5, 1e-300, 1e-40, 1e39, 1e300])
            .prop_map(|v| json!(v)),
        prop::sample::select(vec![
            "Robot",
            "MostCentral",
            "Scan",
            "Attention",
            "Fused",
            "Sequential",
            "Prefix",
            "Feature",
            "Scaled",
            "most_central",
            "attention",
            "kmeans",
            "",
            "x",
            "NaN",
        ])
        .prop_map(|s| json!(s)),
        Just(json!([])),
        Just(json!({})),
        Just(json!([1, 2])),
    ]
}

/// One edit of the config object: set a key of one of its tables (the top, a module's table
/// such as `community`, or one nested deeper such as `community.kmeans`), or remove it.
#[derive(Debug, Clone)]
enum Edit {
    Set(usize, usize, Value),
    Remove(usize, usize),
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        4 => (any::<usize>(), any::<usize>(), value()).prop_map(|(k, t, v)| Edit::Set(k, t, v)),
        1 => (any::<usize>(), any::<usize>()).prop_map(|(k, t)| Edit::Remove(k, t)),
    ]
}

/// The table at `path` (keys from the top) of `config` and every table under it, depth first.
fn tables(config: &Value, path: Vec<String>, out: &mut Vec<Vec<String>>) {
    if let Value::Object(map) = config {
        out.push(path.clone());
        for (k, v) in map {
            let mut inner = path.clone();
            inner.push(k.clone());
            tables(v, inner, out);
        }
    }
}

fn apply(config: &mut Value, edit: &Edit) {
    let (k, t) = match edit {
        Edit::Set(k, t, _) | Edit::Remove(k, t) => (*k, *t),
    };
    // The tables as they are now: an earlier edit may have replaced one.
    let mut all = Vec::new();
    tables(config, Vec::new(), &mut all);
    let mut obj = config.as_object_mut().unwrap();
    for part in &all[t % all.len()] {
        obj = obj.get_mut(part).unwrap().as_object_mut().unwrap();
    }
    if obj.is_empty() {
        return;
    }
    let key = obj.keys().nth(k % obj.len()).unwrap().clone();
    match edit {
        Edit::Set(_, _, v) => {
            obj.insert(key, v.clone());
        }
        Edit::Remove(..) => {
            obj.remove(&key);
        }
    }
}

/// The loaded model forecasts a random 3-agent scene with finite values.
fn check_forecast(dir: &Path) -> Result<(), TestCaseError> {
    let device = device();
    match load_model(dir, &device) {
        Ok((cfg, model)) => {
            let x = Tensor::<4>::random(
                [1, 3, cfg.t_obs, 2],
                Distribution::Uniform(-3.0, 3.0),
                &device,
            );
            let mask = Tensor::<2>::ones([1, 3], &device).equal_elem(1.0);
            let out = model.forward(SgmInput::new(x, mask));
            let traj: Vec<f32> = out
                .trajectories
                .clone()
                .into_data()
                .try_to_vec::<f32>()
                .unwrap();
            prop_assert!(
                traj.iter().all(|v| v.is_finite()),
                "non-finite forecast from {cfg:?}"
            );
            let pi: Vec<f32> = out
                .probabilities()
                .sum_dim(2)
                .into_data()
                .try_to_vec::<f32>()
                .unwrap();
            prop_assert!(pi.iter().all(|s| (s - 1.0).abs() < 1e-4), "π sums {pi:?}");
        }
        Err(e) => {
            let msg = e.to_string();
            prop_assert!(
                [CONFIG_FILE, WEIGHTS_FILE, MANIFEST_FILE]
                    .iter()
                    .any(|f| msg.contains(f)),
                "`{msg}` names no file of the directory"
            );
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(Config { rng_seed: RngSeed::Fixed(0x5eed), failure_persistence: None, ..Config::with_cases(CASES) })]

    #[test]
    fn an_edited_config_loads_to_a_finite_model_or_fails_naming_it(
        edits in prop::collection::vec(edit(), 1..4),
    ) {
        let mut cfg = base().1.clone();
        for e in &edits {
            apply(&mut cfg, e);
        }
        let dir = write_dir(cfg.to_string().as_bytes(), &base_weights(), None);
        check_forecast(dir.path())?;
    }

    #[test]
    fn a_damaged_config_text_fails_naming_it(
        cut in any::<prop::sample::Index>(),
        flips in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..4),
    ) {
        let mut text = serde_json::to_vec_pretty(&base().1).unwrap();
        for (at, b) in &flips {
            let i = at.index(text.len());
            text[i] = *b;
        }
        let n = cut.index(text.len() + 1);
        text.truncate(n);
        let dir = write_dir(&text, &base_weights(), None);
        check_forecast(dir.path())?;
    }

    #[test]
    fn an_arbitrary_manifest_fails_naming_it(text in "(\\PC{0,80}\n?){0,4}", raw in prop::collection::vec(any::<u8>(), 0..200)) {
        // Random text never lists both files with their digests, so it can only fail, and the
        // error must name the manifest: a manifest that verifies nothing is never a pass.
        for manifest in [text.into_bytes(), raw] {
            let cfg = serde_json::to_vec(&base().1).unwrap();
            let dir = write_dir(&cfg, &base_weights(), Some(&manifest));
            let e = load_model(dir.path(), &device()).err();
            prop_assert!(
                e.as_ref().is_some_and(|e| e.to_string().contains(MANIFEST_FILE)),
                "{:?}: {e:?}", String::from_utf8_lossy(&manifest)
            );
        }
    }

    #[test]
    fn any_change_to_the_weights_is_caught_by_the_manifest(
        flips in prop::collection::vec((any::<prop::sample::Index>(), 1u8..=255), 1..4),
        cut in prop::option::weighted(0.3, any::<prop::sample::Index>()),
    ) {
        let mut w = base_weights();
        let mut seen = std::collections::HashSet::new();
        for (at, x) in &flips {
            let i = at.index(w.len());
            if seen.insert(i) {
                w[i] ^= *x; // x ≠ 0 and each byte flipped once: the bytes differ
            }
        }
        if let Some(c) = cut {
            w.truncate(c.index(w.len()));
        }
        let manifest = std::fs::read(base().0.path().join(MANIFEST_FILE)).unwrap();
        let cfg = std::fs::read(base().0.path().join(CONFIG_FILE)).unwrap();
        let dir = write_dir(&cfg, &w, Some(&manifest));
        let e = load_model(dir.path(), &device()).err();
        prop_assert!(e.as_ref().is_some_and(|e| e.to_string().contains(WEIGHTS_FILE)), "{e:?}");
        // Without the manifest the same bytes are a clear error or a model that still loads.
        std::fs::remove_file(dir.path().join(MANIFEST_FILE)).unwrap();
        if let Err(e) = load_model(dir.path(), &device()) {
            prop_assert!(e.to_string().contains(WEIGHTS_FILE), "{e}");
        }
    }
}
