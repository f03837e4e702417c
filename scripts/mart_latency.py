#!/usr/bin/env python3
"""MART's forward latency on the CPU, timed the way the latency bench times sgm.

MART (Lee et al., ECCV 2024, https://github.com/gist-ailab/MART) is the strongest peer with
code: this script builds its ETH/UCY model from the repository's own config
(configs/mart_eth_reproduce.yaml: 4 layers, d 64, K 20, T_obs 8, T_pred 12) and times one
forward of one scene of N agents, batch 1, in eval mode under torch.no_grad(), after one
untimed warm-up call, with the thread count of the sgm run beside it. The weights are the
initial ones: the arithmetic, and so the time, does not depend on their values. MART's code
calls `.cuda()` on the adjacency it builds per call; the script makes that the identity, so
the same code runs on the CPU.

    python3 -m venv venv && venv/bin/pip install torch numpy pyyaml
    git clone https://github.com/gist-ailab/MART /tmp/MART
    venv/bin/python scripts/mart_latency.py --mart /tmp/MART --agents 10,50,100,200 --threads 2

Prints a markdown table: N, median ms, p95 ms.
"""

import argparse
import statistics
import sys
import time
import types
from pathlib import Path


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--mart", required=True, type=Path, help="a checkout of gist-ailab/MART")
    parser.add_argument("--agents", default="10,50,100,200")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    import torch
    import yaml

    config = args.mart / "configs" / "mart_eth_reproduce.yaml"
    if not config.is_file():
        print(f"{config}: not found (is --mart a checkout of gist-ailab/MART?)", file=sys.stderr)
        return 2
    sys.path.insert(0, str(args.mart))
    from models.mart import MART  # noqa: E402  (the checkout's own code)

    # MART's code moves the adjacency it builds per call to the GPU with `.cuda()`; on the CPU
    # that is the identity.
    torch.Tensor.cuda = lambda self, *a, **k: self
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    opts = types.SimpleNamespace(**yaml.safe_load(config.read_text()))
    model = MART(opts).eval()
    print(
        f"MART ({config.name}: {opts.num_layers} layers, d {opts.model_dim}, K {opts.sample_k}),"
        f" torch {torch.__version__}, {torch.get_num_threads()} threads,"
        f" MKL {torch.backends.mkl.is_available()}"
    )
    print("| N | median ms | p95 ms |")
    print("|---|---|---|")
    for n in [int(a) for a in args.agents.split(",")]:
        x_abs = torch.randn(1, n, opts.past_length, 2) * 5
        x_rel = torch.zeros_like(x_abs)
        x_rel[:, :, 1:] = x_abs[:, :, 1:] - x_abs[:, :, :-1]
        x_rel[:, :, 0] = x_rel[:, :, 1]

        def forward() -> float:
            start = time.perf_counter()
            with torch.no_grad():
                out = model(x_abs, x_rel)
                # The trajectories as the evaluation reads them (cumulative sum of steps).
                out = torch.cumsum(out, dim=3) + x_abs[:, :, [-1]].unsqueeze(2)
                out.numpy()
            return (time.perf_counter() - start) * 1e3

        forward()  # warm-up
        times = sorted(forward() for _ in range(args.repeats))
        p95 = times[min(len(times) - 1, round(0.95 * (len(times) - 1)))]
        print(f"| {n} | {statistics.median(times):.1f} | {p95:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
