#!/usr/bin/env python3
"""Independent float64 reference of the Mamba-1 mixer (mamba_simple.py's math), for golden values.

Writes crates/sgm-model/tests/fixtures/mamba_golden.json: small random weights in PyTorch's
layout and names (in_proj.weight [2i, d], conv1d.weight [i, 1, k], x_proj.weight [r+2n, i],
dt_proj.weight [i, r], A_log [i, n], D [i], out_proj.weight [d, i]), an input x [b, l, d] and the
mixer's output y [b, l, d]. The Rust test `mamba::block::tests::matches_numpy_reference` loads it.

    python3 scripts/mamba_reference.py            # rewrites the fixture (seeded, deterministic)

The math is written from the Mamba paper (Gu & Dao 2023, Alg. 2) and mamba_simple.py's
forward, one step at a time, sharing no code with the Rust implementation.
"""
import json
import pathlib

import numpy as np

D_MODEL, D_STATE, D_CONV, EXPAND, DT_RANK = 4, 3, 4, 2, 2
BATCH, LENGTH = 2, 6
OUT = pathlib.Path(__file__).resolve().parent.parent / "crates/sgm-model/tests/fixtures/mamba_golden.json"


def silu(x):
    return x / (1.0 + np.exp(-x))


def softplus(x):
    # PyTorch's F.softplus with beta 1, threshold 20.
    return np.where(x > 20.0, x, np.log1p(np.exp(np.minimum(x, 20.0))))


def mamba_forward(w, x):
    b, l, d = x.shape
    i = EXPAND * d
    xz = x @ w["in_proj.weight"].T  # [b, l, 2i]
    x_in, z = xz[..., :i], xz[..., i:]
    # Causal depthwise conv: out[t] = bias + sum_j weight[j] * x_in[t - (k-1) + j].
    k = D_CONV
    conv = np.zeros_like(x_in)
    for t in range(l):
        acc = w["conv1d.bias"].copy() * np.ones((b, i))
        for j in range(k):
            src = t - (k - 1) + j
            if src >= 0:
                acc = acc + w["conv1d.weight"][:, 0, j] * x_in[:, src, :]
        conv[:, t, :] = acc
    u = silu(conv)
    dbc = u @ w["x_proj.weight"].T
    dt, bm, cm = dbc[..., :DT_RANK], dbc[..., DT_RANK:DT_RANK + D_STATE], dbc[..., DT_RANK + D_STATE:]
    delta = softplus(dt @ w["dt_proj.weight"].T + w["dt_proj.bias"])  # [b, l, i]
    a = -np.exp(w["A_log"])  # [i, n]
    h = np.zeros((b, i, D_STATE))
    y = np.zeros((b, l, i))
    for t in range(l):
        da = np.exp(delta[:, t, :, None] * a[None])
        dbu = delta[:, t, :, None] * bm[:, t, None, :] * u[:, t, :, None]
        h = da * h + dbu
        y[:, t, :] = np.einsum("bin,bn->bi", h, cm[:, t, :]) + w["D"] * u[:, t, :]
    y = y * silu(z)
    return y @ w["out_proj.weight"].T


def main():
    rng = np.random.default_rng(20261212)
    d, i, n, r, k = D_MODEL, EXPAND * D_MODEL, D_STATE, DT_RANK, D_CONV
    w = {
        "in_proj.weight": rng.normal(0, 0.5, (2 * i, d)),
        "conv1d.weight": rng.normal(0, 0.5, (i, 1, k)),
        "conv1d.bias": rng.normal(0, 0.1, (i,)),
        "x_proj.weight": rng.normal(0, 0.5, (r + 2 * n, i)),
        "dt_proj.weight": rng.normal(0, 0.5, (i, r)),
        "dt_proj.bias": rng.normal(-2.0, 0.5, (i,)),
        "A_log": np.log(np.tile(np.arange(1, n + 1, dtype=np.float64), (i, 1))) + rng.normal(0, 0.1, (i, n)),
        "D": rng.normal(1.0, 0.2, (i,)),
        "out_proj.weight": rng.normal(0, 0.5, (d, i)),
    }
    x = rng.normal(0, 1, (BATCH, LENGTH, d))
    # Round to f32 first so the Rust side starts from exactly these numbers.
    w = {key: v.astype(np.float32).astype(np.float64) for key, v in w.items()}
    x = x.astype(np.float32).astype(np.float64)
    y = mamba_forward(w, x)
    doc = {
        "config": {"d_model": d, "d_state": n, "d_conv": k, "expand": EXPAND, "dt_rank": r},
        "weights": {key: {"shape": list(v.shape), "data": v.ravel().tolist()} for key, v in w.items()},
        "x": {"shape": list(x.shape), "data": x.ravel().tolist()},
        "y": {"shape": list(y.shape), "data": y.ravel().tolist()},
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {OUT} (|y|max = {np.abs(y).max():.4f})")


if __name__ == "__main__":
    main()
