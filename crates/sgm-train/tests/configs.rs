//! Every config the repository ships parses, and its model section resolves to a valid model.

use std::path::{Path, PathBuf};

use sgm_train::TrainFile;

fn tomls(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            tomls(&path, out);
        } else if path.extension().is_some_and(|e| e == "toml") {
            out.push(path);
        }
    }
}

#[test]
fn every_shipped_config_parses_and_resolves() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
    let mut files = Vec::new();
    tomls(&root, &mut files);
    assert!(files.len() >= 20, "{} configs found", files.len());
    for path in files {
        let f = TrainFile::load(&path).unwrap_or_else(|e| panic!("{}: {e:#}", path.display()));
        let model = f
            .model
            .resolve(8, 12, 0.4)
            .unwrap_or_else(|e| panic!("{}: {e:#}", path.display()));
        model
            .validate()
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    }
    let orth = TrainFile::load(&root.join("sim_orthogonality.toml")).unwrap();
    assert_eq!(
        orth.model
            .resolve(10, 20, 0.1)
            .unwrap()
            .community_orthogonality,
        1.0
    );
}
