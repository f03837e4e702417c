#!/usr/bin/env python3
"""The head-on case through sgm-predict, as a robot would use it.

Person 1 walks +x at 1.3 m/s; person 2 walks straight at them, 1.5 m ahead at the last
observation (a collision in about 0.6 s). The same stream with person 2 20 m away is the
control. For each, the script feeds one second of tracks (10 frames at 10 FPS) to
`sgm-predict --checkpoint MODEL`, reads person 1's forecast at the last frame, and prints:

- the probability-weighted endpoint of person 1, and its shift between the two cases;
- the lateral shift (y) of that endpoint: a forecast that moves away from the oncoming walker
  has |y| larger in the head-on case;
- the closest approach of person 1's most probable path to person 2's most probable path.

    scripts/head_on.py [--checkpoint models/sim] [--binary target/release/sgm-predict]
"""
import argparse
import json
import math
import subprocess
import sys

SPEED = 1.3
FRAMES = 10
DT = 0.1


def stream(gap):
    """CSV rows: person 1 ends at the origin, person 2 `gap` metres ahead, both closing."""
    rows = ["time,id,x,y"]
    for f in range(FRAMES):
        t = f * DT
        back = (FRAMES - 1 - f) * DT * SPEED
        rows.append(f"{t:.1f},1,{-back:.4f},0.0")
        # A slight lateral offset, so that which side to pass on is defined by the scene.
        rows.append(f"{t:.1f},2,{gap + back:.4f},0.05")
    return "\n".join(rows) + "\n"


def forecast(binary, checkpoint, gap):
    out = subprocess.run(
        [binary, "--checkpoint", checkpoint],
        input=stream(gap),
        capture_output=True,
        text=True,
        check=True,
    )
    last = json.loads(out.stdout.strip().splitlines()[-1])
    return {p["id"]: p["modes"] for p in last["people"]}


def expected_end(modes):
    x = sum(m["probability"] * m["path"][-1][0] for m in modes)
    y = sum(m["probability"] * m["path"][-1][1] for m in modes)
    return x, y


def closest(a, b):
    return min(math.dist(p, q) for p, q in zip(a, b))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default="models/sim")
    ap.add_argument("--binary", default="target/release/sgm-predict")
    a = ap.parse_args()
    rows = {}
    for name, gap in [("head-on (1.5 m)", 1.5), ("control (20 m)", 20.0)]:
        people = forecast(a.binary, a.checkpoint, gap)
        one, two = people[1], people[2]
        top1 = max(one, key=lambda m: m["probability"])["path"]
        top2 = max(two, key=lambda m: m["probability"])["path"]
        rows[name] = (expected_end(one), closest(top1, top2), top1)
    print(f"model: {a.checkpoint}")
    print("| case | expected endpoint of person 1 (m) | closest approach of the top paths (m) |")
    print("|---|---|---|")
    for name, ((x, y), c, _) in rows.items():
        print(f"| {name} | ({x:.3f}, {y:.3f}) | {c:.3f} |")
    (hx, hy), _, _ = rows["head-on (1.5 m)"]
    (cx, cy), _, _ = rows["control (20 m)"]
    print(f"endpoint shift head-on vs control: {math.dist((hx, hy), (cx, cy)):.3f} m "
          f"(along x {hx - cx:+.3f}, lateral {hy - cy:+.3f})")


if __name__ == "__main__":
    sys.exit(main())
