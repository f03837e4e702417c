//! Parameter counts of the presets, per component, next to the paper's 1.55M.
//!
//! ```text
//! cargo run --release -p sgm-model --example params
//! ```

use burn::prelude::*;
use sgm_model::{Sgm, SgmConfig};

fn count<M: Module>(m: &Option<M>) -> usize {
    m.as_ref().map_or(0, Module::num_params)
}

fn row(name: &str, model: &Sgm) {
    let triplet = model.triplet.as_ref();
    let mamba_per_block = triplet
        .map(|t| t.temporal.layers[0].mixer.num_params())
        .or_else(|| {
            model
                .global_scan
                .as_ref()
                .map(|g| g.layer.mixer.num_params())
        })
        .unwrap_or(0);
    println!(
        "| {name:<22} | {:>9} | {:>9} | {:>9} | {:>9} | {:>9} | {:>9} | {:>10} |",
        model.embed.num_params(),
        count(&model.community),
        count(&model.triplet) + count(&model.gate),
        count(&model.global_scan),
        model.decoder.num_params(),
        mamba_per_block,
        model.num_params(),
    );
}

fn main() {
    #[allow(deprecated)]
    let device = Device::ndarray();
    println!(
        "| {:<22} | {:>9} | {:>9} | {:>9} | {:>9} | {:>9} | {:>9} | {:>10} |",
        "preset", "embed", "community", "triplet", "global", "decoder", "1 mixer", "total"
    );
    println!("|{}|", ["---"; 8].join("|"));
    for (name, cfg) in [
        ("paper (d 256)", SgmConfig::paper()),
        ("sgm (d 256)", SgmConfig::new()),
        ("cpu (d 64)", SgmConfig::cpu()),
        ("paper, minimal", SgmConfig::paper().minimal()),
        (
            "paper, w/o triplet",
            SgmConfig::paper().edited(|c| c.triplet.enabled = false),
        ),
        (
            "paper, K = 1",
            SgmConfig::paper().edited(|c| c.decoder.modes = 1),
        ),
    ] {
        row(name, &cfg.init(&device));
    }
    println!("\nThe paper states 1.55M parameters for its base configuration (Sec. IV-B).");
}
