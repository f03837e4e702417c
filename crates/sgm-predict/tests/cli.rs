//! `sgm-predict` as a user runs it: the shipped zara1 model on the README's sample stream (a
//! real ETH/UCY excerpt, `examples/streaming/zara1_tracks.csv`), from stdin as from a file, and
//! a bad line in the middle of a stream.

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Stdio};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Runs `sgm-predict` from the repository root with `args`, `stdin` piped in.
fn predict(args: &[&str], stdin: &[u8]) -> std::process::Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_sgm-predict"))
        .current_dir(root())
        .env_remove("SGM_MODELS_DIR")
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // A run that refuses its arguments exits without reading its input: a write into its
    // closed pipe is then expected, and the exit status and stderr tell the rest.
    match child.stdin.take().unwrap().write_all(stdin) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => {}
        other => other.unwrap(),
    }
    child.wait_with_output().unwrap()
}

/// Runs `sgm-predict`, asserts that it succeeded, and returns its stdout and stderr.
fn succeeds(args: &[&str], stdin: &[u8]) -> (String, String) {
    let out = predict(args, stdin);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{args:?}: {stderr}");
    (String::from_utf8(out.stdout).unwrap(), stderr)
}

/// Runs `sgm-predict`, asserts that it failed, and returns its stderr.
fn fails(args: &[&str], stdin: &[u8]) -> String {
    let out = predict(args, stdin);
    assert!(!out.status.success(), "{args:?} succeeded");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn the_sample_stream_through_the_shipped_zara1_model() {
    let sample = std::fs::read(root().join("examples/streaming/zara1_tracks.csv")).unwrap();
    let (stdout, stderr) = succeeds(&["--checkpoint", "models/zara1", "--top", "3"], &sample);
    assert!(
        stderr.contains("39 frames from 320 rows (0 rows skipped, 0 frames refused)")
            && stderr.contains("p99"),
        "{stderr}"
    );
    let frames: Vec<serde_json::Value> = stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(frames.len(), 39);
    let last = &frames[38];
    assert_eq!(last["time"].as_f64().unwrap(), 15.2);
    let people = last["people"].as_array().unwrap();
    assert!(!people.is_empty());
    for person in people {
        let modes = person["modes"].as_array().unwrap();
        assert_eq!(modes.len(), 3, "--top 3");
        assert_eq!(person["times"].as_array().unwrap().len(), 12, "T' = 12");
        let p: Vec<f64> = modes
            .iter()
            .map(|m| m["probability"].as_f64().unwrap())
            .collect();
        assert!(p.windows(2).all(|w| w[0] >= w[1]), "most probable first");
    }
    // Every frame is what sgm_model::Predictor gives the same rows, in the caller's frame: the
    // CLI rounds paths to 1e-4 and probabilities and times to 1e-6.
    let reference = reference_forecasts(&sample);
    assert_eq!(reference.len(), frames.len());
    for (frame, (time, want)) in frames.iter().zip(&reference) {
        assert!((frame["time"].as_f64().unwrap() - time).abs() < 1e-6);
        let people = frame["people"].as_array().unwrap();
        let ids: Vec<i64> = people.iter().map(|p| p["id"].as_i64().unwrap()).collect();
        let want_ids: Vec<i64> = want.iter().map(|f| f.id).collect();
        assert_eq!(ids, want_ids, "at {time}");
        for (person, f) in people.iter().zip(want) {
            for (t, w) in person["times"].as_array().unwrap().iter().zip(&f.times) {
                assert!((t.as_f64().unwrap() - w).abs() <= 5e-7, "{t} vs {w}");
            }
            for (mode, w) in person["modes"].as_array().unwrap().iter().zip(&f.modes) {
                let p = mode["probability"].as_f64().unwrap();
                assert!((p - f64::from(w.probability)).abs() <= 5e-7, "{p} vs {w:?}");
                for (q, r) in mode["path"].as_array().unwrap().iter().zip(&w.path) {
                    for d in 0..2 {
                        let v = q[d].as_f64().unwrap();
                        assert!(
                            (v - r[d]).abs() <= 5e-5 + 1e-9,
                            "{id} at {time}: {v} vs {r:?}",
                            id = f.id
                        );
                    }
                }
            }
        }
    }
    // The same from a file, as CSV.
    let file = root().join("examples/streaming/zara1_tracks.csv");
    let (csv, _) = succeeds(
        &[
            "--checkpoint",
            "models/zara1",
            "--input",
            file.to_str().unwrap(),
            "--format",
            "csv",
            "--top",
            "1",
        ],
        b"",
    );
    assert!(csv.starts_with("time,id,mode,probability,step,t,x,y\n"));
}

/// The JSON frames `sgm-predict --checkpoint models/zara1 EXTRA` writes for the sample stream.
fn sample_frames(extra: &[&str]) -> Vec<serde_json::Value> {
    let sample = std::fs::read(root().join("examples/streaming/zara1_tracks.csv")).unwrap();
    let args = [&["--checkpoint", "models/zara1"], extra].concat();
    let (stdout, _) = succeeds(&args, &sample);
    stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// One JSON mode's path.
fn path(mode: &serde_json::Value) -> Vec<[f32; 2]> {
    mode["path"]
        .as_array()
        .unwrap()
        .iter()
        .map(|q| [q[0].as_f64().unwrap() as f32, q[1].as_f64().unwrap() as f32])
        .collect()
}

/// One JSON person's probabilities, in order.
fn probs(person: &serde_json::Value) -> Vec<f32> {
    person["modes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["probability"].as_f64().unwrap() as f32)
        .collect()
}

/// One person's K paths.
type Paths = Vec<Vec<[f32; 2]>>;

/// Asserts that `b` is `a` with each person's paths reordered and the probabilities in place;
/// returns (person's paths in `a`, in `b`) of each person of each frame.
fn reordered(a: &[serde_json::Value], b: &[serde_json::Value]) -> Vec<(Paths, Paths)> {
    assert_eq!(a.len(), b.len());
    let paths = |p: &serde_json::Value| -> Paths {
        p["modes"].as_array().unwrap().iter().map(path).collect()
    };
    let mut people = Vec::new();
    for (fa, fb) in a.iter().zip(b) {
        for (p, q) in fa["people"]
            .as_array()
            .unwrap()
            .iter()
            .zip(fb["people"].as_array().unwrap())
        {
            assert_eq!(probs(p), probs(q), "the probabilities stay in place");
            let (pp, qp) = (paths(p), paths(q));
            let sorted = |v: &[Vec<[f32; 2]>]| {
                let mut v: Vec<String> = v.iter().map(|m| format!("{m:?}")).collect();
                v.sort();
                v
            };
            assert_eq!(sorted(&pp), sorted(&qp), "the same paths, reordered");
            people.push((pp, qp));
        }
    }
    people
}

#[test]
fn scene_modes_reorder_each_persons_paths_so_the_first_modes_do_not_collide() {
    // Pairs of people whose first modes come within 0.2 m, over the stream.
    let collisions = |frames: &[serde_json::Value]| -> usize {
        frames
            .iter()
            .map(|f| {
                let firsts: Vec<Vec<[f32; 2]>> = f["people"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|p| path(&p["modes"][0]))
                    .collect();
                (0..firsts.len())
                    .flat_map(|i| (i + 1..firsts.len()).map(move |j| (i, j)))
                    .filter(|&(i, j)| {
                        sgm_core::collision::paths_collide(&firsts[i], &firsts[j], 0.1, 2)
                    })
                    .count()
            })
            .sum()
    };
    let plain = sample_frames(&[]);
    let scene = sample_frames(&["--scene-modes"]);
    reordered(&plain, &scene);
    let (before, after) = (collisions(&plain), collisions(&scene));
    eprintln!("first-mode collisions over the stream: {before} -> {after}");
    assert!(
        before > 0,
        "the sample stream has colliding first modes to fix"
    );
    assert_eq!(after, 0);
}

#[test]
fn min_risk_puts_each_persons_medoid_first() {
    let plain = sample_frames(&[]);
    let risk = sample_frames(&["--min-risk"]);
    let people = reordered(&plain, &risk);
    let mut moved = 0;
    for ((before, after), p) in people.iter().zip(
        plain
            .iter()
            .flat_map(|f| f["people"].as_array().unwrap().clone()),
    ) {
        // The first path is the medoid of the model's paths under their probabilities.
        let medoid = sgm_core::metrics::medoid_mode(before, &probs(&p));
        assert_eq!(after[0], before[medoid]);
        moved += usize::from(medoid != 0);
    }
    eprintln!(
        "people-frames whose first path moved: {moved} of {}",
        people.len()
    );
    assert!(moved > 0, "the rule changes some first modes of the stream");
    let err = fails(&["--checkpoint", "models/zara1", "--cv-weight", "1"], b"");
    assert!(err.contains("--min-risk"), "{err}");
}

/// The forecasts `sgm_model::Predictor` makes of `models/zara1` fed a `time,id,x,y` CSV one frame
/// (one time) at a time, on the backend `--device cpu` picks: (time, forecasts) per frame.
fn reference_forecasts(csv: &[u8]) -> Vec<(f64, Vec<sgm_model::Forecast>)> {
    let device = sgm_core::device("cpu").unwrap();
    let mut predictor = sgm_model::Predictor::load(root().join("models/zara1"), &device).unwrap();
    let mut frames: Vec<(f64, Vec<sgm_model::Observation>)> = Vec::new();
    for line in std::str::from_utf8(csv).unwrap().lines().skip(1) {
        let v: Vec<f64> = line.split(',').map(|f| f.parse().unwrap()).collect();
        let obs = sgm_model::Observation {
            id: v[1] as i64,
            x: v[2],
            y: v[3],
        };
        match frames.last_mut() {
            Some((t, rows)) if *t == v[0] => rows.push(obs),
            _ => frames.push((v[0], vec![obs])),
        }
    }
    frames
        .into_iter()
        .map(|(time, rows)| {
            predictor.update(time, &rows).unwrap();
            (time, predictor.forecast().unwrap())
        })
        .collect()
}

#[test]
fn a_bad_line_is_reported_and_the_stream_goes_on_unless_strict() {
    let input = b"time,id,x,y\n0.0,1,0.0,0.0\n0.4,1,0.5,oops\n0.4,1,0.5,0.0\n0.8,1,1.0,0.0\n";
    let (stdout, stderr) = succeeds(&["--checkpoint", "models/zara1"], input);
    assert!(
        stderr.contains("line 3: field `y`: expected a number, found \"oops\"; row skipped"),
        "{stderr}"
    );
    assert_eq!(stdout.lines().count(), 3);
    let stderr = fails(&["--checkpoint", "models/zara1", "--strict"], input);
    assert!(stderr.contains("line 3: field `y`"), "{stderr}");
    assert!(fails(&["--checkpoint", "models/nowhere"], input).contains("models/nowhere"));
}

#[test]
fn the_default_model_is_the_shipped_one_for_the_inputs_scene() {
    let input = b"time,id,x,y\n0.0,1,0.0,0.0\n0.4,1,0.5,0.0\n";
    // From the file's name: the sample is zara1's.
    let sample = [
        "--input",
        "examples/streaming/zara1_tracks.csv",
        "--top",
        "1",
    ];
    let (_, stderr) = succeeds(&sample, b"");
    assert!(
        stderr.contains(
            "model models/zara1 (examples/streaming/zara1_tracks.csv names zara1's data)"
        ),
        "{stderr}"
    );
    // Named: --scene.
    let (_, stderr) = succeeds(&["--scene", "hotel"], input);
    assert!(
        stderr.contains("model models/hotel (--scene hotel)"),
        "{stderr}"
    );
    // Nothing names one (stdin): models/univ, said so.
    let (_, stderr) = succeeds(&[], input);
    assert!(
        stderr.contains("model models/univ (the default"),
        "{stderr}"
    );
    // A scene that is not shipped.
    let stderr = fails(&["--scene", "atlantis"], input);
    assert!(
        stderr.contains("--scene atlantis: not a shipped model"),
        "{stderr}"
    );
}

/// A live pipe: each frame of the sample stream is written with its end marker (a blank line
/// after CSV rows, or the whole frame as one JSON object), and its answer is read before the
/// next frame is written. An answer that does not come (a frame held back until the next one
/// starts, or output left in a buffer) fails the test at the timeout instead of hanging it.
#[test]
fn each_frame_is_answered_at_its_end_marker_before_the_next_is_written() {
    use std::io::BufRead;
    use std::sync::mpsc;
    use std::time::Duration;
    let sample =
        std::fs::read_to_string(root().join("examples/streaming/zara1_tracks.csv")).unwrap();
    let mut frames: Vec<(String, Vec<&str>)> = Vec::new();
    for line in sample.lines().skip(1) {
        let time = line.split(',').next().unwrap().to_string();
        match frames.last_mut() {
            Some((t, rows)) if *t == time => rows.push(line),
            _ => frames.push((time, vec![line])),
        }
    }
    for json in [false, true] {
        let mut child = Command::new(env!("CARGO_BIN_EXE_sgm-predict"))
            .current_dir(root())
            .args(["--checkpoint", "models/zara1", "--top", "1"])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let stdout = child.stdout.take().unwrap();
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in std::io::BufReader::new(stdout).lines() {
                if tx.send(line.unwrap()).is_err() {
                    break;
                }
            }
        });
        let mut stdin = child.stdin.take().unwrap();
        if !json {
            writeln!(stdin, "time,id,x,y").unwrap();
        }
        for (time, rows) in frames.iter().take(12) {
            if json {
                let people: Vec<String> = rows
                    .iter()
                    .map(|r| {
                        let f: Vec<&str> = r.split(',').collect();
                        format!(
                            r#"{{"id": "walker-{}", "x": {}, "y": {}}}"#,
                            f[1], f[2], f[3]
                        )
                    })
                    .collect();
                writeln!(
                    stdin,
                    r#"{{"time": {time}, "people": [{}]}}"#,
                    people.join(", ")
                )
                .unwrap();
            } else {
                for r in rows {
                    writeln!(stdin, "{r}").unwrap();
                }
                writeln!(stdin).unwrap();
            }
            stdin.flush().unwrap();
            let answer = rx
                .recv_timeout(Duration::from_secs(60))
                .unwrap_or_else(|_| {
                    panic!("no answer to the frame at {time} before the next (json {json})")
                });
            let v: serde_json::Value = serde_json::from_str(&answer).unwrap();
            assert_eq!(v["time"].as_f64().unwrap(), time.parse::<f64>().unwrap());
            if json {
                for p in v["people"].as_array().unwrap() {
                    assert!(p["id"].as_str().unwrap().starts_with("walker-"), "{p}");
                }
            }
        }
        drop(stdin);
        let out = child.wait_with_output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{stderr}");
        assert!(stderr.contains("12 frames"), "{stderr}");
    }
}

/// Errors go through the one-line `error:` path the other tools use.
#[test]
fn errors_are_one_line() {
    let e = fails(
        &["--checkpoint", "models/zara1", "--strict"],
        b"time,id,x,y\n0.0,99999999999999999999,1.0,2.0\n",
    );
    assert_eq!(
        e.lines().filter(|l| l.starts_with("error:")).count(),
        1,
        "{e}"
    );
    assert!(!e.contains("Caused by"), "{e}");
    assert!(
        e.contains(
            "line 2: field `id`: the integer id 99999999999999999999 does not fit in 64 bits"
        ),
        "{e}"
    );
}

#[test]
fn a_model_without_a_manifest_is_used_with_a_warning_and_one_that_lists_too_little_is_refused() {
    // A copy of models/zara1 whose SHA256SUMS is removed (what other Burn code writes) or cut to
    // its first line (the weights' digest lost).
    let dir = tempfile::tempdir().unwrap();
    for file in ["model_config.json", "model.bpk", "SHA256SUMS"] {
        std::fs::copy(
            root().join("models/zara1").join(file),
            dir.path().join(file),
        )
        .unwrap();
    }
    let model = dir.path().to_str().unwrap();
    let sample = std::fs::read(root().join("examples/streaming/zara1_tracks.csv")).unwrap();
    let manifest = dir.path().join("SHA256SUMS");
    let full = std::fs::read_to_string(&manifest).unwrap();
    let (_, stderr) = succeeds(&["--checkpoint", model], &sample);
    assert!(!stderr.contains("warning"), "{stderr}");

    let config_only: String = full.lines().take(1).map(|l| format!("{l}\n")).collect();
    assert!(config_only.ends_with("  model_config.json\n"), "{full}");
    std::fs::write(&manifest, config_only).unwrap();
    let stderr = fails(&["--checkpoint", model], &sample);
    assert!(
        stderr.contains("SHA256SUMS: lists no SHA-256 for model.bpk"),
        "{stderr}"
    );

    std::fs::remove_file(&manifest).unwrap();
    let (stdout, stderr) = succeeds(&["--checkpoint", model], &sample);
    assert!(
        stderr
            .contains("has no SHA256SUMS, so its model_config.json and model.bpk loaded unchecked"),
        "{stderr}"
    );
    assert_eq!(stdout.lines().count(), 39, "every frame still answered");
}
