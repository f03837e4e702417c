//! The memory bound on a split's windows: a recording that would cut into more windows than memory
//! holds is refused with a clear error, before its windows are allocated.
//!
//! Windows overlap (at `skip` 1 every row is copied into up to T = T_obs + T_pred windows), so
//! their memory is about `rows × T × 8` bytes, not the size of the file: a long recording with a
//! large `t_obs` or `t_pred` can ask for hundreds of GiB. Each window's size is known before its
//! positions are copied ([`window_bytes`]), so the loader charges it to a [`WindowBudget`] first
//! and stops at the first window that does not fit; the memory held never exceeds the limit by
//! more than one window. The error names the file, the settings that set the size, the limit and
//! where the limit came from, with an estimate of the whole file's need extrapolated from the
//! window starts tried so far.
//!
//! The limit, per split (train, val and test each have their own):
//! - `SGM_MAX_WINDOW_MEMORY` when set (`8GiB`, `512 MiB`, `2G` = 2·10⁹ bytes, or plain bytes);
//! - otherwise half of the memory available when the split is loaded (the lower of the system's
//!   and the cgroup's), leaving the rest to the model, its batches and the other splits;
//! - 4 GiB when the system reports no memory figure.
//!
//! For scale (`sgm-data stats`, 2026-12-16): ETH/UCY's largest split, eth's training split
//! (2,785 windows, 29,809 agent-windows), holds 6.5 MiB of windows; SDD's training split 3.2 MiB;
//! the simulated crowd's (3,214 windows of 30 steps) 12.1 MiB.

use std::path::Path;

use bytesize::ByteSize;

use crate::error::{DataError, Result};
use crate::window::{AgentInfo, Window};

/// The environment variable that sets the window memory limit.
pub const MAX_WINDOW_MEMORY_ENV: &str = "SGM_MAX_WINDOW_MEMORY";

/// The limit when the system reports no memory figure: 4 GiB.
pub const FALLBACK_LIMIT: u64 = 4 << 30;

/// Bytes one window of `agents` agents over `steps` steps holds, heap included.
///
/// `scene` and `source` are the window's scene name and source path, which every window owns.
pub fn window_bytes(agents: usize, steps: usize, scene: &str, source: &str) -> u64 {
    let size = |n: usize| n as u64;
    let fixed = size(std::mem::size_of::<Window>() + scene.len() + source.len());
    let frames = size(steps) * size(std::mem::size_of::<i64>());
    let infos = size(agents) * size(std::mem::size_of::<AgentInfo>());
    let positions = size(agents) * size(steps) * size(std::mem::size_of::<[f32; 2]>());
    fixed + frames + infos + positions
}

/// Where a [`WindowBudget`]'s limit came from, for the error message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LimitOrigin {
    /// Set by `SGM_MAX_WINDOW_MEMORY`.
    Env,
    /// Half of the memory available at load time (bytes available).
    Available(u64),
    /// The system reports no memory figure.
    Fallback,
    /// Set in code ([`WindowBudget::with_limit`]).
    Explicit,
}

/// A byte allowance for the windows of one split.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WindowBudget {
    limit: u64,
    used: u64,
    origin: LimitOrigin,
}

impl WindowBudget {
    /// A budget of `limit` bytes.
    pub fn with_limit(limit: u64) -> Self {
        Self {
            limit,
            used: 0,
            origin: LimitOrigin::Explicit,
        }
    }

    /// A budget that never refuses (for tests and callers that bound memory themselves).
    pub fn unlimited() -> Self {
        Self::with_limit(u64::MAX)
    }

    /// The limit for a split loaded now: `SGM_MAX_WINDOW_MEMORY`, else half the available memory.
    ///
    /// # Errors
    /// An `SGM_MAX_WINDOW_MEMORY` that is not a byte size.
    pub fn from_env() -> Result<Self> {
        Self::from_setting(std::env::var(MAX_WINDOW_MEMORY_ENV).ok().as_deref())
    }

    /// [`WindowBudget::from_env`] with the variable's value passed in.
    pub fn from_setting(value: Option<&str>) -> Result<Self> {
        if let Some(text) = value {
            let limit = text.trim().parse::<ByteSize>().map_err(|e| {
                DataError::config(
                    MAX_WINDOW_MEMORY_ENV,
                    format!("`{text}` is not a byte size such as `8GiB` or `512 MiB`: {e}"),
                )
            })?;
            return Ok(Self {
                limit: limit.as_u64(),
                used: 0,
                origin: LimitOrigin::Env,
            });
        }
        Ok(match available_memory() {
            Some(available) => Self {
                limit: available / 2,
                used: 0,
                origin: LimitOrigin::Available(available),
            },
            None => Self {
                limit: FALLBACK_LIMIT,
                used: 0,
                origin: LimitOrigin::Fallback,
            },
        })
    }

    /// The limit in bytes.
    pub fn limit(&self) -> u64 {
        self.limit
    }

    /// Bytes charged so far.
    pub fn used(&self) -> u64 {
        self.used
    }

    /// Charges `bytes` if they fit; `false` (and nothing charged) if they do not.
    pub fn try_charge(&mut self, bytes: u64) -> bool {
        match self.used.checked_add(bytes) {
            Some(total) if total <= self.limit => {
                self.used = total;
                true
            }
            _ => false,
        }
    }

