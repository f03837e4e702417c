//! Forward time of one Mamba mixer, prefix vs sequential scan.
//!
//! ```text
//! cargo run --release -p sgm-model --example block_time -- [b] [l] [d]
//! ```

use std::time::Instant;

use burn::prelude::*;
use burn::tensor::Distribution;
use sgm_model::{MambaConfig, ScanKind};

fn main() {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|s| s.parse().ok())
        .collect();
    let (b, l, d) = (
        args.first().copied().unwrap_or(352),
        args.get(1).copied().unwrap_or(16),
        args.get(2).copied().unwrap_or(64),
    );
    #[allow(deprecated)]
    let device = Device::ndarray();
    for scan in [ScanKind::Prefix, ScanKind::Sequential] {
        let block = MambaConfig::new(d).with_scan(scan).init(&device);
        let x = Tensor::<3>::random([b, l, d], Distribution::Normal(0.0, 1.0), &device);
        let _ = block.forward(x.clone()).into_data();
        let start = Instant::now();
        let _ = block.forward(x.clone()).into_data();
        let t = start.elapsed().as_secs_f64();
        let start = Instant::now();
        let _ = block.in_proj.forward(x).into_data();
        println!(
            "{scan:?} b={b} l={l} d={d}: mixer {:.1} ms (in_proj alone {:.1} ms)",
            t * 1e3,
            start.elapsed().as_secs_f64() * 1e3
        );
    }
}
