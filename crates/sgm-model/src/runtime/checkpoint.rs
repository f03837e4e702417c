//! A model directory another Burn project can load: `model_config.json` (the [`SgmConfig`])
//! and `model.bpk` (the weights, burnpack). This is the Burn guide's pattern: rebuild the model
//! from its config, then apply the record.
//!
//! ```no_run
//! # use burn::prelude::*;
//! # fn main() -> Result<(), sgm_model::CheckpointError> {
//! # #[allow(deprecated)]
//! let device = Device::ndarray(); // or Device::flex(), Device::wgpu(..)
//! let (config, model) = sgm_model::load_model("runs/hotel/best", &device)?;
//! # Ok(()) }
//! ```
//!
//! Files are written to a temporary name in the same directory, flushed to disk and renamed, so
//! a reader never sees a half-written file. Each directory also holds `SHA256SUMS`, the SHA-256
//! of its other files in `sha256sum` format (`sha256sum -c SHA256SUMS` checks it by hand):
//! [`load_model`] verifies the files it reads against it and names the one that changed (a
//! partial copy that kept the size, bit rot). A manifest that does not list both files is an
//! error naming the one it leaves out, so a truncated or emptied manifest cannot verify nothing.
//! A directory without a manifest (older checkpoints, or one written by other Burn code) loads
//! unverified, with a warning on stderr from [`load_model`] and [`Verification::NoManifest`]
//! from [`load_model_checked`]; plain Burn code can ignore the file.

use std::path::{Path, PathBuf};

use burn::prelude::*;
use burn::store::{ModuleRecord, RecordError};

use crate::config::SgmConfig;
use crate::model::Sgm;

/// The config file of a model directory.
pub const CONFIG_FILE: &str = "model_config.json";
/// The weights file of a model directory.
pub const WEIGHTS_FILE: &str = "model.bpk";
/// The checksum manifest of a model directory (`sha256sum` format).
pub const MANIFEST_FILE: &str = "SHA256SUMS";

/// Why a model directory could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The config is not valid JSON for [`SgmConfig`], or fails validation.
    #[error("{path}: {message}")]
    Config {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The weights do not load into the model the config describes.
    #[error("{path}: {source}")]
    Record {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: RecordError,
    },
    /// A file's bytes differ from the SHA-256 its directory's manifest recorded.
    #[error(
        "{path}: SHA-256 {found} differs from {expected} recorded in {MANIFEST_FILE}: the file changed after it was written (a partial or damaged copy?); copy it again or retrain"
    )]
    Checksum {
        /// The file that does not match.
        path: PathBuf,
        /// The digest the manifest records (hex).
        expected: String,
        /// The digest of the file now (hex).
        found: String,
    },
    /// The manifest lists no digest for a file that loading reads, so that file would go
    /// unchecked (a truncated, emptied or hand-edited manifest).
    #[error(
        "{path}: lists no SHA-256 for {missing}, so it would load unchecked (a truncated or edited manifest?); copy the directory again, or if its files are right, write the manifest again with `sha256sum {CONFIG_FILE} {WEIGHTS_FILE} > {MANIFEST_FILE}` inside it"
    )]
    Unlisted {
        /// The manifest.
        path: PathBuf,
        /// The files it leaves out, comma-separated.
        missing: String,
    },
    /// The manifest itself cannot be read.
    #[error("{path}:{line}: {message}")]
    Manifest {
        /// The manifest.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        message: String,
    },
}

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes `bytes` to `path` so that it holds either its old content or all of the new, durably
/// ([`atomic_write_file`]: a temporary file beside it, synced, renamed into place, the folder
/// synced; sgm-data's `io::write_atomic` calls the same crate).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    let mut f = atomic_write_file::AtomicWriteFile::open(path)?;
    f.write_all(bytes)?;
    f.commit()
}

/// The hex SHA-256 of a file's bytes.
pub fn sha256_file(path: &Path) -> Result<String, CheckpointError> {
    use sha2::{Digest, Sha256};
    let bytes = std::fs::read(path).map_err(io_error(path))?;
    Ok(format!("{:x}", Sha256::digest(&bytes)))
}

