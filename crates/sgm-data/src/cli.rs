//! What every sgm binary (`sgm-data`, `sgm-train`, `sgm-eval`, `sgm-sim`) does with its result.

use std::process::ExitCode;

/// Success, or the error as one `error: a: b: c` line (the cause chain, as anyhow's `{:#}`) on
/// stderr and a failure status.
///
/// No stack backtrace, even under `RUST_BACKTRACE=1`: these are the user's errors (a bad file, a
/// stopped run), not the program's; a panic still prints its backtrace.
pub fn exit_code(result: anyhow::Result<()>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
