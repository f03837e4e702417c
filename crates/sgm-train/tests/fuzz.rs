//! Fuzzed training configs: every shipped `configs/**/*.toml` with keys set to values
//! of every type, keys removed, unknown keys added, lines of noise inserted or the text cut
//! short, seeded and bounded (`CASES` cases per property, a fixed RNG seed, no failure files).
//!
//! The properties: nothing panics, from parsing through resolving the model and validating it;
//! an error names the file; a syntax error after well-formed text names its line; an unknown key
//! is named.

mod common;

use std::sync::OnceLock;

use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};
use sgm_train::TrainFile;
use toml::{Table, Value};

/// Cases per property.
const CASES: u32 = 256;

/// The shipped configs, as (file name, text).
fn shipped() -> &'static [(String, String)] {
    static FILES: OnceLock<Vec<(String, String)>> = OnceLock::new();
    FILES.get_or_init(|| {
        common::shipped_configs()
            .into_iter()
            .map(|p| {
                let name = p.file_name().unwrap().to_string_lossy().into_owned();
                (name, std::fs::read_to_string(&p).unwrap())
            })
            .collect()
    })
}

fn value() -> impl Strategy<Value = Value> {
    prop_oneof![
        any::<bool>().prop_map(Value::Boolean),
        prop::sample::select(vec![0i64, 1, 2, 3, 8, 64, -1, -64, 100_000, i64::MAX])
            .prop_map(Value::Integer),
        prop::sample::select(vec![
            0.0f64,
            -1.0,
            1e-4,
            0.5,
            2.0,
            1e-300,
            1e39,
            1e300,
            f64::NAN,
            f64::INFINITY
        ])
        .prop_map(Value::Float),
        prop::sample::select(vec![
            "",
            "hotel",
            "eth_ucy",
            "sdd",
            "sim",
            "tracks",
            "cpu",
            "paper",
            "sgm",
            "soft",
            "hard",
            "robot",
            "most_central",
            "fused",
            "prefix",
            "attention",
            "scaled",
            "wgpu",
            "f16",
            "mixed_f16",
            "../../etc/passwd",
            "\u{0}",
        ])
        .prop_map(|s| Value::String(s.into())),
        Just(Value::Array(vec![])),
        Just(Value::Array(vec![Value::Float(0.9), Value::Float(0.999)])),
        Just(Value::Table(Table::new())),
    ]
}

#[derive(Debug, Clone)]
enum Edit {
    /// Set the k-th key of the s-th section.
    Set(usize, usize, Value),
    /// Remove it.
    Remove(usize, usize),
    /// Add a key no section has.
    Unknown(usize),
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        6 => (any::<usize>(), any::<usize>(), value()).prop_map(|(s, k, v)| Edit::Set(s, k, v)),
        2 => (any::<usize>(), any::<usize>()).prop_map(|(s, k)| Edit::Remove(s, k)),
        1 => any::<usize>().prop_map(Edit::Unknown),
    ]
}

/// Applies an edit; returns the unknown key's name when it added one.
fn apply(doc: &mut Table, edit: &Edit) -> Option<String> {
    let sections: Vec<String> = doc.keys().cloned().collect();
    let section = |s: usize| sections[s % sections.len()].clone();
    match edit {
        Edit::Set(s, k, _) | Edit::Remove(s, k) => {
            let Some(Value::Table(t)) = doc.get_mut(&section(*s)) else {
                return None;
            };
            if t.is_empty() {
                return None;
            }
            let key = t.keys().nth(k % t.len()).unwrap().clone();
            match edit {
                Edit::Set(_, _, v) => t.insert(key, v.clone()),
                _ => t.remove(&key),
            };
            None
        }
        Edit::Unknown(s) => {
            let Some(Value::Table(t)) = doc.get_mut(&section(*s)) else {
                return None;
            };
            t.insert("bogus_key".into(), Value::Integer(1));
            Some("bogus_key".into())
        }
    }
}

/// Parses, resolves and validates as `sgm-train` does; panics are the failures.
fn check(text: &str, origin: &str) -> Result<Option<String>, TestCaseError> {
    match TrainFile::parse(text, origin) {
        Ok(file) => {
            if let Ok(model) = file.model.resolve(8, 12, 0.4) {
                let _ = model.validate();
            }
            let _ = file.to_toml();
            Ok(None)
        }
        Err(e) => {
            let msg = format!("{e:#}");
            prop_assert!(msg.contains(origin), "`{msg}` does not name {origin}");
            Ok(Some(msg))
        }
    }
}

proptest! {
    #![proptest_config(Config { rng_seed: RngSeed::Fixed(0x5eed), failure_persistence: None, ..Config::with_cases(CASES) })]

    #[test]
    fn an_edited_config_never_panics_and_names_unknown_keys(
        file in any::<prop::sample::Index>(),
        edits in prop::collection::vec(edit(), 1..5),
    ) {
        let (name, text) = file.get(shipped());
        let mut doc: Table = text.parse().unwrap();
        // The unknown key goes in last, so `known` is `doc` without it.
        let (adds, others): (Vec<&Edit>, Vec<&Edit>) =
            edits.iter().partition(|e| matches!(e, Edit::Unknown(_)));
        let mut unknown = None;
        for e in others {
            apply(&mut doc, e);
        }
        let known: Table = doc.clone();
        for e in adds {
            unknown = apply(&mut doc, e).or(unknown);
        }
        let err = check(&toml::to_string(&doc).unwrap(), name)?;
        // Where the other edits leave a valid file, the unknown key is what the error names.
        let known_ok = check(&toml::to_string(&known).unwrap(), name)?.is_none();
        if let (Some(key), true) = (unknown, known_ok) {
            let msg = err.unwrap_or_default();
            prop_assert!(msg.contains(&key), "`{msg}` does not name {key}");
        }
    }

    #[test]
    fn noise_lines_never_panic_and_syntax_errors_name_their_line(
        file in any::<prop::sample::Index>(),
        at in any::<prop::sample::Index>(),
        noise in prop_oneof![
            Just("= 3".to_string()),
            Just("[unclosed".to_string()),
            Just("lr = ".to_string()),
            Just("x = \"unterminated".to_string()),
            Just("epochs = 1 2".to_string()),
            Just("[[train]]".to_string()),
            "\\PC{1,20}",
        ],
        cut in prop::option::weighted(0.2, any::<prop::sample::Index>()),
    ) {
        let (name, text) = file.get(shipped());
        let mut lines: Vec<&str> = text.lines().collect();
        let line = at.index(lines.len() + 1);
        lines.insert(line, &noise);
        let mut damaged = lines.join("\n");
        if let Some(c) = cut {
            let mut n = c.index(damaged.len() + 1);
            while !damaged.is_char_boundary(n) {
                n -= 1;
            }
            damaged.truncate(n);
        }
        let err = check(&damaged, name)?;
        // The fixed noise lines are invalid TOML wherever they go (on a line of their own);
        // the parser names the 1-based line it is on.
        let fixed = ["= 3", "[unclosed", "lr = ", "x = \"unterminated", "epochs = 1 2"];
        if cut.is_none() && fixed.contains(&noise.as_str()) {
            let msg = err.unwrap_or_default();
            prop_assert!(msg.contains(&format!("line {}", line + 1)), "`{msg}`, noise on line {}", line + 1);
        }
    }
}
