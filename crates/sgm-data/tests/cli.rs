//! The `sgm-data` binary: `stats` output (table and JSON), `convert`, and its error messages.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn fixture(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(rel)
}

fn sgm_data(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sgm-data"))
        .args(args)
        .env_remove("SGM_DATA_DIR")
        .output()
        .expect("runs sgm-data")
}

/// Fails the test with the run's stderr unless it succeeded.
fn succeeded(out: &Output) {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A hotel leave-one-out tree whose every split is a copy of `ethucy/clean.txt`.
fn hotel_tree() -> tempfile::TempDir {
    let tmp = tempfile::tempdir().unwrap();
    for (split, names) in [
        (
            "train",
            vec!["biwi_eth_train.txt", "crowds_zara01_train.txt"],
        ),
        ("val", vec!["biwi_eth_val.txt"]),
        ("test", vec!["biwi_hotel.txt"]),
    ] {
        let dir = tmp.path().join("eth_ucy/hotel").join(split);
        std::fs::create_dir_all(&dir).unwrap();
        for n in names {
            std::fs::copy(fixture("ethucy/clean.txt"), dir.join(n)).unwrap();
        }
    }
    tmp
}

#[test]
fn stats_json_reports_every_split() {
    let tree = hotel_tree();
    let out = sgm_data(&[
        "stats",
        "--data-dir",
        tree.path().to_str().unwrap(),
        "--scene",
        "hotel",
        "--json",
    ]);
    succeeded(&out);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["dataset"], "eth_ucy");
    assert_eq!(v["scene"], "hotel");
    let keys: Vec<&String> = v["splits"].as_object().unwrap().keys().collect();
    assert_eq!(keys, ["train", "val", "test"], "splits in protocol order");
    assert_eq!(v["splits"]["train"]["files"], 2);
    assert_eq!(v["splits"]["train"]["windows"], 6);
    assert_eq!(v["splits"]["train"]["agents"], 14);
    assert_eq!(v["splits"]["test"]["windows"], 3);
    assert_eq!(v["splits"]["test"]["frames"], 22);
    // 3 windows of 20 frames holding 7 agent-windows: 7·20 positions of 8 bytes and more.
    let speed = v["splits"]["test"]["mean_speed"].as_f64().unwrap();
    assert!((speed - 0.5f64.hypot(0.25) / 0.4).abs() < 1e-6, "{speed}");
    let bytes = v["splits"]["test"]["window_bytes"].as_u64().unwrap();
    assert!(
        (7 * 20 * 8..7 * 20 * 8 + 3 * 1024).contains(&bytes),
        "{bytes}"
    );
}

#[test]
fn stats_table_and_data_dir_from_the_environment() {
    let tree = hotel_tree();
    // `eth_ucy`, as the configs spell the dataset, is accepted beside `eth-ucy`.
    let out = Command::new(env!("CARGO_BIN_EXE_sgm-data"))
        .args(["stats", "--dataset", "eth_ucy", "--scene", "hotel"])
        .env("SGM_DATA_DIR", tree.path())
        .output()
        .unwrap();
    succeeded(&out);
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.starts_with("eth_ucy hotel"), "{text}");
    let test_line = text
        .lines()
        .find(|l| l.trim_start().starts_with("test"))
        .unwrap();
    let cols: Vec<&str> = test_line.split_whitespace().collect();
    // Every fixture walker steps (0.5, -0.25) m per 0.4 s: 1.398 m/s.
    assert_eq!(
        cols,
        ["test", "1", "3", "7", "22", "64", "3", "0.00", "1.398"]
    );
}

#[test]
fn stats_on_sdd() {
    let out = sgm_data(&[
        "stats",
        "--dataset",
        "sdd",
        "--data-dir",
        fixture("sdd_tree").to_str().unwrap(),
        "--json",
    ]);
    succeeded(&out);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["dataset"], "sdd");
    assert_eq!(v["splits"]["train"]["agents"], 8);
    assert_eq!(v["splits"]["val"]["windows"], 1);
    assert_eq!(v["splits"]["test"]["agents"], 3);
}

#[test]
fn errors_are_one_clear_line_and_a_failure_status() {
    let tree = hotel_tree();
    let dir = tree.path().to_str().unwrap();
    let out = sgm_data(&["stats", "--data-dir", dir, "--scene", "venice"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("unknown eth_ucy scene `venice`; known scenes: eth, hotel"),
        "{err}"
    );

    let out = sgm_data(&["stats", "--data-dir", dir, "--scene", "eth"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("loading eth_ucy eth/train"), "{err}");
    assert!(err.contains("eth_ucy/eth/train"), "{err}");
    assert!(!err.contains("panicked"), "{err}");

    let bad = tree.path().join("eth_ucy/hotel/test/biwi_hotel.txt");
    std::fs::copy(fixture("ethucy/err_nan.txt"), &bad).unwrap();
    let out = sgm_data(&["stats", "--data-dir", dir, "--scene", "hotel"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("biwi_hotel.txt:4: x: non-finite coordinate `nan`"),
        "{err}"
    );
}

#[test]
fn convert_writes_one_file_per_scene() {
    let tmp = tempfile::tempdir().unwrap();
    let out = sgm_data(&[
        "convert",
        "--input",
        fixture("tracks/two_scenes.csv").to_str().unwrap(),
        "--out",
        tmp.path().to_str().unwrap(),
        "--every",
        "2",
    ]);
    succeeded(&out);
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("cam_a: 12 rows"), "{text}");
    assert!(text.contains("15 rows were off the --every grid"), "{text}");
    let first = std::fs::read_to_string(tmp.path().join("cam_b.txt")).unwrap();
    assert_eq!(first.lines().next(), Some("0\t1\t101\t201"));
}

#[test]
fn a_split_beyond_the_window_memory_limit_is_refused_naming_the_file_and_the_limit() {
    let tree = hotel_tree();
    let dir = tree.path().to_str().unwrap();
    let run = |limit: &str| {
        Command::new(env!("CARGO_BIN_EXE_sgm-data"))
            .args(["stats", "--data-dir", dir, "--scene", "hotel", "--json"])
            .env_remove("SGM_DATA_DIR")
            .env("SGM_MAX_WINDOW_MEMORY", limit)
            .output()
            .unwrap()
    };
    // The train split's 6 windows (14 agent-windows of 20 steps) take a few KiB.
    let out = run("1MiB");
    succeeded(&out);

    let out = run("2KiB");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    for want in [
        "loading eth_ucy hotel/train",
        "biwi_eth_train.txt: its windows would need about ",
        "the window memory limit is 2.0 KiB (set by SGM_MAX_WINDOW_MEMORY)",
    ] {
        assert!(err.contains(want), "missing `{want}` in: {err}");
    }
    assert!(!err.contains("panicked"), "{err}");

    let out = run("plenty");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("invalid setting `SGM_MAX_WINDOW_MEMORY`: `plenty` is not a byte size"),
        "{err}"
    );
}
