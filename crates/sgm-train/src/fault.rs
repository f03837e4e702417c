//! Fault injection for the crash tests: `SGM_FAULT=<point>:<n>[:<signal>]` makes the process
//! send itself `signal` (`kill`, the default: SIGKILL, which no handler can catch; `int`:
//! SIGINT; `term`: SIGTERM) the n-th time it reaches `point`. The points:
//!
//! ```text
//! step          after an optimiser step (the step counter already advanced)
//! checkpoint    a checkpoint directory half-staged: weights written, optimiser state and
//!               SHA256SUMS not yet (best/ and last/ both pass here)
//! swap          between the two renames that install a checkpoint (old parked, new not in)
//! epoch_end     an epoch's best/ and metrics.csv written, its last/ not yet
//! ```
//!
//! Unset (every normal run), a point costs one load of a cached value. This is how
//! `tests/crash.rs` kills a real `sgm-train` at moments a timer could not hit.

use std::sync::OnceLock;
use std::sync::atomic::{AtomicUsize, Ordering};

use signal_hook::consts::{SIGINT, SIGKILL, SIGTERM};

/// The environment variable that arms a fault.
pub const ENV: &str = "SGM_FAULT";

struct Fault {
    point: String,
    at: usize,
    signal: i32,
    hits: AtomicUsize,
}

fn armed() -> Option<&'static Fault> {
    static FAULT: OnceLock<Option<Fault>> = OnceLock::new();
    FAULT
        .get_or_init(|| {
            let spec = std::env::var(ENV).ok()?;
            let mut parts = spec.split(':');
            let point = parts.next()?.to_string();
            let at = parts.next()?.parse().ok()?;
            let signal = match parts.next().unwrap_or("kill") {
                "kill" => SIGKILL,
                "int" => SIGINT,
                "term" => SIGTERM,
                _ => return None,
            };
            Some(Fault {
                point,
                at,
                signal,
                hits: AtomicUsize::new(0),
            })
        })
        .as_ref()
}

/// Reaches `point`: raises the armed signal if this is its n-th hit.
pub fn point(name: &str) {
    let Some(f) = armed() else { return };
    if f.point == name && f.hits.fetch_add(1, Ordering::SeqCst) + 1 == f.at {
        let _ = signal_hook::low_level::raise(f.signal);
    }
}
