//! The loaders on the hand-made files of `tests/fixtures/` (see its README for what each holds).

use std::path::{Path, PathBuf};

use sgm_data::{
    DataError, DatasetConfig, EthUcyConfig, EthUcyScene, SddConfig, Split, TracksConfig, Unit,
    Window,
};

fn fixture(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(rel)
}

/// ETH/UCY settings with T = t_obs + t_pred and the given minimum agent count.
fn ethucy(t_obs: usize, t_pred: usize, min_agents: usize) -> EthUcyConfig {
    EthUcyConfig {
        t_obs,
        t_pred,
        min_agents,
        ..EthUcyConfig::new(EthUcyScene::Eth)
    }
}

fn load(cfg: &EthUcyConfig, file: &str) -> Result<sgm_data::SplitData, DataError> {
    cfg.load_files(file, vec![fixture(file)], Split::Train)
}

fn agent_counts(windows: &[Window]) -> Vec<usize> {
    windows.iter().map(Window::num_agents).collect()
}

#[test]
fn clean_file_gives_the_social_gan_windows() {
    let d = load(&EthUcyConfig::new(EthUcyScene::Eth), "ethucy/clean.txt").unwrap();
    assert_eq!(agent_counts(&d.windows), vec![3, 2, 2]);
    let s = d.stats();
    assert_eq!(
        (s.files, s.windows, s.agents, s.frames, s.rows),
        (1, 3, 7, 22, 64)
    );
    let w = &d.windows[0];
    assert_eq!(w.frames, (0..20).map(|k| 10 * k).collect::<Vec<i64>>());
    assert_eq!(
        w.agents.iter().map(|a| a.id).collect::<Vec<_>>(),
        vec![1, 2, 3]
    );
    assert_eq!(w.pos(2, 19), [12.5, -1.75]);
    assert_eq!(
        (w.t_obs, w.t_pred, w.dt, w.unit),
        (8, 12, 0.4, Unit::Meters)
    );
    assert_eq!(w.scene, "clean");
    assert_eq!(d.windows[2].start_frame(), 20);
}

#[test]
fn an_agent_missing_one_frame_only_joins_complete_windows() {
    let d = load(&ethucy(2, 1, 1), "ethucy/missing_frame.txt").unwrap();
    assert_eq!(agent_counts(&d.windows), vec![2, 2, 2, 3]);
    assert_eq!(d.windows[3].frames, vec![30, 40, 50]);
}

#[test]
fn one_agent_windows_follow_min_agents() {
    assert_eq!(
        agent_counts(
            &load(&ethucy(2, 1, 2), "ethucy/one_agent.txt")
                .unwrap()
                .windows
        ),
        vec![2]
    );
    assert_eq!(
        agent_counts(
            &load(&ethucy(2, 1, 1), "ethucy/one_agent.txt")
                .unwrap()
                .windows
        ),
        vec![2, 1, 1]
    );
}

#[test]
fn frame_gaps_are_spanned_by_default_and_respected_on_request() {
    let sgan = load(&ethucy(2, 1, 2), "ethucy/frame_gap.txt").unwrap();
    let starts: Vec<i64> = sgan.windows.iter().map(Window::start_frame).collect();
    assert_eq!(starts, vec![0, 10, 20, 30, 100]);
    assert_eq!(sgan.windows[2].frames, vec![20, 30, 100], "across the gap");
    let gaps = EthUcyConfig {
        respect_gaps: true,
        ..ethucy(2, 1, 2)
    };
    let d = load(&gaps, "ethucy/frame_gap.txt").unwrap();
    let starts: Vec<i64> = d.windows.iter().map(Window::start_frame).collect();
    assert_eq!(starts, vec![0, 10, 100]);
}

#[test]
fn every_malformed_file_is_an_error_naming_file_line_and_field() {
    let cfg = EthUcyConfig::new(EthUcyScene::Eth);
    let cases = [
        (
            "ethucy/err_fields.txt",
            ":3: line: expected 4 fields (frame, ped, x, y), found 3",
        ),
        (
            "ethucy/err_id.txt",
            ":2: frame: expected an integer id, found `1.5`",
        ),
        ("ethucy/err_nan.txt", ":4: x: non-finite coordinate `nan`"),
        (
            "ethucy/err_dup.txt",
            ":5: duplicate row for frame 0, agent 2 (first seen on line 2)",
        ),
    ];
    for (file, tail) in cases {
        let err = load(&cfg, file).unwrap_err().to_string();
        let expected = format!("{}{tail}", fixture(file).display());
        assert_eq!(err, expected);
    }
}

#[test]
fn a_split_with_no_window_is_an_error() {
    let err = load(&EthUcyConfig::new(EthUcyScene::Eth), "ethucy/too_short.txt").unwrap_err();
    assert!(matches!(err, DataError::NoWindows { .. }), "{err}");
    let msg = err.to_string();
    assert!(
        msg.contains("ethucy/too_short.txt yields no window"),
        "{msg}"
    );
    assert!(msg.contains("20 consecutive frames"), "{msg}");
}

#[test]
fn a_split_with_no_window_names_its_empty_files() {
    // A truncated download leaves an empty file: the error names it, not just "0 rows".
    let dir = tempfile::tempdir().unwrap();
    let empty = dir.path().join("biwi_hotel.txt");
    std::fs::write(&empty, "").unwrap();
    let cfg = EthUcyConfig::new(EthUcyScene::Hotel);
    let err = cfg
        .load_files("hotel/test", vec![empty.clone()], Split::Test)
        .unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, DataError::NoWindows { .. }), "{msg}");
    assert!(
        msg.contains(&format!("empty (no data row): {}", empty.display())),
        "{msg}"
    );
    // A short file with rows is not called empty.
    let msg = load(&cfg, "ethucy/too_short.txt").unwrap_err().to_string();
    assert!(!msg.contains("empty"), "{msg}");
}

