//! The selective scan of Mamba-1 (paper Eqs. 1-2, Gu & Dao 2023 Alg. 2).
//!
//! ```text
//! Ā_t = exp(Δ_t ⊗ A)            [b, l, i, n]   (zero-order hold)
//! B̄_t x_t = (Δ_t ⊙ x_t) ⊗ B_t   [b, l, i, n]   (Euler, as the reference CUDA kernel)
//! h_t = Ā_t ⊙ h_{t-1} + B̄_t x_t
//! y_t = ⟨h_t, C_t⟩_n + D ⊙ x_t   [b, l, i]
//! ```
//!
//! [`selective_scan`] evaluates the recurrence as a Hillis–Steele prefix scan over the
//! associative pair `(a, u) ∘ (a', u') = (a·a', a'·u + u')`: ⌈log₂ l⌉ whole-tensor steps instead
//! of l small ones, stable because it only multiplies decays in (0, 1]; it suits devices where
//! launches cost more than memory. [`selective_scan_naive`] is the literal per-step loop: the
//! reference the tests compare against, and the faster one on CPU backends (measured with
//! `cargo run --release -p sgm-model --example block_time -- 352 16 64`: 129 ms vs 1,400 ms on
//! ndarray).
//!
//! Dimension legend: b batch, l length, i channels (d_inner), n state size.

use burn::prelude::*;

/// Inputs of a selective scan, all on one device.
#[derive(Debug, Clone)]
pub struct ScanInput {
    /// Input sequence `x`, `[b, l, i]`.
    pub x_bli: Tensor<3>,
    /// Step sizes Δ (already through softplus), `[b, l, i]`.
    pub delta_bli: Tensor<3>,
    /// State matrix A = −exp(A_log) (diagonal per channel), `[i, n]`.
    pub a_in: Tensor<2>,
    /// Input-dependent B, `[b, l, n]`.
    pub b_bln: Tensor<3>,
    /// Input-dependent C, `[b, l, n]`.
    pub c_bln: Tensor<3>,
    /// Skip D, `[i]`.
    pub d_i: Tensor<1>,
    /// State before the first step, `[b, i, n]`; zeros when `None`.
    pub h0_bin: Option<Tensor<3>>,
}

impl ScanInput {
    /// `[b, l, i, n]`, after checking every input's shape against them.
    pub fn dims(&self) -> [usize; 4] {
        let [b, l, i] = self.x_bli.dims();
        let n = self.a_in.dims()[1];
        assert_shape!(self.delta_bli, [b, l, i]);
        assert_shape!(self.a_in, [i, n]);
        assert_shape!(self.b_bln, [b, l, n]);
        assert_shape!(self.c_bln, [b, l, n]);
        assert_shape!(self.d_i, [i]);
        if let Some(h0) = &self.h0_bin {
            assert_shape!(h0, [b, i, n]);
        }
        [b, l, i, n]
    }

    /// Discretised decay `Ā` and input `B̄x`, both `[b, l, i, n]`.
    fn discretize(&self) -> (Tensor<4>, Tensor<4>) {
        let [_, _, i, n] = self.dims();
        let delta = self.delta_bli.clone().unsqueeze_dim::<4>(3); // [b, l, i, 1]
        let a_bar = (delta.clone() * self.a_in.clone().reshape([1, 1, i, n])).exp();
        let bx = delta
            * self.x_bli.clone().unsqueeze_dim::<4>(3)
            * self.b_bln.clone().unsqueeze_dim::<4>(2);
        (a_bar, bx)
    }

    /// `y_t = ⟨h_t, C_t⟩ + D x_t` from all states `[b, l, i, n]`.
    fn readout(&self, h_blin: Tensor<4>) -> Tensor<3> {
        let [b, l, i] = self.x_bli.dims();
        let y = (h_blin * self.c_bln.clone().unsqueeze_dim::<4>(2))
            .sum_dim(3)
            .reshape([b, l, i]);
        y + self.x_bli.clone() * self.d_i.clone().reshape([1, 1, i])
    }
}

/// Output of a scan: `y` `[b, l, i]` and the state after the last step `[b, i, n]`.
#[derive(Debug, Clone)]
pub struct ScanOutput {
    /// Outputs `[b, l, i]`.
    pub y_bli: Tensor<3>,
    /// Final state `[b, i, n]`.
    pub h_bin: Tensor<3>,
}

/// Selective scan by a parallel (Hillis–Steele) prefix over time.
///
/// # Shapes
/// See [`ScanInput`]; returns `y` `[b, l, i]` and the last state `[b, i, n]`.
pub fn selective_scan(input: ScanInput) -> ScanOutput {
    let [b, l, i, n] = input.dims();
    let device = input.x_bli.device();
    let (mut a, mut u) = input.discretize();
    if let Some(h0) = input.h0_bin.clone() {
        // Fold the initial state into the first input: u_0 ← Ā_0 h_0 + u_0.
        let first =
            a.clone().narrow(1, 0, 1) * h0.unsqueeze_dim::<4>(1) + u.clone().narrow(1, 0, 1);
        u = if l > 1 {
            Tensor::cat(vec![first, u.narrow(1, 1, l - 1)], 1)
        } else {
            first
        };
    }
    let mut offset = 1;
    while offset < l {
        // Combine every position t ≥ offset with the prefix ending at t − offset.
        let keep = l - offset;
        let a_prev = Tensor::cat(
            vec![
                Tensor::ones([b, offset, i, n], &device),
                a.clone().narrow(1, 0, keep),
            ],
            1,
        );
        let u_prev = Tensor::cat(
            vec![
                Tensor::zeros([b, offset, i, n], &device),
                u.clone().narrow(1, 0, keep),
            ],
            1,
        );
        u = a.clone() * u_prev + u;
        a = a * a_prev;
        offset *= 2;
    }
    let h_bin = u.clone().narrow(1, l - 1, 1).reshape([b, i, n]);
    ScanOutput {
        y_bli: input.readout(u),
        h_bin,
    }
}