/// Writes `dir/SHA256SUMS` for `files` (names inside `dir`), in `sha256sum` format.
pub fn write_manifest(dir: &Path, files: &[&str]) -> Result<(), CheckpointError> {
    let mut text = String::new();
    for name in files {
        text += &format!("{}  {name}\n", sha256_file(&dir.join(name))?);
    }
    let path = dir.join(MANIFEST_FILE);
    write_atomic(&path, text.as_bytes()).map_err(io_error(&path))
}

/// What checking a directory against its manifest found, when nothing was wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verification {
    /// Every file read was listed in `SHA256SUMS` and matched its digest.
    Checked,
    /// The directory has no `SHA256SUMS` (an older checkpoint, or one written by other code):
    /// nothing was checked.
    NoManifest,
}

/// Reads `dir/SHA256SUMS` as (file name, hex digest) pairs; `None` when there is none. A file
/// listed twice is an error naming both lines (this crate never writes one, and `sha256sum -c`
/// would check the file against two digests).
pub fn read_manifest(dir: &Path) -> Result<Option<Vec<(String, String)>>, CheckpointError> {
    let path = dir.join(MANIFEST_FILE);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(io_error(&path)(e)),
    };
    let mut entries = Vec::new();
    // (name, 1-based line) of each entry so far, to name a repeat.
    let mut lines: Vec<(String, usize)> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let bad = |message: &str| CheckpointError::Manifest {
            path: path.clone(),
            line: i + 1,
            message: message.to_string(),
        };
        let (digest, name) = line
            .split_once("  ")
            .ok_or_else(|| bad("expected `<sha256>  <file>`"))?;
        if digest.len() != 64 || !digest.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(bad("the digest is not 64 hex digits"));
        }
        if name.is_empty() || name.contains('/') || name.contains('\\') {
            return Err(bad("the file name must name a file in this directory"));
        }
        if let Some(first) = lines.iter().position(|(n, _)| n == name) {
            return Err(bad(&format!(
                "`{name}` is listed again (first at line {})",
                lines[first].1
            )));
        }
        lines.push((name.to_string(), i + 1));
        entries.push((name.to_string(), digest.to_ascii_lowercase()));
    }
    Ok(Some(entries))
}

/// Checks `files` of `dir` against its manifest. With a manifest, each of `files` must be listed
/// ([`CheckpointError::Unlisted`] names those it leaves out) and match its digest; without one,
/// nothing is checked and the answer says so.
pub fn verify_files(dir: &Path, files: &[&str]) -> Result<Verification, CheckpointError> {
    let Some(entries) = read_manifest(dir)? else {
        return Ok(Verification::NoManifest);
    };
    let digest = |name: &str| entries.iter().find(|(n, _)| n == name).map(|(_, d)| d);
    let missing: Vec<&str> = files
        .iter()
        .copied()
        .filter(|name| digest(name).is_none())
        .collect();
    if !missing.is_empty() {
        return Err(CheckpointError::Unlisted {
            path: dir.join(MANIFEST_FILE),
            missing: missing.join(", "),
        });
    }
    for name in files {
        let expected = digest(name).expect("checked above");
        let path = dir.join(name);
        let found = sha256_file(&path)?;
        if &found != expected {
            return Err(CheckpointError::Checksum {
                path,
                expected: expected.clone(),
                found,
            });
        }
    }
    Ok(Verification::Checked)
}

/// Checks every file the manifest of `dir` lists, and that it lists at least `required`.
pub fn verify_manifest(dir: &Path, required: &[&str]) -> Result<Verification, CheckpointError> {
    let Some(entries) = read_manifest(dir)? else {
        return Ok(Verification::NoManifest);
    };
    let mut names: Vec<&str> = entries.iter().map(|(n, _)| n.as_str()).collect();
    for name in required {
        if !names.contains(name) {
            names.push(name);
        }
    }
    verify_files(dir, &names)
}

/// `.<name>.<tag>` beside `dir`: where a checkpoint swap stages (`staging`) the new directory
/// and parks (`old`) the one it replaces.
pub fn swap_sibling(dir: &Path, tag: &str) -> PathBuf {
    let parent = match dir.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let name = dir.file_name().and_then(|n| n.to_str()).unwrap_or("model");
    parent.join(format!(".{name}.{tag}"))
}

