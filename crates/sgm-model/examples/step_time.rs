//! Wall time of one training step (forward + backward) and one eval forward, per component.
//!
//! ```text
//! cargo run --release -p sgm-model --example step_time -- [B] [N] [preset: cpu|sgm|paper]
//! ```

use std::time::Instant;

use burn::prelude::*;
use burn::tensor::Distribution;
use sgm_model::{LossConfig, SgmInput, total_loss};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let b: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(32);
    let n: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(11);
    let preset: sgm_model::Preset = args
        .get(3)
        .map_or(Ok(sgm_model::Preset::Cpu), |s| s.parse())
        .unwrap_or_else(|e| panic!("{e}"));
    let cfg = preset.config();
    #[allow(deprecated)]
    let device = Device::ndarray();
    for (label, cfg) in [
        ("full", cfg.clone()),
        ("minimal", cfg.clone().minimal()),
        (
            "no triplet",
            cfg.clone().edited(|c| c.triplet.enabled = false),
        ),
        (
            "no global",
            cfg.clone().edited(|c| c.global_scan.enabled = false),
        ),
    ] {
        let ad = device.clone().autodiff();
        ad.seed(1);
        let model = cfg.init(&ad);
        let x = Tensor::<4>::random([b, n, 20, 2], Distribution::Uniform(-5.0, 5.0), &ad);
        let mask = Tensor::<2>::ones([b, n], &ad).equal_elem(1.0);
        let run = || {
            let out = model.forward(SgmInput::new(x.clone().narrow(2, 0, 8), mask.clone()));
            let l = total_loss(
                out.trajectories,
                out.logits,
                out.community_loss,
                x.clone().narrow(2, 8, 12),
                mask.clone(),
                &LossConfig::new(),
            );
            let g = l.total.backward();
            drop(g);
        };
        run();
        let start = Instant::now();
        run();
        let train = start.elapsed().as_secs_f64();
        let m = model.valid();
        let xv = Tensor::<4>::random([b, n, 8, 2], Distribution::Uniform(-5.0, 5.0), &device);
        let mv = Tensor::<2>::ones([b, n], &device).equal_elem(1.0);
        let start = Instant::now();
        let out = m.forward(SgmInput::new(xv, mv));
        let _ = out.trajectories.into_data();
        let eval = start.elapsed().as_secs_f64();
        println!(
            "{label:<11} B={b} N={n}: train step {:.3} s, eval forward {:.3} s",
            train, eval
        );
    }
}
