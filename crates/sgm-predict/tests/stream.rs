//! The stream through a tiny untrained predictor: CSV and JSON lines in, one record per
//! frame out, bad rows and refused frames reported by line, ids echoed as written.

mod common;

use common::go;
use serde_json::json;
use sgm_predict::{OutputFormat, StreamOptions};

fn opts(format: OutputFormat) -> StreamOptions {
    StreamOptions {
        format,
        ..StreamOptions::default()
    }
}

/// Pixel tracks with a scale give the metre tracks' forecasts, in pixels.
#[test]
fn a_scale_maps_input_units_to_the_models_and_back() {
    let metres = "time,id,x,y\n0.0,1,0.0,0.0\n0.0,2,5.0,1.0\n0.4,1,0.5,0.0\n0.4,2,4.5,1.0\n";
    let pixels = "time,id,x,y\n0.0,1,0.0,0.0\n0.0,2,250.0,50.0\n0.4,1,25.0,0.0\n0.4,2,225.0,50.0\n";
    let (_, m, _) = go(metres, &opts(OutputFormat::Json));
    let scaled = StreamOptions {
        scale: 0.02,
        ..opts(OutputFormat::Json)
    };
    let (r, px, err) = go(pixels, &scaled);
    r.unwrap();
    assert!(err.is_empty(), "{err}");
    let last =
        |s: &str| -> serde_json::Value { serde_json::from_str(s.lines().last().unwrap()).unwrap() };
    let (m, px) = (last(&m), last(&px));
    let path = |v: &serde_json::Value| -> Vec<f64> {
        v["people"][1]["modes"][0]["path"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|p| [p[0].as_f64().unwrap(), p[1].as_f64().unwrap()])
            .collect()
    };
    let (a, b) = (path(&m), path(&px));
    assert!(!a.is_empty());
    for (a, b) in a.iter().zip(&b) {
        assert!((a * 50.0 - b).abs() < 1e-2, "{a} m against {b} px");
    }
    assert!(
        a.iter().any(|v| v.abs() > 1.0),
        "the forecast is not at the origin"
    );
    // A scale that is no scale.
    for bad in [0.0, -1.0, f64::NAN] {
        let o = StreamOptions {
            scale: bad,
            ..opts(OutputFormat::Json)
        };
        assert!(go(metres, &o).0.is_err());
    }
}

/// Two walkers over three frames: a JSON line per frame, people once seen twice, K modes
/// or `top` of them, times after the frame's.
#[test]
fn csv_rows_become_one_json_line_per_frame() {
    let input =
        "time,id,x,y\n0.0,1,0.0,0.0\n0.0,2,5.0,0.0\n0.4,1,0.5,0.0\n0.4,2,4.5,0.0\n0.8,1,1.0,0.0\n";
    let (r, out, err) = go(input, &opts(OutputFormat::Json));
    let stats = r.unwrap();
    assert_eq!((stats.rows, stats.frames, stats.bad_rows), (5, 3, 0));
    assert!(err.is_empty(), "{err}");
    let lines: Vec<serde_json::Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 3);
    assert_eq!(lines[0]["people"].as_array().unwrap().len(), 0, "seen once");
    let people = lines[2]["people"].as_array().unwrap();
    assert_eq!(people.len(), 2, "id 2 unseen at 0.8 but tracked");
    assert_eq!(people[0]["modes"].as_array().unwrap().len(), 3);
    assert_eq!(
        people[0]["times"][0].as_f64().unwrap(),
        1.2,
        "rounded to the µs"
    );
    let mut top = opts(OutputFormat::Json);
    top.top = Some(1);
    let (_, out, _) = go(input, &top);
    let last: serde_json::Value = serde_json::from_str(out.lines().last().unwrap()).unwrap();
    assert_eq!(last["people"][0]["modes"].as_array().unwrap().len(), 1);
    let p = last["people"][0]["modes"][0]["probability"]
        .as_f64()
        .unwrap();
    let all: serde_json::Value = serde_json::from_str(
        go(input, &opts(OutputFormat::Json))
            .1
            .lines()
            .last()
            .unwrap(),
    )
    .unwrap();
    let max = all["people"][0]["modes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["probability"].as_f64().unwrap())
        .fold(0.0, f64::max);
    assert_eq!(p, max, "top 1 is the most probable");
    assert!(stats.percentile(50.0).unwrap() > 0.0);
    assert!(stats.summary().contains("3 frames from 5 rows"));
}