/// Puts a checkpoint directory back after a crash between the two renames of a swap (`dir` →
/// `.dir.old`, `.dir.staging` → `dir`): the parked directory, the one the rest of the run's
/// files describe, returns. Returns whether it did anything.
pub fn recover(dir: &Path) -> std::io::Result<bool> {
    let old = swap_sibling(dir, "old");
    if !dir.exists() && old.is_dir() {
        std::fs::rename(&old, dir)?;
        return Ok(true);
    }
    Ok(false)
}

/// Saves `model` and its `config` into `dir` (created if missing), with their `SHA256SUMS`.
pub fn save_model(
    dir: impl AsRef<Path>,
    config: &SgmConfig,
    model: &Sgm,
) -> Result<(), CheckpointError> {
    let dir = dir.as_ref();
    let io = io_error;
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let config_path = dir.join(CONFIG_FILE);
    let json = serde_json::to_vec_pretty(config).map_err(|e| CheckpointError::Config {
        path: config_path.clone(),
        message: e.to_string(),
    })?;
    write_atomic(&config_path, &json).map_err(io(&config_path))?;
    let weights_path = dir.join(WEIGHTS_FILE);
    let bytes =
        model
            .clone()
            .into_record()
            .into_bytes()
            .map_err(|source| CheckpointError::Record {
                path: weights_path.clone(),
                source,
            })?;
    write_atomic(&weights_path, &bytes).map_err(io(&weights_path))?;
    write_manifest(dir, &[CONFIG_FILE, WEIGHTS_FILE])
}

/// Reads the config of a model directory, laid over [`SgmConfig::paper`] with
/// [`SgmConfig::with_keys`]: keys added to [`SgmConfig`] after the checkpoint was written take
/// the paper's reading, which every checkpoint written before them was trained with (so older
/// checkpoints keep loading), and a key this version does not know is an error (a newer
/// version's switch would otherwise be dropped and another model built).
pub fn load_config(dir: impl AsRef<Path>) -> Result<SgmConfig, CheckpointError> {
    let path = dir.as_ref().join(CONFIG_FILE);
    let text = std::fs::read_to_string(&path).map_err(|source| CheckpointError::Io {
        path: path.clone(),
        source,
    })?;
    let bad = |message: String| CheckpointError::Config {
        path: path.clone(),
        message,
    };
    let keys: crate::Keys = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
    let config = SgmConfig::paper()
        .with_keys(&keys)
        .map_err(|e| bad(e.to_string()))?;
    config.validate().map_err(bad)?;
    Ok(config)
}

/// Rebuilds the model of a directory on `device` and loads its weights, after checking both
/// files against the directory's `SHA256SUMS`, and after putting the directory back if a crash
/// interrupted its swap ([`recover`]). A directory without a manifest loads with a warning on
/// stderr that its files were not checked ([`load_model_checked`] returns that instead).
pub fn load_model(
    dir: impl AsRef<Path>,
    device: &Device,
) -> Result<(SgmConfig, Sgm), CheckpointError> {
    let dir = dir.as_ref();
    let (config, model, verification) = load_model_checked(dir, device)?;
    if verification == Verification::NoManifest {
        eprintln!("{}", unverified_warning(dir));
    }
    Ok((config, model))
}

/// The warning for a directory that loaded without a manifest.
pub fn unverified_warning(dir: &Path) -> String {
    format!(
        "warning: {} has no {MANIFEST_FILE}, so its {CONFIG_FILE} and {WEIGHTS_FILE} loaded unchecked",
        dir.display()
    )
}

/// [`load_model`] without the warning: also says whether the files were checked against a
/// manifest ([`Verification::Checked`]) or the directory has none.
pub fn load_model_checked(
    dir: impl AsRef<Path>,
    device: &Device,
) -> Result<(SgmConfig, Sgm, Verification), CheckpointError> {
    let dir = dir.as_ref();
    recover(dir).map_err(io_error(dir))?;
    let verification = verify_files(dir, &[CONFIG_FILE, WEIGHTS_FILE])?;
    let config = load_config(dir)?;
    let path = dir.join(WEIGHTS_FILE);
    let record = ModuleRecord::load(&path).map_err(|source| CheckpointError::Record {
        path: path.clone(),
        source,
    })?;
    let model = config
        .init(device)
        .try_load_record(record)
        .map_err(|source| CheckpointError::Record { path, source })?;
    Ok((config, model, verification))
}
