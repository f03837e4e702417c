//! The real ETH/UCY and SDD files, when they are present.
//!
//! The data is looked for in `$SGM_DATA_DIR`, then in `../shared/datasets` beside the checkout.
//! Without it every test here prints `SKIPPED (...)` and passes, unless `SGM_REQUIRE_DATA` is
//! set; `.ci/run` points `SGM_DATA_DIR` at the shared data and sets `SGM_REQUIRE_DATA` whenever
//! it exists, so CI runs them.
//!
//! The ETH/UCY reference counts in `tests/fixtures/sgan_counts.json` come from an independent
//! transcription of the Social-GAN loader:
//!
//! ```text
//! python3 scripts/sgan_window_counts.py datasets > crates/sgm-data/tests/fixtures/sgan_counts.json
//! ```

use std::path::{Path, PathBuf};

use sgm_data::{DatasetConfig, EthUcyConfig, EthUcyScene, SddConfig, Split, split::recording_name};

fn shared_data() -> Option<PathBuf> {
    sgm_data::split::shared_data_for_tests(&["eth_ucy", "sdd"])
}

#[test]
fn ethucy_counts_equal_the_social_gan_loader() {
    let Some(dir) = shared_data() else { return };
    let reference: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/sgan_counts.json"),
        )
        .unwrap(),
    )
    .unwrap();
    for scene in EthUcyScene::ALL {
        for split in Split::ALL {
            let d = EthUcyConfig::new(scene).load(&dir, split).unwrap();
            let s = d.stats();
            let r = &reference[scene.name()][split.name()];
            let got = serde_json::json!({
                "files": s.files, "windows": s.windows, "agents": s.agents, "frames": s.frames
            });
            assert_eq!(&got, r, "{scene}/{split}");
        }
    }
}

#[test]
fn ethucy_split_membership_on_the_real_tree() {
    let Some(dir) = shared_data() else { return };
    for scene in EthUcyScene::ALL {
        let test: Vec<String> = scene
            .resolve(&dir, Split::Test)
            .unwrap()
            .iter()
            .map(|f| recording_name(f))
            .collect();
        assert_eq!(test, scene.test_recordings(), "{scene}");
        for split in [Split::Train, Split::Val] {
            let files = scene.resolve(&dir, split).unwrap();
            assert_eq!(files.len(), 8 - test.len(), "{scene}/{split}");
            for f in files {
                let name = f.file_name().unwrap().to_string_lossy().into_owned();
                assert!(
                    name.ends_with(&format!("_{split}.txt")),
                    "{scene}/{split}: {name}"
                );
            }
        }
    }
}

#[test]
fn sdd_counts_are_stable() {
    let Some(dir) = shared_data() else { return };
    let cfg = DatasetConfig::Sdd(SddConfig::default());
    let stats: Vec<(usize, usize)> = Split::ALL
        .iter()
        .map(|&s| {
            let st = cfg.load(&dir, s).unwrap().stats();
            (st.windows, st.agents)
        })
        .collect();
    // Every TrajNet trajectory is in exactly one split: 8985 train, 2829 test (datasets README).
    assert_eq!(stats[0].1 + stats[1].1, 8985);
    assert_eq!(stats[2].1, 2829);
    assert_eq!(stats, vec![(5152, 8159), (574, 826), (1999, 2829)]);
}
