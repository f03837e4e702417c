//! Fuzzed loaders: every file parser of the data crate on arbitrary text, arbitrary
//! bytes and well-formed files with noise appended, seeded and bounded (`CASES` cases per
//! property, a fixed RNG seed, no failure files written).
//!
//! The properties:
//! - nothing panics (proptest fails a case that does);
//! - a load either succeeds with rows whose coordinates are finite in f32 and whose line
//!   numbers lie in the file, or fails with an error that names the file and, for a parse
//!   error, a line of the file;
//! - a well-formed file with an invalid line appended fails at exactly that line, naming the
//!   field that is wrong.

use std::path::Path;

use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};
use sgm_data::ethucy::read_file;
use sgm_data::sim::read_agents;
use sgm_data::tracks::read_tracks;
use sgm_data::{DataError, Homography, SddConfig, Split};

/// Cases per property.
const CASES: u32 = 256;

/// Tokens a tracker, a spreadsheet or a damaged file might hold in a field.
fn token() -> impl Strategy<Value = String> {
    prop_oneof![
        4 => (-2000i64..2000).prop_map(|v| v.to_string()),
        4 => (-1.0e4f64..1.0e4).prop_map(|v| format!("{v}")),
        1 => (-1.0e4f64..1.0e4).prop_map(|v| format!("{v:e}")),
        3 => prop::sample::select(vec![
            "nan", "NaN", "inf", "-inf", "1e39", "-1e39", "1e308", "9e15", "1.5", "0x1f", "1,5",
            "−1", "١", "", "\"", "\"\"", ",", ";", "\u{0}", "\u{feff}", "\u{85}", "e", ".", "-",
            "+1", "1.", ".5", "00007", "9223372036854775808", "robot", "pedestrian",
        ])
        .prop_map(String::from),
        2 => "\\PC{0,6}",
    ]
}

/// A line of tokens joined by a separator of the formats (whitespace or comma).
fn line() -> impl Strategy<Value = String> {
    (
        prop::collection::vec(token(), 0..7),
        prop::sample::select(vec![" ", "\t", "  ", ",", ", "]),
        prop::bool::weighted(0.1),
    )
        .prop_map(|(t, sep, cr)| t.join(sep) + if cr { "\r" } else { "" })
}

/// A text of such lines.
fn text() -> impl Strategy<Value = String> {
    prop::collection::vec(line(), 0..24).prop_map(|l| l.join("\n"))
}

/// Any bytes, sometimes a valid file's bytes with a few flipped.
fn bytes() -> impl Strategy<Value = Vec<u8>> {
    prop_oneof![
        prop::collection::vec(any::<u8>(), 0..600),
        (
            prop::collection::vec(any::<u8>(), 1..8),
            prop::collection::vec(any::<usize>(), 1..8)
        )
            .prop_map(|(new, at)| {
                let mut b = b"0\t1\t1.5\t2.5\n10\t1\t1.9\t2.5\n20\t1\t2.3\t2.5\n".to_vec();
                for (v, i) in new.iter().zip(at) {
                    let n = b.len();
                    b[i % n] = *v;
                }
                b
            }),
    ]
}

/// Number of lines an editor shows for `text` (at least 1).
fn lines_in(text: &[u8]) -> usize {
    (text.iter().filter(|&&b| b == b'\n').count() + 1).max(1)
}

/// The 1-based line a parse error points at, if it points at one.
fn error_line(e: &DataError) -> Option<usize> {
    match e {
        DataError::Parse { line, .. }
        | DataError::NonFinite { line, .. }
        | DataError::Duplicate { line, .. } => Some(*line),
        _ => None,
    }
}

/// The error of a file whose one bad row, at 1-based `line`, has a bad `field`: it names
/// `file:line: field:`.
fn names_the_row(e: &DataError, file: &str, line: usize, field: &str) -> Result<(), TestCaseError> {
    prop_assert_eq!(error_line(e), Some(line), "{}", e);
    let shown = format!("{file}:{line}: {field}:");
    prop_assert!(e.to_string().contains(&shown), "`{}` is not `{}`", e, shown);
    Ok(())
}

