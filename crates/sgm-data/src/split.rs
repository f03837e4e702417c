//! Where the data lives, and the leave-one-out splits of ETH/UCY.
//!
//! The data directory is `--data-dir`, else `$SGM_DATA_DIR`, else `datasets/` (see
//! `datasets/README.md` for how to fill it). Under it:
//!
//! ```text
//! eth_ucy/<scene>/{train,val,test}/*.txt   scene ∈ eth, hotel, univ, zara1, zara2
//! sdd/{train,test}.csv, sdd/meters_per_pixel.csv
//! ```
//!
//! Leave-one-out (design §10): for held-out scene S, `S/test/` holds S's full recording(s),
//! `S/train/` and `S/val/` the `_train` and `_val` pieces of every other recording. Resolution
//! checks that no training or validation file comes from a held-out recording.

use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::error::{DataError, Result};

/// Environment variable naming the data directory.
pub const DATA_DIR_ENV: &str = "SGM_DATA_DIR";

/// Set (to anything) to make [`shared_data_for_tests`] fail where the data is missing, rather
/// than let the test say SKIPPED and pass. `.ci/run` sets it whenever `../shared/datasets`
/// exists.
pub const REQUIRE_DATA_ENV: &str = "SGM_REQUIRE_DATA";

/// For tests: the shared benchmark data, `$SGM_DATA_DIR` or else `../shared/datasets` beside
/// this checkout, if it holds every one of `needs` (e.g. `["eth_ucy/hotel", "sdd"]`). Where it
/// does not, `None`, after printing `SKIPPED (...)` for the test's log.
///
/// # Panics
/// Where the data is missing and [`REQUIRE_DATA_ENV`] is set: the test fails instead of
/// skipping.
pub fn shared_data_for_tests(needs: &[&str]) -> Option<PathBuf> {
    let candidates = [
        std::env::var_os(DATA_DIR_ENV).map(PathBuf::from),
        Some(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/datasets")),
    ];
    let found = candidates
        .into_iter()
        .flatten()
        .find(|dir| needs.iter().all(|n| dir.join(n).is_dir()));
    if found.is_none() {
        let what = format!("no {needs:?} in ${DATA_DIR_ENV} or ../shared/datasets");
        assert!(
            std::env::var_os(REQUIRE_DATA_ENV).is_none(),
            "{what}, and {REQUIRE_DATA_ENV} is set: the data tests must run"
        );
        println!("SKIPPED ({what})");
    }
    found
}

/// The data directory: `explicit` if given, else `$SGM_DATA_DIR`, else `datasets`.
pub fn data_dir(explicit: Option<&Path>) -> PathBuf {
    explicit
        .map(Path::to_path_buf)
        .or_else(|| std::env::var_os(DATA_DIR_ENV).map(PathBuf::from))
        .unwrap_or_else(|| PathBuf::from("datasets"))
}

/// One of the three splits of a benchmark.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    /// Training data.
    Train,
    /// Model selection (checkpoint and hyper-parameters).
    Val,
    /// Reported numbers only; never seen in training.
    Test,
}

impl Split {
    /// The three splits in order.
    pub const ALL: [Split; 3] = [Split::Train, Split::Val, Split::Test];

    /// Folder and key name: `train`, `val`, `test`.
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Test => "test",
        }
    }
}

impl fmt::Display for Split {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The five leave-one-out scenes of ETH/UCY.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EthUcyScene {
    /// ETH (biwi_eth).
    Eth,
    /// HOTEL (biwi_hotel).
    Hotel,
    /// UNIV (students001 + students003).
    Univ,
    /// ZARA1 (crowds_zara01).
    Zara1,
    /// ZARA2 (crowds_zara02).
    Zara2,
}

impl EthUcyScene {
    /// The five scenes, in the order of published tables.
    pub const ALL: [EthUcyScene; 5] = [
        EthUcyScene::Eth,
        EthUcyScene::Hotel,
        EthUcyScene::Univ,
        EthUcyScene::Zara1,
        EthUcyScene::Zara2,
    ];