#[test]
fn frame_columns_json_lines_and_csv_output() {
    let input = "frame,agent,x,y\n0,1,0.0,0.0\n4,1,0.5,0.0\n";
    let mut o = opts(OutputFormat::Csv);
    assert!(go(input, &o).0.unwrap_err().to_string().contains("--fps"));
    o.fps = Some(10.0);
    let (r, out, _) = go(input, &o);
    assert_eq!(r.unwrap().frames, 2);
    let rows: Vec<&str> = out.lines().collect();
    assert_eq!(rows[0], "time,id,mode,probability,step,t,x,y");
    assert_eq!(rows.len(), 1 + 3 * 2, "K 3 × T' 2 for the one person");
    assert!(rows[1].starts_with("0.4,1,0,"), "{}", rows[1]);
    let json = "{\"time\": 0.0, \"id\": 3, \"x\": 1.0, \"y\": 2.0}\n{\"time\": 0.4, \"id\": 3, \"x\": 1.2, \"y\": 2.0}\n";
    let (r, out, _) = go(json, &opts(OutputFormat::Json));
    assert_eq!(r.unwrap().frames, 2);
    assert!(out.lines().last().unwrap().contains("\"id\":3"));
}

/// A bad row is reported with its line and skipped; a refused frame with its first line;
/// the stream goes on; `strict` stops at the first.
#[test]
fn bad_rows_and_refused_frames_are_reported_by_line() {
    let input = "time,id,x,y\n0.0,1,0.0,0.0\n0.4,1,abc,0.0\n0.4,1,0.5,0.0\n0.2,1,0.7,0.0\n0.8,1,1.0,0.0\n0.8,2,nan,0.0\n1.2,1,1.5,0.0\n";
    let (r, out, err) = go(input, &opts(OutputFormat::Json));
    let stats = r.unwrap();
    assert!(
        err.contains("line 3: field `x`: expected a number, found \"abc\"; row skipped"),
        "{err}"
    );
    assert!(
        err.contains("line 5: frame at time 0.2 s is not after"),
        "{err}"
    );
    assert!(
        err.contains("line 6: id 2 at time 0.8 s: position (NaN, 0)"),
        "{err}"
    );
    assert_eq!(
        (stats.bad_rows, stats.refused_frames, stats.frames),
        (1, 2, 3)
    );
    assert_eq!(out.lines().count(), 3);
    let mut strict = opts(OutputFormat::Json);
    strict.strict = true;
    let e = go(input, &strict).0.unwrap_err().to_string();
    assert!(e.starts_with("line 3: field `x`"), "{e}");
    let e = go("time,id,y\n", &strict).0.unwrap_err().to_string();
    assert!(e.contains("no `x` column"), "{e}");
}

/// The ids of the last frame's people.
fn last_ids(out: &str) -> Vec<serde_json::Value> {
    let last: serde_json::Value = serde_json::from_str(out.lines().last().unwrap()).unwrap();
    let people = last["people"].as_array().unwrap();
    people.iter().map(|p| p["id"].clone()).collect()
}

