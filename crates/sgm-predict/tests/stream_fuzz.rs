//! Hostile streams: the CSV and JSON-lines parsers, with their end-of-frame markers, fed
//! random mixes of good rows, bad rows, blank lines and whole-frame objects, seeded and bounded
//! (`CASES` cases per property, a fixed RNG seed, no failure files).
//!
//! The properties: nothing panics; every bad line is reported by its number and counted; a
//! frame the predictor refuses (time going back, a NaN, an id twice, a jump) leaves it as it
//! was, so the forecasts of the rest of the stream are those of the stream without it.

mod common;

use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};
use sgm_predict::{OutputFormat, StreamOptions};

/// Cases per property.
const CASES: u32 = 64;

/// `(stats, stdout, stderr)` of `input`, JSON out.
fn go(input: &str, strict: bool) -> (anyhow::Result<sgm_predict::StreamStats>, String, String) {
    let opts = StreamOptions {
        format: OutputFormat::Json,
        strict,
        ..StreamOptions::default()
    };
    common::go(input, &opts)
}

/// Frame `k` of three walkers (ids 1, "b", 3), one row each, in CSV or as JSON.
fn rows(k: usize, json: bool) -> Vec<String> {
    let t = k as f64 * 0.4;
    [("1", "1"), ("b", "\"b\""), ("3", "3")]
        .iter()
        .enumerate()
        .map(|(i, (csv_id, json_id))| {
            let (x, y) = (0.5 * k as f64 + i as f64, i as f64 * 2.0);
            if json {
                format!(r#"{{"time": {t}, "id": {json_id}, "x": {x}, "y": {y}}}"#)
            } else {
                format!("{t},{csv_id},{x},{y}")
            }
        })
        .collect()
}

/// Lines that are bad as rows, in CSV or JSON lines.
fn bad_lines(json: bool) -> Vec<String> {
    let csv = [
        "nonsense",
        "0.1,7",
        "0.1,7,abc,2.0",
        "0.1,99999999999999999999,1.0,1.0",
        "0.1,,1.0,1.0",
        "zz,7,1.0,1.0",
    ];
    let json_lines = [
        "{\"time\": 0.1}",
        "{not json",
        "{\"time\": 0.1, \"id\": 1.5, \"x\": 0, \"y\": 0}",
        "{\"time\": 0.1, \"id\": [1], \"x\": 0, \"y\": 0}",
        "{\"time\": 0.1, \"id\": 7, \"x\": \"far\", \"y\": 0}",
        "{\"time\": 0.1, \"people\": [{\"id\": 1}]}",
        "{\"time\": 0.1, \"people\": 3}",
    ];
    if json {
        json_lines.map(String::from).to_vec()
    } else {
        csv.map(String::from).to_vec()
    }
}

proptest! {
    #![proptest_config(Config { rng_seed: RngSeed::Fixed(0x57_4ea7), failure_persistence: None, ..Config::with_cases(CASES) })]

    #[test]
    fn hostile_lines_never_panic_and_every_bad_line_is_reported(
        json in any::<bool>(),
        frames in 2usize..7,
        inserts in prop::collection::vec((any::<prop::sample::Index>(), 0u8..4), 0..8),
        bad in prop::collection::vec(any::<u64>(), 8),
        noise in "\\PC{0,30}",
    ) {
        let mut lines: Vec<String> = Vec::new();
        if !json {
            lines.push("time,id,x,y".into());
        }
        for k in 0..frames {
            lines.extend(rows(k, json));
        }
        // Insert blank lines, bad lines and noise at random places (after the header).
        let mut bad_at = Vec::new();
        let bad_options = bad_lines(json);
        for (n, (at, kind)) in inserts.iter().enumerate() {
            let start = 1; // the first line (header, or the first JSON row) tells the format
            let i = start + at.index(lines.len() + 1 - start);
            for b in bad_at.iter_mut().filter(|b| **b >= i) {
                *b += 1;
            }
            let line = match kind {
                0 => String::new(),
                1 | 2 => {
                    bad_at.push(i);
                    bad_options[(bad[n] % bad_options.len() as u64) as usize].clone()
                }
                _ => noise.replace(['\n', '\r'], " "),
            };
            lines.insert(i, line);
        }
        let input = lines.join("\n") + "\n";
        let (r, _, err) = go(&input, false);
        let stats = r.expect("a non-strict stream goes on");
        for b in &bad_at {
            let line_no = b + 1;
            let marker = format!("line {line_no}:");
            prop_assert!(err.contains(&marker), "line {} ({:?}) not reported in {err}", line_no, lines[*b]);
        }
        prop_assert!(stats.bad_rows >= bad_at.len());
        prop_assert_eq!(err.lines().count(), stats.bad_rows + stats.refused_frames);
        // Strict: an error or a clean run, never a panic.
        let _ = go(&input, true);
    }

    #[test]
    fn a_refused_frame_leaves_the_stream_as_it_was(
        json in any::<bool>(),
        frames in 3usize..7,
        at in any::<prop::sample::Index>(),
        kind in 0u8..4,
    ) {
        let clean: Vec<Vec<String>> = (0..frames).map(|k| rows(k, json)).collect();
        let k = 1 + at.index(frames - 1); // the refused frame comes after frame k - 1
        let t = (k as f64 - 0.5) * 0.4;
        let refused: Vec<String> = match (kind, json) {
            (0, false) => vec!["0.0,1,0.0,0.0".into()],  // back in time
            (0, true) => vec![r#"{"time": 0.0, "id": 1, "x": 0.0, "y": 0.0}"#.into()],
            (1, false) => vec![format!("{t},1,NaN,0.0")],
            (1, true) => vec![format!(r#"{{"time": {t}, "people": [{{"id": 1, "x": 1e999, "y": 0.0}}]}}"#)],
            (2, false) => vec![format!("{t},b,1.0,0.0"), format!("{t},b,1.1,0.0")],  // an id twice
            (2, true) => vec![format!(r#"{{"time": {t}, "people": [{{"id": "b", "x": 1.0, "y": 2.0}}, {{"id": "b", "x": 1.1, "y": 2.0}}]}}"#)],
            (_, false) => vec![format!("{t},3,500.0,4.0")],  // a jump
            (_, true) => vec![format!(r#"{{"time": {t}, "id": 3, "x": 500.0, "y": 4.0}}"#)],
        };
        let join = |frames: &[Vec<String>]| {
            let header = if json { "" } else { "time,id,x,y\n" };
            header.to_string() + &frames.iter().map(|f| f.join("\n") + "\n\n").collect::<String>()
        };
        let mut with = clean.clone();
        with.insert(k, refused);
        let (r, want, _) = go(&join(&clean), false);
        r.unwrap();
        let (r, got, err) = go(&join(&with), false);
        let stats = r.unwrap();
        // The NaN written as 1e999 in JSON does not parse as a number: a bad row, not a
        // refused frame; either way nothing reaches the predictor.
        prop_assert_eq!(stats.refused_frames + stats.bad_rows, 1, "{}", err);
        prop_assert_eq!(got, want);
    }
}
