#!/usr/bin/env python3
"""Bakes a point of a second parameter space, a dam break over its block's width and
height (as in Blending Liquids' dam breaks), with the scene generator that baked data/:
s = 0 → 1 is the dam-break pair's change (the block 0.25 → 0.40 of the domain wide), h = 0 → 1
raises the block from 0.5 to 0.75 of the domain; any (s, h) is the bilinear mix of the four
corners (the generator's space_spec).

Usage (the datagen venv: python3.11 -m venv /tmp/bpyenv; pip install bpy==4.2.0 "numpy<2"):
  for at in 0,0 1,0 0,1 1,1 0.5,0.5 0.25,0.75 0.75,0.25; do
    /tmp/bpyenv/bin/python scripts/bake_space_dambreak2d.py --space dambreak2d --at $at \\
        --res 32 --frames 32 --fps 12 --time-scale 0.5 --format UNI --cache /tmp/dam/d_$at
  done
"""
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "..", "shared", "datagen"))
import gen_scene  # noqa: E402


def taller(spec, height):
    """A copy of a dam-break spec whose block (its last flow) is `height` tall."""
    flows = [dict(f) for f in spec["flows"]]
    block = flows[-1]
    cx, cy, _ = block["center"]
    sx, sy, _ = block["size"]
    block["center"], block["size"] = (cx, cy, height / 2), (sx, sy, height)
    return {"flows": flows, "obstacles": [dict(o) for o in spec["obstacles"]]}


A, B = gen_scene.SCENES[("dambreak", "A")], gen_scene.SCENES[("dambreak", "B")]
gen_scene.SPACES["dambreak2d"] = {
    (0, 0): A,
    (1, 0): B,
    (0, 1): taller(A, 0.75),
    (1, 1): taller(B, 0.75),
}

if __name__ == "__main__":
    argv = sys.argv[1:]
    gen_scene.main(argv[argv.index("--") + 1:] if "--" in argv else argv)
