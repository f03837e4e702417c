//! What the stream tests share: a tiny untrained predictor, and a stream run through it.

use burn::prelude::*;
use sgm_model::{Predictor, PredictorSettings, SgmConfig};
use sgm_predict::{StreamOptions, StreamStats, run};

/// The tiny model (T_obs 4, T' 2, K 3), untrained, seeded.
pub fn predictor() -> Predictor {
    #[allow(deprecated)]
    let device = Device::ndarray();
    device.seed(3);
    let config = SgmConfig::tiny().with_t_obs(4).with_t_pred(2);
    Predictor::new(
        config.init(&device),
        &config,
        &device,
        PredictorSettings::default(),
    )
}

/// `(stats, stdout, stderr)` of `input` streamed through a fresh [`predictor`].
pub fn go(input: &str, opts: &StreamOptions) -> (anyhow::Result<StreamStats>, String, String) {
    let (mut out, mut err) = (Vec::new(), Vec::new());
    let r = run(&mut predictor(), input.as_bytes(), &mut out, &mut err, opts);
    (
        r,
        String::from_utf8(out).unwrap(),
        String::from_utf8(err).unwrap(),
    )
}