/// An error from reading `path` (of `lines` lines) names it, and a line inside it.
fn check_error(e: &DataError, path: &Path, lines: usize) -> Result<(), TestCaseError> {
    let msg = e.to_string();
    let name = path.file_name().unwrap().to_string_lossy();
    prop_assert!(msg.contains(name.as_ref()), "`{msg}` does not name {name}");
    if let Some(l) = error_line(e) {
        prop_assert!(
            (1..=lines).contains(&l),
            "line {l} of a {lines}-line file: {msg}"
        );
        prop_assert!(
            msg.contains(&format!(":{l}:")),
            "`{msg}` does not show line {l}"
        );
    }
    Ok(())
}

/// An invalid line for a 4-field format with `names`, and the field it is wrong in.
fn invalid_line(
    names: [&'static str; 4],
    sep: &'static str,
) -> impl Strategy<Value = (String, String)> {
    let good = ["12", "3", "1.25", "-4.5"];
    let wrong_count = prop::collection::vec(Just("7".to_string()), 1..8)
        .prop_filter("not four fields", |f| f.len() != 4)
        .prop_map(move |f| (f.join(sep), "line".to_string()));
    let bad_id = (
        0..2usize,
        prop::sample::select(vec!["1.5", "x", "nan", "1e20", "--1"]),
    )
        .prop_map(move |(i, bad)| {
            let mut f = good.map(String::from);
            f[i] = bad.into();
            (f.join(sep), names[i].to_string())
        });
    let bad_coord = (
        2..4usize,
        prop::sample::select(vec!["nan", "inf", "-inf", "1e39", "abc", "1;5"]),
    )
        .prop_map(move |(i, bad)| {
            let mut f = good.map(String::from);
            f[i] = bad.into();
            (f.join(sep), names[i].to_string())
        });
    prop_oneof![wrong_count, bad_id, bad_coord]
}

/// `n` well-formed rows `frame ped x y` (distinct frames, so no duplicates).
fn good_rows(n: usize, sep: &str) -> Vec<String> {
    (0..n)
        .map(|i| {
            format!(
                "{}{sep}{}{sep}{:.2}{sep}{:.2}",
                i * 10,
                i % 3,
                i as f32 * 0.4,
                1.5
            )
        })
        .collect()
}

proptest! {
    #![proptest_config(Config { rng_seed: RngSeed::Fixed(0x5eed), failure_persistence: None, ..Config::with_cases(CASES) })]

    #[test]
    fn eth_ucy_text_never_panics_and_errors_name_file_and_line(t in text()) {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("biwi_hotel.txt");
        std::fs::write(&p, &t).unwrap();
        match read_file(&p, Some(2)) {
            Ok(rows) => {
                let lines = lines_in(t.as_bytes());
                for r in &rows {
                    prop_assert!(r.pos.iter().all(|c| c.is_finite()), "{:?}", r.pos);
                    prop_assert!((1..=lines).contains(&r.line));
                }
            }
            Err(e) => check_error(&e, &p, lines_in(t.as_bytes()))?,
        }
    }

    #[test]
    fn eth_ucy_bytes_never_panic(b in bytes()) {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("crowds_zara01.txt");
        std::fs::write(&p, &b).unwrap();
        match read_file(&p, None) {
            Ok(rows) => prop_assert!(rows.iter().all(|r| r.pos.iter().all(|c| c.is_finite()))),
            Err(e) => check_error(&e, &p, lines_in(&b))?,
        }
    }

    #[test]
    fn eth_ucy_noise_after_good_rows_fails_at_its_line(
        n in 0usize..40,
        sep in prop::sample::select(vec![" ", "\t"]),
        (bad, field) in invalid_line(["frame", "ped", "x", "y"], " "),
        tail in text(),
    ) {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("students003.txt");
        let mut lines = good_rows(n, sep);
        lines.push(bad);
        std::fs::write(&p, lines.join("\n") + "\n" + &tail).unwrap();
        let e = read_file(&p, None).unwrap_err();
        names_the_row(&e, "students003.txt", n + 1, &field)?;
    }

    #[test]
    fn sdd_csv_never_panics_and_errors_name_file_and_line(body in text(), b in bytes()) {
        for raw in [body.into_bytes(), b] {
            let dir = tempfile::tempdir().unwrap();
            let sdd = dir.path().join("sdd");
            std::fs::create_dir_all(&sdd).unwrap();
            let p = sdd.join("train.csv");
            let mut file = b"frame,track_id,x,y,scene\n".to_vec();
            file.extend_from_slice(&raw);
            std::fs::write(&p, &file).unwrap();
            let cfg = SddConfig { coord_scale: Some(0.05), min_agents: 1, ..SddConfig::default() };
            if let Err(e) = cfg.load(dir.path(), Split::Train)
                && !matches!(e, DataError::NoWindows { .. })
            {
                check_error(&e, &p, lines_in(&file))?;
            }
        }
    }

    #[test]
    fn sdd_noise_after_good_rows_fails_at_its_line(
        n in 0usize..40,
        (bad, field) in invalid_line(["frame", "track_id", "x", "y"], ","),
    ) {
        let dir = tempfile::tempdir().unwrap();
        let sdd = dir.path().join("sdd");
        std::fs::create_dir_all(&sdd).unwrap();
        let p = sdd.join("train.csv");
        let mut lines = vec!["frame,track_id,x,y,scene".to_string()];
        lines.extend(good_rows(n, ",").into_iter().map(|l| l + ",coupa_0"));
        lines.push(bad + ",coupa_0");
        std::fs::write(&p, lines.join("\n") + "\n").unwrap();
        let cfg = SddConfig { coord_scale: Some(0.05), ..SddConfig::default() };
        let Err(e) = cfg.load(dir.path(), Split::Train) else {
            return Err(TestCaseError::fail("the noise line did not fail the load"));
        };
        // Header on line 1, the good rows on 2..=n+1.
        names_the_row(&e, "train.csv", n + 2, &field)?;
    }

    #[test]
    fn tracks_csv_never_panics_and_errors_name_file_and_line(
        header in prop::sample::select(vec![
            "frame,agent,x,y", "frame,agent,x,y,scene", "frame,agent,x,y,group", "frame,id,y,x",
            "frame,x,y", "",
        ]),
        body in text(),
        b in bytes(),
    ) {
        for raw in [body.into_bytes(), b] {
            let dir = tempfile::tempdir().unwrap();
            let p = dir.path().join("tracks.csv");
            let mut file = format!("{header}\n").into_bytes();
            file.extend_from_slice(&raw);
            std::fs::write(&p, &file).unwrap();
            match read_tracks(&p, None) {
                Ok(scenes) => {
                    for r in scenes.values().flatten() {
                        prop_assert!(r.pos.iter().all(|c| c.is_finite()), "{:?}", r.pos);
                    }
                }
                Err(e) => check_error(&e, &p, lines_in(&file))?,
            }
        }
    }

    #[test]
    fn tracks_noise_after_good_rows_fails_at_its_line(
        n in 0usize..40,
        (bad, field) in invalid_line(["frame", "agent", "x", "y"], ","),
    ) {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("tracker.csv");
        let mut lines = vec!["frame,agent,x,y".to_string()];
        lines.extend(good_rows(n, ","));
        lines.push(bad);
        std::fs::write(&p, lines.join("\n") + "\n").unwrap();
        let e = read_tracks(&p, None).unwrap_err();
        names_the_row(&e, "tracker.csv", n + 2, &field)?;
    }

    #[test]
    fn sim_agent_tables_and_homographies_never_panic(body in text(), b in bytes()) {
        for raw in [body.into_bytes(), b] {
            let dir = tempfile::tempdir().unwrap();
            let p = dir.path().join("s000.agents.csv");
            let mut file = b"agent,role,group\n".to_vec();
            file.extend_from_slice(&raw);
            std::fs::write(&p, &file).unwrap();
            if let Err(e) = read_agents(&p) {
                check_error(&e, &p, lines_in(&file))?;
            }
            let h = dir.path().join("H.txt");
            std::fs::write(&h, &raw).unwrap();
            match Homography::read(&h) {
                Ok(m) => prop_assert!(m.0.iter().flatten().all(|v| v.is_finite())),
                Err(e) => check_error(&e, &h, lines_in(&raw))?,
            }
        }
    }
}
