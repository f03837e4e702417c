//! File access shared by the loaders: text reads whose encoding errors name the line, and
//! atomic writes (a reader never sees a half-written file).

use std::io::Write;
use std::path::Path;

use crate::error::{DataError, Result};

/// Reads a text file; bytes that are not UTF-8 are an error naming the 1-based line (and the
/// byte column) of the first bad byte, not only the file.
pub fn read_text(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
    String::from_utf8(bytes).map_err(|e| {
        let bytes = e.as_bytes();
        let good = &bytes[..e.utf8_error().valid_up_to()];
        let line = 1 + good.iter().filter(|&&b| b == b'\n').count();
        let column = 1 + good.iter().rev().take_while(|&&b| b != b'\n').count();
        DataError::parse(
            path,
            line,
            "line",
            format!(
                "not UTF-8 text (byte 0x{:02x} at column {column})",
                bytes[good.len()]
            ),
        )
    })
}

/// Writes `bytes` to `path` so that it holds either its old content or all of the new one,
/// durably: [`atomic_write_file`] writes a temporary file beside it, syncs it, renames it into
/// place and syncs the folder (the one implementation the crates share; sgm-model's checkpoint
/// writer calls the same crate). Missing parent folders are created.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(dir) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
    }
    let write = || -> std::io::Result<()> {
        let mut f = atomic_write_file::AtomicWriteFile::open(path)?;
        f.write_all(bytes)?;
        f.commit()
    };
    write().map_err(|e| DataError::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bad_byte_is_reported_at_its_line_and_column() {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("a.txt");
        std::fs::write(&p, b"1 2 3 4\n5 6 \xff 8\n").unwrap();
        let e = read_text(&p).unwrap_err().to_string();
        assert!(
            e.contains("a.txt:2: line: not UTF-8 text (byte 0xff at column 5)"),
            "{e}"
        );
        std::fs::write(&p, "1 2 3 4\n").unwrap();
        assert_eq!(read_text(&p).unwrap(), "1 2 3 4\n");
    }

    #[test]
    fn replaces_content_and_leaves_no_temporary() {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("sub/a.txt");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "two");
        let names: Vec<_> = std::fs::read_dir(p.parent().unwrap()).unwrap().collect();
        assert_eq!(names.len(), 1, "only the target remains");
    }
}
