//! Backend selection by name, for the command-line tools.
//!
//! `ndarray` is the CI default; `flex` (pure Rust, usually faster on CPU) and `wgpu` (GPUs,
//! or lavapipe on a CPU) are cargo features of the binaries.

use anyhow::{Result, bail};
use burn::prelude::*;

/// Names `--device` accepts.
pub const DEVICE_NAMES: [&str; 3] = ["ndarray", "flex", "wgpu"];

/// The device called `name`, or an error saying which feature builds it.
pub fn device(name: &str) -> Result<Device> {
    match name {
        "ndarray" => {
            #[cfg(feature = "ndarray")]
            {
                #[allow(deprecated)]
                return Ok(Device::ndarray());
            }
            #[cfg(not(feature = "ndarray"))]
            bail!("--device ndarray: this binary was built without the `ndarray` feature")
        }
        "flex" => {
            #[cfg(feature = "flex")]
            {
                return Ok(Device::flex());
            }
            #[cfg(not(feature = "flex"))]
            bail!("--device flex: rebuild with `--features flex`")
        }
        "wgpu" => {
            #[cfg(feature = "wgpu")]
            {
                return Ok(Device::wgpu(DeviceKind::DefaultDevice));
            }
            #[cfg(not(feature = "wgpu"))]
            bail!("--device wgpu: rebuild with `--features wgpu`")
        }
        other => bail!(
            "--device {other}: expected one of {}",
            DEVICE_NAMES.join(", ")
        ),
    }
}
