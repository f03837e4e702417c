//! The `sgm-sim navigate` binary: its table, plot and JSON, and clear errors.

use std::process::Command;

fn sgm_sim(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_sgm-sim"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn navigate_prints_the_table_and_writes_the_plot_and_json() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("trial.png");
    let json = dir.path().join("trials.json");
    let out = sgm_sim(&[
        "navigate",
        "--trials",
        "2",
        "--seed",
        "5",
        "--markdown",
        "--plot",
        png.to_str().unwrap(),
        "--plot-trial",
        "1",
        "--json",
        json.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(stdout.contains("| SFM (current positions) |"), "{stdout}");
    assert!(stdout.contains("| SFM + constant velocity |"), "{stdout}");
    assert!(
        stdout.contains("| planner (current positions) |"),
        "{stdout}"
    );
    assert!(
        stdout.contains("| planner + constant velocity |"),
        "{stdout}"
    );
    assert!(!stdout.contains("+ SGM"), "no checkpoint, no SGM row");
    assert!(stderr.contains("no --checkpoint"), "{stderr}");
    assert!(std::fs::read(&png).unwrap().starts_with(b"\x89PNG"));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["seed"], 5);
    assert_eq!(v["summaries"].as_array().unwrap().len(), 4);
    assert_eq!(v["summaries"][3]["steering"], "planner");
    assert_eq!(v["params"]["planner"]["risk_weight"], 30.0);
    assert_eq!(
        v["trials"]["SFM (current positions)"]
            .as_array()
            .unwrap()
            .len(),
        2
    );
}

#[test]
fn steering_and_params_pick_the_rows_and_the_parameters() {
    let dir = tempfile::tempdir().unwrap();
    let params = dir.path().join("nav.toml");
    std::fs::write(&params, "[planner]\nrisk_weight = 3.0\n").unwrap();
    let json = dir.path().join("trials.json");
    let out = sgm_sim(&[
        "navigate",
        "--trials",
        "1",
        "--steering",
        "planner",
        "--params",
        params.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    assert!(!stdout.contains("SFM"), "{stdout}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["summaries"].as_array().unwrap().len(), 2);
    assert_eq!(v["params"]["planner"]["risk_weight"], 3.0);
    // A misspelt key is an error naming the file, the line and the key.
    std::fs::write(&params, "[planner]\nrisk_weight = 3.0\nreflex = 1.0\n").unwrap();
    let out = sgm_sim(&[
        "navigate",
        "--trials",
        "1",
        "--params",
        params.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("nav.toml") && err.contains("line 3") && err.contains("reflex"),
        "{err}"
    );
    let out = sgm_sim(&["navigate", "--steering", "sideways"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("sideways"));
}

#[test]
fn navigate_errors_are_clear() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope");
    let out = sgm_sim(&["navigate", "--checkpoint", missing.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no such run directory"), "{err}");
    let out = sgm_sim(&[
        "navigate",
        "--trials",
        "2",
        "--plot",
        "x.png",
        "--plot-trial",
        "2",
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--plot-trial 2"), "{err}");
}
