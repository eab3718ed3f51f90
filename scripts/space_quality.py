#!/usr/bin/env python3
"""A parameter space's in-betweens against simulated takes (docs/spaces.md, "Which scheme:
measured"): for each interior point with a simulated take, the error of the cross-fade
(the takes' level sets blended by the point's weights) and of each scheme's in-between,
their ratio, and the share of the simulated take's separate-piece cells each has.

Usage (a Python with the l0flow package: pip install ./crates/python):

    python scripts/space_quality.py SPACE S,H=SIMULATED [S,H=SIMULATED ...] \\
        [--schemes nearest,shared] [--work DIR]

SPACE is a built space (`l0flow space build`); each SIMULATED is the take baked at that
point. The in-betweens are written by `l0flow space at` into DIR (default: a fresh one).
"""
import argparse
import os
import subprocess
import sys
import tempfile

import numpy as np

import l0flow


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("space")
    ap.add_argument("points", nargs="+", metavar="S,H=SIMULATED")
    ap.add_argument("--schemes", default="nearest,merged,shared,tensor")
    ap.add_argument("--work", default=None)
    ap.add_argument("--bin", default=os.environ.get("L0FLOW_BIN", "l0flow"))
    a = ap.parse_args(argv)
    work = a.work or tempfile.mkdtemp(prefix="space-quality-")
    sp = l0flow.Space(a.space)
    points = []
    for item in a.points:
        at, truth = item.split("=", 1)
        points.append((tuple(float(x) for x in at.split(",")), truth))
    takes = [l0flow.load(p) for p in sp.takes]
    schemes = [s for s in a.schemes.split(",") if s]
    for scheme in schemes:
        out = os.path.join(work, scheme)
        args = [a.bin, "-q", "space", "at", a.space, "-o", out, "--scheme", scheme]
        for at, _ in points:
            args += ["--at", ",".join(f"{x:g}" for x in at)]
        subprocess.run(args, check=True)
    print("| point | cross-fade error | " + " | ".join(f"{s}: error (ratio), pieces" for s in schemes) + " |")
    print("| --- | --- |" + " --- |" * len(schemes))
    for at, truth in points:
        w = sp.weights(at)
        fade = sum(float(wi) * t for wi, t in zip(w, takes)).astype(np.float32)
        e_fade = l0flow.error(fade, truth)["error"]
        row = [f"({', '.join(f'{x:g}' for x in at)})", f"{e_fade:.3f} %"]
        name = "at_" + "_".join(f"{x:.2f}" for x in at)
        for scheme in schemes:
            r = l0flow.error(os.path.join(work, scheme, name, "data"), truth)
            cls = r["pieces"]["classes"][0]
            pieces = f", {100 * cls['recall']:.1f} %" if cls["recall"] is not None else ""
            row.append(f"{r['error']:.3f} % ({r['error'] / e_fade:.2f}){pieces}")
        print("| " + " | ".join(row) + " |")


if __name__ == "__main__":
    main(sys.argv[1:])