    /// Charges one window of `agents` agents and `bytes` bytes of `file`, recording it in `usage`;
    /// the [`DataError::TooLarge`] of [`WindowBudget::exceeded`] if it does not fit (`settings`
    /// is only formatted then).
    pub(crate) fn charge_window(
        &mut self,
        file: &Path,
        usage: &mut FileUsage,
        agents: usize,
        bytes: u64,
        settings: impl FnOnce() -> String,
    ) -> Result<()> {
        if !self.try_charge(bytes) {
            return Err(self.exceeded(file, *usage, settings()));
        }
        usage.windows += 1;
        usage.agent_windows += agents;
        usage.bytes += bytes;
        Ok(())
    }

    /// The error for windows of `file` that do not fit.
    ///
    /// `usage` is what the file's windows charged before the refused one and how many window
    /// starts were tried, which extrapolates the file's need; `settings` names the window
    /// settings that set the size (e.g. `T = 20 steps, skip 1`).
    pub(crate) fn exceeded(&self, file: &Path, usage: FileUsage, settings: String) -> DataError {
        let FileUsage {
            windows,
            agent_windows,
            bytes,
            tried,
            starts,
        } = usage;
        let estimate = if tried > 0 && starts > tried {
            (bytes as f64 / tried as f64 * starts as f64) as u64
        } else {
            bytes
        };
        let origin = match self.origin {
            LimitOrigin::Env => format!("set by {MAX_WINDOW_MEMORY_ENV}"),
            LimitOrigin::Available(a) => format!(
                "half of the {} available; set {MAX_WINDOW_MEMORY_ENV} to change it",
                ByteSize(a).display().iec()
            ),
            LimitOrigin::Fallback => format!(
                "the system reports no memory figure; set {MAX_WINDOW_MEMORY_ENV} to change it"
            ),
            LimitOrigin::Explicit => "set by the caller".to_string(),
        };
        DataError::TooLarge {
            file: file.to_path_buf(),
            detail: format!(
                "its windows would need about {} ({windows} windows with {agent_windows} \
                 agent-windows fit in the first {tried} of {starts} window starts, {settings}), on \
                 top of {} already loaded for this split, and the window memory limit is {} \
                 ({origin}); raise `skip` or `min_agents`, shorten t_obs/t_pred, or split the \
                 recording",
                ByteSize(estimate).display().iec(),
                ByteSize(self.used - bytes).display().iec(),
                ByteSize(self.limit).display().iec(),
            ),
        }
    }
}

/// What one file's windows charged before one was refused.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct FileUsage {
    /// Windows kept.
    pub windows: usize,
    /// Agents summed over those windows.
    pub agent_windows: usize,
    /// Bytes charged for them.
    pub bytes: u64,
    /// Window starts tried, the refused one included.
    pub tried: usize,
    /// Window starts in the file.
    pub starts: usize,
}

/// Bytes available now: the lower of the system's and the cgroup's figure, `None` if unknown.
fn available_memory() -> Option<u64> {
    let mut sys = sysinfo::System::new();
    sys.refresh_memory();
    let system = Some(sys.available_memory()).filter(|&b| b > 0);
    let cgroup = sys
        .cgroup_limits()
        .map(|c| c.free_memory)
        .filter(|&b| b > 0);
    match (system, cgroup) {
        (Some(s), Some(c)) => Some(s.min(c)),
        (s, c) => s.or(c),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_setting_parses_binary_and_decimal_units_and_refuses_garbage() {
        let b = WindowBudget::from_setting(Some("8GiB")).unwrap();
        assert_eq!((b.limit(), b.origin), (8 << 30, LimitOrigin::Env));
        assert_eq!(
            WindowBudget::from_setting(Some(" 512 MiB "))
                .unwrap()
                .limit(),
            512 << 20
        );
        assert_eq!(
            WindowBudget::from_setting(Some("2G")).unwrap().limit(),
            2_000_000_000
        );
        assert_eq!(
            WindowBudget::from_setting(Some("123")).unwrap().limit(),
            123
        );
        for bad in ["", "lots", "-1G", "1e3"] {
            let e = WindowBudget::from_setting(Some(bad))
                .unwrap_err()
                .to_string();
            assert!(
                e.contains(MAX_WINDOW_MEMORY_ENV) && e.contains("byte size"),
                "{bad}: {e}"
            );
        }
    }

    #[test]
    fn without_the_setting_the_limit_is_half_the_available_memory() {
        let b = WindowBudget::from_setting(None).unwrap();
        match b.origin {
            LimitOrigin::Available(a) => {
                assert!(a > 0);
                assert_eq!(b.limit(), a / 2);
            }
            LimitOrigin::Fallback => assert_eq!(b.limit(), FALLBACK_LIMIT),
            ref o => panic!("unexpected origin {o:?}"),
        }
    }

    #[test]
    fn charges_add_up_to_the_limit_and_no_further() {
        let mut b = WindowBudget::with_limit(100);
        assert!(b.try_charge(60));
        assert!(!b.try_charge(41), "60 + 41 > 100");
        assert_eq!(b.used(), 60, "a refused charge charges nothing");
        assert!(b.try_charge(40));
        assert!(!b.try_charge(1));
        let mut u = WindowBudget::unlimited();
        assert!(u.try_charge(u64::MAX));
        assert!(!u.try_charge(1), "overflow is a refusal, not a wrap");
    }

    #[test]
    fn window_bytes_counts_the_positions_of_every_agent_and_step() {
        let base = window_bytes(0, 0, "", "");
        assert_eq!(base, std::mem::size_of::<Window>() as u64);
        let w = window_bytes(3, 20, "hotel", "a/b.txt");
        assert_eq!(
            w - base,
            (5 + 7 + 20 * 8 + 3 * std::mem::size_of::<AgentInfo>() + 3 * 20 * 8) as u64
        );
        // No overflow at absurd sizes.
        assert!(window_bytes(1 << 20, 1 << 20, "", "") > 1 << 40);
    }
}
