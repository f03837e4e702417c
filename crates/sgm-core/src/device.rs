//! Backend selection by name, for the command-line tools.
//!
//! `cpu`, the default, is NdArray where the binary has it, else Flex; the environment variable
//! `SGM_CPU_BACKEND` (`ndarray` or `flex`) picks the other. With each Mamba mixer of a forward
//! as one host pass the two are about as fast (docs/results/performance.md), and the shipped
//! models' tables were measured on NdArray: Flex's other rounding flips a few near-tied
//! choices of the model and moves some scores in the third decimal. The binaries build NdArray;
//! `flex`, `wgpu` (GPUs, or lavapipe on a CPU) and `cuda` (NVIDIA) are cargo features.

use anyhow::{Result, bail};
use burn::prelude::*;

/// Names `--device` accepts.
pub const DEVICE_NAMES: [&str; 5] = ["cpu", "ndarray", "flex", "wgpu", "cuda"];

/// The default `--device`.
pub const DEFAULT_DEVICE: &str = "cpu";

/// The backend `cpu` stands for: `SGM_CPU_BACKEND` where it is set, else ndarray where this
/// binary was built with it, else flex.
pub fn cpu_backend() -> Result<String> {
    match std::env::var("SGM_CPU_BACKEND") {
        Ok(name) if name == "ndarray" || name == "flex" => Ok(name),
        Ok(other) => bail!("SGM_CPU_BACKEND={other}: expected ndarray or flex"),
        Err(_) if cfg!(feature = "ndarray") => Ok("ndarray".into()),
        Err(_) => Ok("flex".into()),
    }
}

/// `name` as the tools print it: `cpu` with the backend it stands for, e.g. `cpu (ndarray)`.
pub fn device_label(name: &str) -> Result<String> {
    Ok(match name {
        "cpu" => format!("cpu ({})", cpu_backend()?),
        other => other.to_string(),
    })
}

/// The device called `name`, or an error saying which feature builds it.
pub fn device(name: &str) -> Result<Device> {
    match name {
        "cpu" => device(&cpu_backend()?),
        "ndarray" => ndarray(),
        "flex" => flex(),
        "wgpu" => wgpu(),
        "cuda" => cuda(),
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
    bail!(
        "--device flex (or SGM_CPU_BACKEND=flex): this binary was built without Burn's flex backend; rebuild with `--features flex`"
    )
}

#[cfg(feature = "wgpu")]
fn wgpu() -> Result<Device> {
    Ok(Device::wgpu(DeviceKind::DefaultDevice))
}

#[cfg(not(feature = "wgpu"))]
fn wgpu() -> Result<Device> {
    bail!("--device wgpu: rebuild with `--features wgpu`")
}

#[cfg(feature = "cuda")]
fn cuda() -> Result<Device> {
    Ok(Device::cuda(0))
}

#[cfg(not(feature = "cuda"))]
fn cuda() -> Result<Device> {
    bail!("--device cuda: rebuild with `--features cuda`")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_name_is_a_device_or_says_which_feature_builds_it() {
        for name in DEVICE_NAMES {
            if let Err(e) = device(name) {
                let msg = format!("{e:#}");
                assert!(
                    msg.contains("--features") || msg.contains("feature"),
                    "{name}: {msg}"
                );
            }
        }
        let e = device("tpu").unwrap_err().to_string();
        assert!(e.contains("expected one of cpu, ndarray"), "{e}");
    }
}
