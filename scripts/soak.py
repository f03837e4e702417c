#!/usr/bin/env python3
"""One side of the soak test (scripts/soak.sh runs both): a 10 Hz stream of a crowd of 50 people
who enter, walk across a 20 x 15 m square and leave (each leaver replaced by a newcomer with a
fresh id), fed for a given number of minutes either through `sgm-predict` (a pipe, as a tracker
would) or through the Python package's `sgm.Predictor` (in process). Each frame's latency is
the time from its last byte (or its `update` call) to its answer; once a minute it prints a
markdown row with the frames, the predictor's resident memory (VmRSS of sgm-predict, or of this
Python process), and the p50 / p99 / max latency of that minute's frames.

    soak.py --mode cli --bin target/release/sgm-predict --model models/zara1 --minutes 60
    soak.py --mode python --model models/zara1 --minutes 60
"""

import argparse
import json
import math
import os
import random
import subprocess
import sys
import time

WIDTH, HEIGHT = 20.0, 15.0


class Crowd:
    """`people` walkers, each from a random point on one side of the square to a random point on
    the opposite side at 0.9-1.6 m/s; one who arrives leaves and a newcomer with a new id enters."""

    def __init__(self, people, seed):
        self.rng = random.Random(seed)
        self.next_id = 0
        self.walkers = [self.newcomer(spread=True) for _ in range(people)]

    def newcomer(self, spread=False):
        r = self.rng
        side = r.randrange(4)
        edge = lambda s: (
            (0.0, r.uniform(0, HEIGHT)),
            (WIDTH, r.uniform(0, HEIGHT)),
            (r.uniform(0, WIDTH), 0.0),
            (r.uniform(0, WIDTH), HEIGHT),
        )[s]
        start, goal = edge(side), edge(side ^ 1)
        if spread:  # the first crowd starts part of the way across, not all at the edges
            f = r.uniform(0.0, 0.8)
            start = (start[0] + f * (goal[0] - start[0]), start[1] + f * (goal[1] - start[1]))
        self.next_id += 1
        return {"id": self.next_id, "pos": list(start), "goal": goal, "speed": r.uniform(0.9, 1.6)}

    def step(self, dt):
        for k, w in enumerate(self.walkers):
            dx, dy = w["goal"][0] - w["pos"][0], w["goal"][1] - w["pos"][1]
            d = math.hypot(dx, dy)
            if d < 0.3:
                self.walkers[k] = self.newcomer()
                continue
            s = min(w["speed"] * dt, d) / d
            w["pos"][0] += dx * s
            w["pos"][1] += dy * s

    def frame(self):
        return [(w["id"], w["pos"][0], w["pos"][1]) for w in self.walkers]


def rss_mb(pid):
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    raise RuntimeError(f"no VmRSS for pid {pid}")


def percentile(sorted_values, q):
    i = min(len(sorted_values) - 1, max(0, math.ceil(q * len(sorted_values)) - 1))
    return sorted_values[i]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mode", choices=["cli", "python"], required=True)
    ap.add_argument("--model", default="models/zara1")
    ap.add_argument("--bin", default="target/release/sgm-predict")
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--people", type=int, default=50)
    ap.add_argument("--hz", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    dt = 1.0 / args.hz
    crowd = Crowd(args.people, args.seed)
    if args.mode == "cli":
        proc = subprocess.Popen(
            [args.bin, "--checkpoint", args.model, "--top", "3"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
        )
        proc.stdin.write(b"time,id,x,y\n")
        pid = proc.pid

        def answer(t, rows):
            text = "".join(f"{t:.1f},{i},{x:.4f},{y:.4f}\n" for i, x, y in rows) + "\n"
            start = time.perf_counter()
            proc.stdin.write(text.encode())
            proc.stdin.flush()
            line = proc.stdout.readline()  # buffered: an unbuffered readline reads byte by byte
            took = time.perf_counter() - start
            if not line:
                raise SystemExit(f"sgm-predict exited ({proc.wait()})")
            people = len(json.loads(line)["people"])
            return took, people
    else:
        import numpy as np
        import sgm

        predictor = sgm.Predictor(args.model)
        pid = os.getpid()

        def answer(t, rows):
            ids = np.array([r[0] for r in rows], dtype=np.int64)
            xy = np.array([[r[1], r[2]] for r in rows])
            start = time.perf_counter()
            predictor.update(t, ids, xy)
            f = predictor.forecast()
            return time.perf_counter() - start, len(f.ids)

    label = "sgm-predict" if args.mode == "cli" else "sgm.Predictor"
    print(f"| {label}: minute | frames | people tracked | RSS (MB) | p50 (ms) | p99 (ms) | max (ms) | late frames |")
    print("|---|---|---|---|---|---|---|---|")
    sys.stdout.flush()
    begin = time.perf_counter()
    frames_total = int(round(args.minutes * 60 * args.hz))
    per_minute = int(round(60 * args.hz))
    minute, latencies, late, tracked = 1, [], 0, 0
    for k in range(frames_total):
        due = begin + k * dt
        wait = due - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
        else:
            late += 1  # the previous answer took longer than a frame
        crowd.step(dt)
        took, tracked = answer(round(k * dt, 1), crowd.frame())
        latencies.append(took * 1e3)
        if len(latencies) == per_minute or k == frames_total - 1:
            s = sorted(latencies)
            print(
                f"| {minute} | {len(s)} | {tracked} | {rss_mb(pid):.1f} | {percentile(s, 0.5):.2f} | "
                f"{percentile(s, 0.99):.2f} | {s[-1]:.2f} | {late} |"
            )
            sys.stdout.flush()
            minute, latencies, late = minute + 1, [], 0
    if args.mode == "cli":
        proc.stdin.close()
        proc.wait()


if __name__ == "__main__":
    main()