    /// Folder name: `eth`, `hotel`, `univ`, `zara1`, `zara2`.
    pub fn name(self) -> &'static str {
        match self {
            EthUcyScene::Eth => "eth",
            EthUcyScene::Hotel => "hotel",
            EthUcyScene::Univ => "univ",
            EthUcyScene::Zara1 => "zara1",
            EthUcyScene::Zara2 => "zara2",
        }
    }

    /// The recordings held out as this scene's test set.
    pub fn test_recordings(self) -> &'static [&'static str] {
        match self {
            EthUcyScene::Eth => &["biwi_eth"],
            EthUcyScene::Hotel => &["biwi_hotel"],
            EthUcyScene::Univ => &["students001", "students003"],
            EthUcyScene::Zara1 => &["crowds_zara01"],
            EthUcyScene::Zara2 => &["crowds_zara02"],
        }
    }

    /// The folder `<data_dir>/eth_ucy/<scene>/<split>`.
    pub fn split_dir(self, data_dir: &Path, split: Split) -> PathBuf {
        data_dir
            .join("eth_ucy")
            .join(self.name())
            .join(split.name())
    }

    /// The `.txt` files of one split, sorted by name, after checking leave-one-out.
    ///
    /// Errors: the folder is missing or holds no `.txt` file; a train or val file comes from
    /// one of this scene's test recordings.
    pub fn resolve(self, data_dir: &Path, split: Split) -> Result<Vec<PathBuf>> {
        let dir = self.split_dir(data_dir, split);
        if !dir.is_dir() {
            return Err(DataError::missing_benchmark(
                "ETH/UCY split folder",
                dir,
                "eth_ucy",
            ));
        }
        let mut files = Vec::new();
        for entry in std::fs::read_dir(&dir).map_err(|e| DataError::io(&dir, e))? {
            let path = entry.map_err(|e| DataError::io(&dir, e))?.path();
            if path.is_file() && path.extension().is_some_and(|e| e == "txt") {
                files.push(path);
            }
        }
        files.sort();
        if files.is_empty() {
            return Err(DataError::Missing {
                what: "ETH/UCY .txt file",
                path: dir,
                hint: "the split folder is empty; see datasets/README.md".into(),
            });
        }
        if split != Split::Test {
            let held_out = self.test_recordings();
            if let Some(bad) = files
                .iter()
                .find(|f| held_out.contains(&recording_name(f).as_str()))
            {
                return Err(DataError::Leakage {
                    scene: self.name().into(),
                    file: bad.clone(),
                });
            }
        }
        Ok(files)
    }
}

impl fmt::Display for EthUcyScene {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for EthUcyScene {
    type Err = DataError;