/// String ids (CSV text, JSON strings) come back as they were written, integer ids as
/// integers; an integer that does not fit is an error naming its line; the predictor's
/// errors name the stream's id.
#[test]
fn ids_are_echoed_as_written_and_an_oversized_integer_names_its_line() {
    let input = "time,id,x,y\n0.0,walker-a,0.0,0.0\n0.0,42,5.0,0.0\n0.0,3f2b-11ee,2.0,2.0\n\
                 0.4,walker-a,0.5,0.0\n0.4,42,4.5,0.0\n0.4,3f2b-11ee,2.0,2.4\n\
                 0.8,99999999999999999999,1.0,0.0\n0.8,walker-a,1.0,0.0\n0.8,walker-a,1.1,0.0\n";
    let (r, out, err) = go(input, &opts(OutputFormat::Json));
    let stats = r.unwrap();
    assert_eq!(
        (stats.frames, stats.bad_rows, stats.refused_frames),
        (2, 1, 1)
    );
    assert!(
        err.contains(
            "line 8: field `id`: the integer id 99999999999999999999 does not fit in 64 bits"
        ),
        "{err}"
    );
    assert!(
        err.contains("line 9: id walker-a appears more than once"),
        "{err}"
    );
    let ids = last_ids(&out);
    assert!(
        ids.contains(&json!("walker-a")) && ids.contains(&json!(42)),
        "{ids:?}"
    );
    assert!(ids.contains(&json!("3f2b-11ee")), "{ids:?}");
    // JSON: a string stays a string even when it looks like a number.
    let json = "{\"time\": 0.0, \"id\": \"42\", \"x\": 1.0, \"y\": 2.0}\n{\"time\": 0.0, \"id\": 42, \"x\": 4.0, \"y\": 2.0}\n\
                {\"time\": 0.4, \"id\": \"42\", \"x\": 1.2, \"y\": 2.0}\n{\"time\": 0.4, \"id\": 42, \"x\": 4.2, \"y\": 2.0}\n\
                {\"time\": 0.8, \"id\": 1.5, \"x\": 1.2, \"y\": 2.0}\n";
    let (r, out, err) = go(json, &opts(OutputFormat::Json));
    assert_eq!(r.unwrap().bad_rows, 1);
    assert!(
        err.contains("line 5: field `id`: the id 1.5 is not an integer"),
        "{err}"
    );
    let ids = last_ids(&out);
    assert_eq!(ids.len(), 2, "\"42\" and 42 are two people");
    assert!(ids.contains(&json!("42")) && ids.contains(&json!(42)));
    // CSV output quotes a text id that holds a comma.
    let (_, out, _) = go(
        "time,id,x,y\n0.0,\"a,b\",0.0,0.0\n0.4,\"a,b\",0.5,0.0\n",
        &opts(OutputFormat::Csv),
    );
    assert!(
        out.lines().nth(1).unwrap().starts_with("0.4,\"a,b\",0,"),
        "{out}"
    );
}

/// Integer ids keep their value unless a text id holds it; no two ids share one.
/// A whole frame as one JSON object is answered at once, and a blank line ends a frame of
/// rows; an empty frame moves the clock.
#[test]
fn frame_objects_and_blank_lines_end_frames() {
    let json = "{\"time\": 0.0, \"people\": [{\"id\": \"a\", \"x\": 0.0, \"y\": 0.0}, {\"id\": 2, \"x\": 5.0, \"y\": 0.0}]}\n\
                {\"time\": 0.4, \"people\": [{\"id\": \"a\", \"x\": 0.5, \"y\": 0.0}, {\"id\": 2, \"x\": 4.5, \"y\": 0.0}]}\n\
                {\"time\": 0.8, \"people\": []}\n\
                {\"time\": 1.2, \"people\": [{\"id\": \"a\", \"x\": 1.5}]}\n\
                {\"time\": 1.2, \"people\": [{\"id\": \"a\", \"x\": 1.5, \"y\": 0.0, \"z\": 1}]}\n";
    let (r, out, err) = go(json, &opts(OutputFormat::Json));
    let stats = r.unwrap();
    assert_eq!((stats.frames, stats.rows, stats.bad_rows), (3, 4, 2));
    assert!(
        err.contains("line 4: people[0]: field `y` is missing"),
        "{err}"
    );
    assert!(err.contains("line 5: people[0]: unknown key `z`"), "{err}");
    let lines: Vec<serde_json::Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines[1]["people"][0]["id"], json!("a"));
    assert_eq!(lines[2]["time"], json!(0.8));
    let csv = "time,id,x,y\n0.0,1,0.0,0.0\n\n\n0.4,1,0.5,0.0\n\n";
    let (r, out, _) = go(csv, &opts(OutputFormat::Json));
    assert_eq!(r.unwrap().frames, 2);
    assert_eq!(out.lines().count(), 2);
}
