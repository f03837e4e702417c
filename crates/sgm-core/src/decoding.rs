//! The decoding rules that choose each agent's most probable mode among its K (none in the
//! paper), applied in a fixed order to any [`Forecaster`]:
//!
//! ```text
//! forecaster ─► top mode (crate::top_mode: least expected ADE, optional)
//!            ─► scene modes (crate::scene_modes: no two most probable modes collide, optional)
//! ```
//!
//! The per-agent rule goes first, so that the scene rule starts from each agent's best point
//! forecast and bends it only to avoid a collision. Both keep every agent's K paths and
//! probabilities, so minADE_K / minFDE_K are those of the forecaster alone. A table scored with
//! rules also gets a CVM-S row with the same rules ([`Decoding::cvm_s`]), so that what a rule
//! buys the model is read against what it buys a baseline.

use anyhow::Result;
use sgm_data::Window;

use crate::baselines::ConstantVelocity;
use crate::forecast::{Forecaster, WindowForecast};
use crate::scene_modes::{self, SceneModesConfig};
use crate::top_mode::{self, TopModeConfig};

/// Which rules to apply. Default: none (each agent's own most probable mode, as the paper).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Decoding {
    /// The minimum-risk most probable mode. Default `None`.
    pub top_mode: Option<TopModeConfig>,
    /// Scene-consistent most probable modes. Default `None`.
    pub scene_modes: Option<SceneModesConfig>,
}

impl Decoding {
    /// Whether any rule is on.
    pub fn any(&self) -> bool {
        self.top_mode.is_some() || self.scene_modes.is_some()
    }

    /// The rules' names as a table row's suffix, in order (`" + min-risk + scene modes"`;
    /// empty where none is on).
    pub fn suffix(&self) -> String {
        let mut s = String::new();
        if self.top_mode.is_some() {
            s.push_str(" + min-risk");
        }
        if self.scene_modes.is_some() {
            s.push_str(" + scene modes");
        }
        s
    }

    /// Applies the rules, in order, to one window's forecast.
    pub fn apply(&self, window: &Window, forecast: &mut WindowForecast) {
        if let Some(rule) = &self.top_mode {
            top_mode::apply(window, forecast, rule);
        }
        if let Some(rule) = &self.scene_modes {
            scene_modes::apply(window, forecast, rule);
        }
    }

    /// Applies the rules, in order, to the live predictor's forecasts of one frame, with
    /// `history` the tracks they were forecast from ([`sgm_model::Predictor::history`]).
    pub fn apply_to_frame(
        &self,
        people: &mut [sgm_model::predictor::Forecast],
        history: &[(i64, Vec<[f64; 2]>)],
    ) {
        if let Some(rule) = &self.top_mode {
            top_mode::apply_to_frame(people, history, rule);
        }
        if let Some(rule) = &self.scene_modes {
            scene_modes::apply_to_frame(people, rule);
        }
    }

    /// `f` with the rules applied to its forecasts (`f` itself where no rule is on).
    pub fn wrap(&self, f: Box<dyn Forecaster>) -> Box<dyn Forecaster> {
        if self.any() {
            Box::new(Decoded {
                inner: f,
                rules: *self,
            })
        } else {
            f
        }
    }

    /// CVM-S (`k` headings drawn from `seed`) with the same rules, the baseline row printed
    /// beside a model scored with them; `None` where no rule is on.
    pub fn cvm_s(&self, k: usize, seed: u64) -> Option<Box<dyn Forecaster>> {
        self.any()
            .then(|| self.wrap(Box::new(ConstantVelocity::cvm_s(k, seed))))
    }
}

/// A forecaster with the rules applied to its forecasts; its name says which.
struct Decoded {
    inner: Box<dyn Forecaster>,
    rules: Decoding,
}

impl Forecaster for Decoded {
    fn name(&self) -> String {
        self.inner.name() + &self.rules.suffix()
    }

    fn forecast(&mut self, windows: &[Window]) -> Result<Vec<WindowForecast>> {
        let mut out = self.inner.forecast(windows)?;
        for (w, f) in windows.iter().zip(&mut out) {
            self.rules.apply(w, f);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rules_wrap_in_order_and_name_the_cvm_s_row() {
        let none = Decoding::default();
        assert!(!none.any() && none.cvm_s(20, 0).is_none());
        let both = Decoding {
            top_mode: Some(TopModeConfig::default()),
            scene_modes: Some(SceneModesConfig::default()),
        };
        let name = both.cvm_s(20, 0).map(|f| f.name());
        assert_eq!(
            name.as_deref(),
            Some("CVM-S (K=20) + min-risk + scene modes")
        );
        let scene = Decoding {
            scene_modes: Some(SceneModesConfig::default()),
            ..none
        };
        let f = scene.wrap(Box::new(ConstantVelocity::new()));
        assert_eq!(f.name(), "CVM + scene modes");
    }
}