    fn from_str(s: &str) -> Result<Self> {
        EthUcyScene::ALL
            .into_iter()
            .find(|scene| scene.name() == s.to_ascii_lowercase())
            .ok_or_else(|| DataError::UnknownScene {
                dataset: "eth_ucy",
                name: s.into(),
                known: EthUcyScene::ALL.map(EthUcyScene::name).join(", "),
            })
    }
}

/// The recording a file belongs to: its stem without a `_train` or `_val` suffix.
pub fn recording_name(path: &Path) -> String {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    for suffix in ["_train", "_val"] {
        if let Some(base) = stem.strip_suffix(suffix) {
            return base.to_string();
        }
    }
    stem
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// The eight recordings of the Social-GAN release.
    pub(crate) const RECORDINGS: [&str; 8] = [
        "biwi_eth",
        "biwi_hotel",
        "crowds_zara01",
        "crowds_zara02",
        "crowds_zara03",
        "students001",
        "students003",
        "uni_examples",
    ];

    /// Writes the standard leave-one-out tree (file names only, one valid line each).
    pub(crate) fn fake_tree(root: &Path) {
        for scene in EthUcyScene::ALL {
            let held = scene.test_recordings();
            for split in Split::ALL {
                let dir = scene.split_dir(root, split);
                std::fs::create_dir_all(&dir).unwrap();
                let names: Vec<String> = match split {
                    Split::Test => held.iter().map(|r| format!("{r}.txt")).collect(),
                    _ => RECORDINGS
                        .iter()
                        .filter(|r| !held.contains(r))
                        .map(|r| format!("{r}_{split}.txt"))
                        .collect(),
                };
                for n in names {
                    std::fs::write(dir.join(n), "0\t1\t0.0\t0.0\n").unwrap();
                }
            }
        }
    }

    fn names(files: &[PathBuf]) -> Vec<String> {
        files
            .iter()
            .map(|f| f.file_name().unwrap().to_string_lossy().into_owned())
            .collect()
    }

    #[test]
    fn split_membership_for_all_five_scenes() {
        let tmp = tempfile::tempdir().unwrap();
        fake_tree(tmp.path());
        for scene in EthUcyScene::ALL {
            let test = scene.resolve(tmp.path(), Split::Test).unwrap();
            let expected: Vec<String> = scene
                .test_recordings()
                .iter()
                .map(|r| format!("{r}.txt"))
                .collect();
            assert_eq!(names(&test), expected, "{scene} test");
            for split in [Split::Train, Split::Val] {
                let files = scene.resolve(tmp.path(), split).unwrap();
                let recs: Vec<String> = files.iter().map(|f| recording_name(f)).collect();
                let others: Vec<&str> = RECORDINGS
                    .iter()
                    .copied()
                    .filter(|r| !scene.test_recordings().contains(r))
                    .collect();
                assert_eq!(recs, others, "{scene} {split}");
                assert_eq!(files.len(), 8 - scene.test_recordings().len());
                // zara03 and uni_examples are in every training set.
                assert!(recs.contains(&"crowds_zara03".to_string()));
                assert!(recs.contains(&"uni_examples".to_string()));
            }
        }
    }

    #[test]
    fn a_held_out_recording_in_train_is_leakage() {
        let tmp = tempfile::tempdir().unwrap();
        fake_tree(tmp.path());
        let dir = EthUcyScene::Univ.split_dir(tmp.path(), Split::Val);
        std::fs::write(dir.join("students003_val.txt"), "0\t1\t0\t0\n").unwrap();
        let err = EthUcyScene::Univ
            .resolve(tmp.path(), Split::Val)
            .unwrap_err();
        assert!(matches!(err, DataError::Leakage { .. }), "{err}");
        assert!(err.to_string().contains("students003_val.txt"), "{err}");
    }

    #[test]
    fn missing_and_empty_folders_are_errors() {
        let tmp = tempfile::tempdir().unwrap();
        let err = EthUcyScene::Hotel
            .resolve(tmp.path(), Split::Train)
            .unwrap_err();
        assert!(
            err.to_string().contains("eth_ucy/hotel/train"),
            "names the folder: {err}"
        );
        assert!(
            err.to_string().contains(DATA_DIR_ENV),
            "says how to fix: {err}"
        );
        std::fs::create_dir_all(EthUcyScene::Hotel.split_dir(tmp.path(), Split::Train)).unwrap();
        let err = EthUcyScene::Hotel
            .resolve(tmp.path(), Split::Train)
            .unwrap_err();
        assert!(matches!(err, DataError::Missing { .. }));
    }

    #[test]
    fn scene_names_parse_and_unknown_ones_list_the_valid() {
        assert_eq!("ZARA1".parse::<EthUcyScene>().unwrap(), EthUcyScene::Zara1);
        let err = "zara3".parse::<EthUcyScene>().unwrap_err();
        assert_eq!(
            err.to_string(),
            "unknown eth_ucy scene `zara3`; known scenes: eth, hotel, univ, zara1, zara2"
        );
    }

    #[test]
    fn recording_names_strip_split_suffixes() {
        assert_eq!(
            recording_name(Path::new("a/biwi_eth_train.txt")),
            "biwi_eth"
        );
        assert_eq!(
            recording_name(Path::new("students001_val.txt")),
            "students001"
        );
        assert_eq!(
            recording_name(Path::new("crowds_zara02.txt")),
            "crowds_zara02"
        );
    }

    #[test]
    fn explicit_data_dir_wins() {
        assert_eq!(data_dir(Some(Path::new("/x"))), PathBuf::from("/x"));
    }
}
