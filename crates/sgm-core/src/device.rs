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
        "ndarray" => ndarray(),
        "flex" => flex(),
        "wgpu" => wgpu(),
        other => bail!(
            "--device {other}: expected one of {}",
            DEVICE_NAMES.join(", ")
        ),
    }
}

#[cfg(feature = "ndarray")]
fn ndarray() -> Result<Device> {
    #[allow(deprecated)]
    Ok(Device::ndarray())
}

#[cfg(not(feature = "ndarray"))]
fn ndarray() -> Result<Device> {
    bail!("--device ndarray: this binary was built without the `ndarray` feature")
}

#[cfg(feature = "flex")]
fn flex() -> Result<Device> {
    Ok(Device::flex())
}

#[cfg(not(feature = "flex"))]
fn flex() -> Result<Device> {
    bail!("--device flex: rebuild with `--features flex`")
}

#[cfg(feature = "wgpu")]
fn wgpu() -> Result<Device> {
    Ok(Device::wgpu(DeviceKind::DefaultDevice))
}

#[cfg(not(feature = "wgpu"))]
fn wgpu() -> Result<Device> {
    bail!("--device wgpu: rebuild with `--features wgpu`")
}