/// The literal recurrence, one step at a time: the reference for [`selective_scan`], and on
/// CPU backends the faster of the two (it touches each `[b, i, n]` state once per step instead
/// of materialising `[b, l, i, n]` tensors).
///
/// # Shapes
/// See [`ScanInput`]; returns `y` `[b, l, i]` and the last state `[b, i, n]`.
pub fn selective_scan_naive(input: ScanInput) -> ScanOutput {
    let [b, l, i, n] = input.dims();
    let a_1in = input.a_in.clone().reshape([1, i, n]);
    let d_1i = input.d_i.clone().reshape([1, i]);
    let mut h = input
        .h0_bin
        .clone()
        .unwrap_or_else(|| Tensor::zeros([b, i, n], &input.x_bli.device()));
    let mut ys = Vec::with_capacity(l);
    for t in 0..l {
        let x_t = input.x_bli.clone().narrow(1, t, 1).reshape([b, i]);
        let delta_t = input.delta_bli.clone().narrow(1, t, 1).reshape([b, i, 1]);
        let b_t = input.b_bln.clone().narrow(1, t, 1).reshape([b, 1, n]);
        let c_t = input.c_bln.clone().narrow(1, t, 1).reshape([b, 1, n]);
        let decay = (delta_t.clone() * a_1in.clone()).exp(); // [b, i, n]
        let drive = delta_t * x_t.clone().reshape([b, i, 1]) * b_t;
        h = decay * h + drive;
        let y_t = (h.clone() * c_t).sum_dim(2).reshape([b, i]) + x_t * d_1i.clone();
        ys.push(y_t);
    }
    ScanOutput {
        y_bli: Tensor::stack::<3>(ys, 1),
        h_bin: h,
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use burn::tensor::{Distribution, Tolerance};

    pub(crate) fn device() -> Device {
        #[allow(deprecated)]
        let device = Device::ndarray();
        device
    }

    pub(crate) fn random_input(
        b: usize,
        l: usize,
        i: usize,
        n: usize,
        h0: bool,
        device: &Device,
    ) -> ScanInput {
        device.seed(7);
        let u = |lo: f64, hi: f64| Distribution::Uniform(lo, hi);
        ScanInput {
            x_bli: Tensor::random([b, l, i], Distribution::Normal(0.0, 1.0), device),
            delta_bli: Tensor::random([b, l, i], u(0.001, 0.5), device),
            a_in: Tensor::random([i, n], u(-4.0, -0.1), device),
            b_bln: Tensor::random([b, l, n], Distribution::Normal(0.0, 1.0), device),
            c_bln: Tensor::random([b, l, n], Distribution::Normal(0.0, 1.0), device),
            d_i: Tensor::random([i], Distribution::Normal(0.0, 1.0), device),
            h0_bin: h0.then(|| Tensor::random([b, i, n], Distribution::Normal(0.0, 1.0), device)),
        }
    }

    #[test]
    fn prefix_scan_equals_naive_recurrence() {
        let device = device();
        // Lengths around powers of two exercise every partial combine.
        for (l, h0) in [
            (1, false),
            (2, true),
            (3, false),
            (7, true),
            (8, false),
            (17, true),
        ] {
            let input = random_input(2, l, 5, 3, h0, &device);
            let fast = selective_scan(input.clone());
            let slow = selective_scan_naive(input);
            fast.y_bli
                .into_data()
                .assert_approx_eq::<f32>(&slow.y_bli.into_data(), Tolerance::rel_abs(1e-5, 1e-5));
            fast.h_bin
                .into_data()
                .assert_approx_eq::<f32>(&slow.h_bin.into_data(), Tolerance::rel_abs(1e-5, 1e-5));
        }
    }

    #[test]
    fn naive_recurrence_matches_hand_computation() {
        // One channel, one state: h1 = Δx·B, h2 = e^{ΔA}h1 + Δx·B, y = C h + D x.
        let device = device();
        let t3 =
            |v: Vec<f32>, s: [usize; 3]| Tensor::<3>::from_data(TensorData::new(v, s), &device);
        let input = ScanInput {
            x_bli: t3(vec![1.0, 2.0], [1, 2, 1]),
            delta_bli: t3(vec![0.5, 0.25], [1, 2, 1]),
            a_in: Tensor::from_data(TensorData::new(vec![-1.0f32], [1, 1]), &device),
            b_bln: t3(vec![2.0, 1.0], [1, 2, 1]),
            c_bln: t3(vec![1.0, 3.0], [1, 2, 1]),
            d_i: Tensor::from_data(TensorData::new(vec![0.5f32], [1]), &device),
            h0_bin: None,
        };
        let h1 = 0.5 * 1.0 * 2.0;
        let h2 = (-0.25f32).exp() * h1 + 0.25 * 2.0 * 1.0;
        let expected = [h1 + 0.5, 3.0 * h2 + 1.0];
        let y: Vec<f32> = selective_scan_naive(input)
            .y_bli
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        for (got, want) in y.iter().zip(expected) {
            assert!((got - want).abs() < 1e-6, "{got} vs {want}");
        }
    }
}
