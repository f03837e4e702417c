//! Mixed precision: the Mamba mixers' projections in f16, everything else in f32.
//!
//! Not in the paper, which does not say how it trains. This follows what the reference Mamba
//! (mamba_ssm) does under PyTorch autocast: the linear and conv projections of each mixer run in
//! half precision, while the selective scan (`exp(Δ·A)`, the state recurrence, `A_log`, `D`)
//! stays in f32, and so does everything that takes logs, softmaxes over masked slots or divides
//! by small sums (the interaction graph, community assignments, MinCut, the losses). Those parts
//! use constants such as −1e9 and 1e-12 that f16 cannot hold; keeping them in f32 keeps their
//! f32 meaning. [`half_mixers`] makes the working copy; [`MambaBlock`](crate::MambaBlock)
//! casts its input to its projections' type and its output back, so a model with f32 weights
//! is untouched by any of this.
//!
//! ```text
//! x (f32) ─cast→ in_proj, conv1d, x_proj, dt_proj (f16) ─cast→ scan with A, D (f32)
//!        ─cast→ · silu(z) → out_proj (f16) ─cast→ (f32)
//! ```

use burn::module::{Module, ModuleMapper, Param};
use burn::prelude::*;
use burn::tensor::FloatDType;

use crate::Sgm;

/// The fields of [`MambaBlock`](crate::MambaBlock) that [`half_mixers`] casts.
pub const HALF_FIELDS: [&str; 5] = ["in_proj", "conv1d", "x_proj", "dt_proj", "out_proj"];

struct HalfMixers {
    /// Nesting depth inside a cast field (0: outside).
    depth: usize,
    dtype: FloatDType,
}

impl ModuleMapper for HalfMixers {
    fn enter_module(&mut self, name: &str, container_type: &str) {
        if self.depth > 0 || (container_type == "Struct:MambaBlock" && HALF_FIELDS.contains(&name))
        {
            self.depth += 1;
        }
    }

    fn exit_module(&mut self, _: &str, _: &str) {
        self.depth = self.depth.saturating_sub(1);
    }

    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        if self.depth == 0 {
            return param;
        }
        let dtype = self.dtype;
        param.map(|t| t.cast(dtype))
    }
}

/// `model` with every Mamba mixer's projections cast to `dtype` (f16 for mixed precision, f32
/// to undo it). On an autodiff device the casts are part of the graph, so gradients flow back
/// to the f32 weights of `model`: train the original, run the copy.
pub fn cast_mixers(model: Sgm, dtype: FloatDType) -> Sgm {
    model.map(&mut HalfMixers { depth: 0, dtype })
}

/// [`cast_mixers`] to f16.
pub fn half_mixers(model: Sgm) -> Sgm {
    cast_mixers(model, FloatDType::F16)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::SgmConfig;
    use crate::mamba::scan::tests::device;
    use burn::module::ModuleVisitor;

    /// Walks a model with the mapper's enter/exit rule and records, for every float parameter,
    /// its path and whether the mapper would cast it. (The cast itself needs a backend with
    /// f16; sgm-train's wgpu tests run it.)
    struct Selection {
        rule: HalfMixers,
        path: Vec<String>,
        seen: Vec<(String, bool)>,
    }

    impl ModuleVisitor for Selection {
        fn enter_module(&mut self, name: &str, container_type: &str) {
            self.rule.enter_module(name, container_type);
            self.path.push(name.into());
        }
        fn exit_module(&mut self, name: &str, container_type: &str) {
            self.rule.exit_module(name, container_type);
            self.path.pop();
        }
        fn visit_float<const D: usize>(&mut self, _: &Param<Tensor<D>>) {
            self.seen.push((self.path.join("."), self.rule.depth > 0));
        }
    }

    #[test]
    fn selects_the_projections_of_every_mixer_and_nothing_else() {
        let model = SgmConfig::tiny().init(&device());
        let mut v = Selection {
            rule: HalfMixers {
                depth: 0,
                dtype: FloatDType::F16,
            },
            path: Vec::new(),
            seen: Vec::new(),
        };
        model.visit(&mut v);
        let is_projection = |p: &str| {
            let parts: Vec<&str> = p.split('.').collect();
            parts.len() >= 2 && HALF_FIELDS.contains(&parts[parts.len() - 2])
        };
        let mixers = v.seen.iter().filter(|(p, _)| p.ends_with(".a_log")).count();
        // Three triplet branches of one Cycle Mamba layer each, the global scan and the
        // neighbourhood scan.
        assert_eq!(mixers, 3 + 1 + 1);
        for (path, cast) in &v.seen {
            assert_eq!(*cast, is_projection(path), "{path}");
        }
        // in_proj, x_proj and out_proj weights, dt_proj and conv1d weight + bias.
        let cast = v.seen.iter().filter(|(_, c)| *c).count();
        assert_eq!(cast, 7 * mixers);
    }
}
