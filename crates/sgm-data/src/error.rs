//! The one error type of the data crate.
//!
//! Every failure a user can cause with a file or a setting names where it happened: the file, the
//! 1-based line and the field. Nothing in this crate panics on bad input, and no line is skipped
//! without an error (blank lines, which carry no data, are the only lines passed over).

use std::path::{Path, PathBuf};

/// Everything that can go wrong while finding, parsing, windowing or batching trajectory data.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// A folder or file the loader needs does not exist.
    #[error("{what} not found: {path} ({hint})")]
    Missing {
        /// What was looked for, e.g. "ETH/UCY scene folder".
        what: &'static str,
        /// The path that does not exist.
        path: PathBuf,
        /// How to fix it.
        hint: String,
    },

    /// A scene name that the dataset does not have.
    #[error("unknown {dataset} scene `{name}`; known scenes: {known}")]
    UnknownScene {
        /// Dataset name.
        dataset: &'static str,
        /// The name that was asked for.
        name: String,
        /// Comma-separated list of valid names.
        known: String,
    },

    /// A line that cannot be parsed.
    #[error("{}:{line}: {field}: {message}", file.display())]
    Parse {
        /// File being read.
        file: PathBuf,
        /// 1-based line number.
        line: usize,
        /// Field (column) name, or `line` for the whole line.
        field: String,
        /// What is wrong.
        message: String,
    },

    /// A coordinate that is NaN or infinite.
    #[error("{}:{line}: {field}: non-finite coordinate `{value}`", file.display())]
    NonFinite {
        /// File being read.
        file: PathBuf,
        /// 1-based line number.
        line: usize,
        /// `x` or `y`.
        field: &'static str,
        /// The text found.
        value: String,
    },

    /// The same agent appears twice in one frame.
    #[error(
        "{}:{line}: duplicate row for frame {frame}, agent {agent} (first seen on line {first_line})",
        file.display()
    )]
    Duplicate {
        /// File being read.
        file: PathBuf,
        /// 1-based line of the second occurrence.
        line: usize,
        /// 1-based line of the first occurrence.
        first_line: usize,
        /// Frame id.
        frame: i64,
        /// Agent id.
        agent: i64,
    },

    /// A split, file set or scene that produced no window at all.
    #[error("{what} yields no window ({detail})")]
    NoWindows {
        /// What was windowed, e.g. "eth_ucy hotel/val".
        what: String,
        /// Why, with the settings that matter.
        detail: String,
    },

    /// A recording whose windows would not fit in the memory allowed for them
    /// ([`crate::budget`]).
    #[error("{}: {detail}", file.display())]
    TooLarge {
        /// The recording being cut.
        file: PathBuf,
        /// The estimate, the settings, the limit and how to change them.
        detail: String,
    },

    /// A held-out recording found among the training or validation files of its own scene.
    #[error("leave-one-out violated for scene `{scene}`: {} belongs to the held-out recording", file.display())]
    Leakage {
        /// The held-out scene.
        scene: String,
        /// The offending file.
        file: PathBuf,
    },

    /// A setting with a value the loader cannot use.
    #[error("invalid setting `{key}`: {message}")]
    Config {
        /// Setting name as written in a config file.
        key: String,
        /// What is wrong and what is allowed.
        message: String,
    },

    /// An I/O failure on a named path.
    #[error("{}: {source}", path.display())]
    Io {
        /// The path being read or written.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
}

impl DataError {
    /// A benchmark's file or folder missing from the data directory, whose `folder` (`sdd`,
    /// `eth_ucy`) should hold it; the hint says how to point the project at the data.
    pub fn missing_benchmark(what: &'static str, path: PathBuf, folder: &str) -> Self {
        Self::Missing {
            what,
            path,
            hint: format!(
                "set --data-dir or {} to the folder that holds {folder}/; see datasets/README.md",
                crate::DATA_DIR_ENV
            ),
        }
    }

    /// An I/O error tied to its path.
    pub fn io(path: impl AsRef<Path>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.as_ref().to_path_buf(),
            source,
        }
    }

    /// A parse error at `file:line` in `field`.
    pub fn parse(
        file: impl AsRef<Path>,
        line: usize,
        field: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        Self::Parse {
            file: file.as_ref().to_path_buf(),
            line,
            field: field.into(),
            message: message.into(),
        }
    }

    /// An invalid setting.
    pub fn config(key: impl Into<String>, message: impl Into<String>) -> Self {
        Self::Config {
            key: key.into(),
            message: message.into(),
        }
    }
}

/// Result alias for this crate.
pub type Result<T, E = DataError> = std::result::Result<T, E>;