#[test]
fn unknown_scene_and_missing_folder_are_errors() {
    let err = DatasetConfig::EthUcy(EthUcyConfig::new(EthUcyScene::Hotel))
        .load(&fixture("no_such_dir"), Split::Test)
        .unwrap_err();
    assert!(matches!(err, DataError::Missing { .. }), "{err}");
    assert!(
        err.to_string().contains("no_such_dir/eth_ucy/hotel/test"),
        "{err}"
    );
    let err = "venice".parse::<EthUcyScene>().unwrap_err();
    assert!(matches!(err, DataError::UnknownScene { .. }));
}

fn tracks(homography: bool) -> TracksConfig {
    TracksConfig {
        t_obs: 2,
        t_pred: 1,
        homography: homography.then(|| "H.txt".into()),
        unit: Unit::Pixels,
        ..TracksConfig::new(vec!["two_scenes.csv".into()], 2, 0.4)
    }
}

#[test]
fn tracks_are_windowed_per_scene_on_the_frame_grid() {
    let d = tracks(false)
        .load(&fixture("tracks"), Split::Train)
        .unwrap();
    let summary: Vec<(String, Vec<i64>, usize)> = d
        .windows
        .iter()
        .map(|w| (w.scene.clone(), w.frames.clone(), w.num_agents()))
        .collect();
    let expected = |s: &'static str, n| {
        [vec![0, 2, 4], vec![1, 3, 5], vec![2, 4, 6]]
            .into_iter()
            .map(move |f| (s.to_string(), f, n))
    };
    assert_eq!(
        summary,
        expected("cam_a", 3)
            .chain(expected("cam_b", 2))
            .collect::<Vec<_>>()
    );
    let w = &d.windows[0];
    assert_eq!(w.pos(0, 0), [101.0, 201.0]);
    assert_eq!(w.unit, Unit::Pixels);
    let groups: Vec<Option<i64>> = w.agents.iter().map(|a| a.group).collect();
    assert_eq!(groups, vec![Some(5), Some(5), None]);
    assert_eq!(d.stats().agents, 15);

    let m = tracks(true).load(&fixture("tracks"), Split::Train).unwrap();
    let p = m.windows[0].pos(0, 0);
    assert!(
        (p[0] - 5.1).abs() < 1e-5 && (p[1] - 10.1).abs() < 1e-5,
        "{p:?}"
    );
    assert_eq!(m.windows[0].unit, Unit::Meters);

    let err = tracks(false)
        .load(&fixture("tracks"), Split::Val)
        .unwrap_err();
    assert!(matches!(err, DataError::Config { .. }), "{err}");
}

#[test]
fn tracks_errors_name_the_line() {
    let cfg = TracksConfig {
        train: vec!["err_number.csv".into()],
        ..tracks(false)
    };
    let err = cfg
        .load(&fixture("tracks"), Split::Train)
        .unwrap_err()
        .to_string();
    assert!(
        err.ends_with("err_number.csv:3: x: expected a number, found `oops`"),
        "{err}"
    );
}

#[test]
fn convert_writes_ethucy_files_that_load_back() {
    let tmp = tempfile::tempdir().unwrap();
    let report = sgm_data::tracks::convert(
        &fixture("tracks/two_scenes.csv"),
        tmp.path(),
        Some(&fixture("tracks/H.txt")),
        Some(2),
    )
    .unwrap();
    let names: Vec<(&str, usize)> = report.files.iter().map(|f| (f.0.as_str(), f.2)).collect();
    assert_eq!(
        names,
        vec![("cam_a", 12), ("cam_b", 8)],
        "frames 0, 2, 4, 6 kept"
    );
    assert_eq!(report.off_grid, 15);
    let rows = sgm_data::ethucy::read_file(&tmp.path().join("cam_a.txt"), None).unwrap();
    assert_eq!(rows.len(), 12);
    assert_eq!((rows[0].frame, rows[0].agent), (0, 1));
    assert!((rows[0].pos[0] - 5.1).abs() < 1e-5);
    // The converted file goes through the ETH/UCY pipeline: frames 0,2,4,6 -> 2 windows of T=3.
    let d = ethucy(2, 1, 2)
        .load_files("cam_a", vec![tmp.path().join("cam_a.txt")], Split::Test)
        .unwrap();
    assert_eq!(agent_counts(&d.windows), vec![3, 3]);
}

#[test]
fn sdd_tree_groups_shared_frames_and_holds_out_val() {
    let dir = fixture("sdd_tree");
    let cfg = SddConfig::default();
    let train = cfg.load(&dir, Split::Train).unwrap();
    let val = cfg.load(&dir, Split::Val).unwrap();
    let test = cfg.load(&dir, Split::Test).unwrap();
    let s = |d: &sgm_data::SplitData| (d.stats().windows, d.stats().agents);
    assert_eq!((s(&train), s(&val), s(&test)), ((7, 8), (1, 1), (2, 3)));
    assert_eq!(val.windows[0].start_frame(), 720);
    assert_eq!(
        train.windows[0]
            .agents
            .iter()
            .map(|a| a.id)
            .collect::<Vec<_>>(),
        vec![10, 11]
    );
    assert_eq!(test.windows[0].coord_scale.0, 0.025);
    assert_eq!(test.windows[1].frames[0], 36);
    assert_eq!(test.windows[0].pos(1, 19), [30.0 + 4.0 * 19.0, 500.5]);
}
