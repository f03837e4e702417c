//! `cargo run -p load-checkpoint -- <model dir>`: print each demo pedestrian's most probable
//! future. Without an argument it saves a randomly initialised model first, to show the flow.

use std::path::PathBuf;

use anyhow::Result;

fn main() -> Result<()> {
    let dir = match std::env::args().nth(1) {
        Some(d) => PathBuf::from(d),
        None => {
            let dir = std::env::temp_dir().join("sgm-demo-model");
            #[allow(deprecated)]
            let device = burn::prelude::Device::ndarray();
            let config = sgm_model::SgmConfig::cpu();
            sgm_model::save_model(&dir, &config, &config.init(&device))?;
            println!(
                "(no model directory given: saved an untrained cpu-preset model to {})",
                dir.display()
            );
            dir
        }
    };
    for (i, f) in load_checkpoint::forecast(&dir, &load_checkpoint::demo_tracks())?
        .iter()
        .enumerate()
    {
        let end = f.path.last().copied().unwrap_or_default();
        println!(
            "agent {i}: most probable mode p = {:.3}, ends at ({:.2}, {:.2}) m",
            f.prob, end[0], end[1]
        );
    }
    Ok(())
}
