//! The shipped models (`models/<name>`) and how a tool picks one: by `--checkpoint`, by
//! `--scene`, by the words its input file's name calls its data by, or the fallback. Defined
//! here once for `sgm-predict` and the Python package.
//!
//! ```text
//! --checkpoint DIR ─► DIR;  --scene S ─► models/S;  "biwi_hotel.txt" ─► models/hotel;
//! nothing ─► models/univ (FALLBACK)
//! ```

use anyhow::{Result, bail};

/// The shipped models (`models/<name>`), each with the words a file or folder name may call
/// its kind of data by (ETH/UCY's file names, SDD's scenes).
pub const SHIPPED: &[(&str, &[&str])] = &[
    ("eth", &["eth"]),
    ("hotel", &["hotel"]),
    ("univ", &["univ", "uni", "students001", "students003"]),
    ("zara1", &["zara1", "zara01"]),
    ("zara2", &["zara2", "zara02"]),
    (
        "sdd",
        &[
            "sdd",
            "stanford",
            "bookstore",
            "coupa",
            "deathcircle",
            "gates",
            "hyang",
            "little",
            "nexus",
            "quad",
        ],
    ),
    ("sim", &["sim", "simulated"]),
];

/// The model used when nothing names one: the ETH/UCY model trained on the other four scenes.
pub const FALLBACK: &str = "univ";

/// The shipped model a path names by its words (split at anything not a letter or digit,
/// case-folded): the file name first, then its folders from the nearest up. A name that calls
/// two kinds of data (or `eth_ucy`, all five scenes) says nothing.
pub fn scene_of_path(path: &std::path::Path) -> Option<&'static str> {
    let parts: Vec<String> = path
        .iter()
        .rev()
        .enumerate()
        .map(|(i, part)| {
            let part = part.to_string_lossy().to_lowercase();
            // The file name without its extension.
            if i == 0 {
                part.rsplit_once('.')
                    .map_or(part.clone(), |(stem, _)| stem.to_string())
            } else {
                part
            }
        })
        .collect();
    for part in parts {
        if matches!(part.as_str(), "eth_ucy" | "ethucy" | "eth-ucy") {
            continue;
        }
        let words: Vec<&str> = part.split(|c: char| !c.is_ascii_alphanumeric()).collect();
        let named: std::collections::BTreeSet<&'static str> = SHIPPED
            .iter()
            .filter(|(_, aliases)| words.iter().any(|w| aliases.contains(w)))
            .map(|(name, _)| *name)
            .collect();
        if named.len() == 1 {
            return named.into_iter().next();
        }
    }
    None
}

/// Which model `sgm-predict` loads, and why: `checkpoint` when given; else `models/<scene>`
/// for `scene`; else the shipped model for the scene type the input file's name calls its data
/// by ([`scene_of_path`]); else `models/univ` ([`FALLBACK`]).
///
/// # Errors
/// A `scene` that is not a shipped model's name, or a chosen `models/<name>` that is not there.
pub fn choose_checkpoint(
    checkpoint: Option<&std::path::Path>,
    scene: Option<&str>,
    input: Option<&std::path::Path>,
    models: &std::path::Path,
) -> Result<(std::path::PathBuf, String)> {
    if let Some(dir) = checkpoint {
        return Ok((dir.to_path_buf(), "--checkpoint".into()));
    }
    let names = || {
        SHIPPED
            .iter()
            .map(|(n, _)| *n)
            .collect::<Vec<_>>()
            .join(", ")
    };
    let (name, why) = match (scene, input.and_then(scene_of_path)) {
        (Some(scene), _) => {
            let Some((name, _)) = SHIPPED.iter().find(|(n, _)| *n == scene) else {
                bail!("--scene {scene}: not a shipped model (one of {})", names());
            };
            (*name, format!("--scene {name}"))
        }
        (None, Some(name)) => {
            let file = input.map(|p| p.display().to_string()).unwrap_or_default();
            (name, format!("{file} names {name}'s data"))
        }
        (None, None) => (
            FALLBACK,
            "the default: no --checkpoint or --scene, and the input's name calls no scene"
                .to_string(),
        ),
    };
    let dir = models.join(name);
    if !dir.join("model_config.json").is_file() {
        bail!(
            "{}: no shipped model there ({why}); run from the repository root, set \
             --models-dir (SGM_MODELS_DIR), or pass --checkpoint",
            dir.display()
        );
    }
    Ok((dir, why))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn input_names_pick_the_shipped_model_for_their_data() {
        use std::path::Path;
        let of = |p: &str| scene_of_path(Path::new(p));
        assert_eq!(of("examples/streaming/zara1_tracks.csv"), Some("zara1"));
        assert_eq!(of("/data/eth_ucy/hotel/test/biwi_hotel.txt"), Some("hotel"));
        assert_eq!(of("/data/eth_ucy/univ/test/students003.txt"), Some("univ"));
        assert_eq!(of("crowds_zara02.txt"), Some("zara2"));
        assert_eq!(of("/data/eth_ucy/tracks.csv"), None, "eth_ucy is all five");
        assert_eq!(of("runs/SDD/DeathCircle-video1.csv"), Some("sdd"));
        assert_eq!(of("sim/test/scene_004.txt"), Some("sim"));
        assert_eq!(of("hotel_vs_zara1.csv"), None, "two kinds: no word");
        assert_eq!(
            of("my/hotel/hotel_vs_zara1.csv"),
            Some("hotel"),
            "then its folder"
        );
        assert_eq!(of("lab/tracker.csv"), None);
        assert_eq!(of("gatesville.csv"), None, "whole words only");

        let root = tempfile::tempdir().unwrap();
        let models = root.path();
        for name in ["univ", "zara1"] {
            std::fs::create_dir_all(models.join(name)).unwrap();
            std::fs::write(models.join(name).join("model_config.json"), "{}").unwrap();
        }
        let choose = |c: Option<&str>, s: Option<&str>, i: Option<&str>| {
            choose_checkpoint(c.map(Path::new), s, i.map(Path::new), models)
        };
        let (dir, why) = choose(Some("runs/x/best"), Some("zara1"), None).unwrap();
        assert_eq!(
            (dir.as_path(), why.as_str()),
            (Path::new("runs/x/best"), "--checkpoint")
        );
        let (dir, why) = choose(None, Some("zara1"), Some("hotel.csv")).unwrap();
        assert_eq!(dir, models.join("zara1"));
        assert_eq!(why, "--scene zara1");
        let (dir, why) = choose(None, None, Some("examples/zara1_tracks.csv")).unwrap();
        assert_eq!(dir, models.join("zara1"));
        assert!(why.contains("zara1_tracks.csv names zara1"), "{why}");
        let (dir, why) = choose(None, None, None).unwrap();
        assert_eq!(dir, models.join("univ"));
        assert!(why.contains("default"), "{why}");
        let e = choose(None, Some("atlantis"), None)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("--scene atlantis") && e.contains("zara1, zara2"),
            "{e}"
        );
        let e = choose(None, None, Some("biwi_hotel.txt"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("hotel: no shipped model there") && e.contains("--checkpoint"),
            "{e}"
        );
    }
}
