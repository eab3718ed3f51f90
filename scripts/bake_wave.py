#!/usr/bin/env python3
"""Bakes the failure case (data/wave) with the scene generator that baked data/: a wave (dam break)
released against an obstacle, a box in A and a cylinder in B; M is datagen's derived
in-between scene (the obstacle a prism halfway between the two shapes).

Usage (the datagen venv: python3.11 -m venv /tmp/bpyenv; pip install bpy==4.2.0 "numpy<2"):
  /tmp/bpyenv/bin/python scripts/bake_wave.py --variant A --res 32 --frames 32 --fps 12 \
      --time-scale 0.5 --cache /tmp/bpygen/cache/wave_A_uni32
Any other gen_scene.py scene (droplets, dambreak) and variant (M) works the same way.
"""
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "..", "shared", "datagen"))
import gen_scene  # noqa: E402

THIN_POOL = gen_scene.THIN_POOL
WALL_OF_WATER = {"kind": "box", "center": (0.125, 0.5, 0.25), "size": (0.25, 1.0, 0.5)}
gen_scene.SCENES[("wave", "A")] = {
    "flows": [THIN_POOL, WALL_OF_WATER],
    "obstacles": [{"kind": "box", "center": (0.6, 0.5, 0.15), "size": (0.2, 0.2, 0.3)}],
}
gen_scene.SCENES[("wave", "B")] = {
    "flows": [THIN_POOL, WALL_OF_WATER],
    "obstacles": [{"kind": "cylinder", "center": (0.6, 0.5, 0.15), "r": 0.1, "h": 0.3}],
}

if __name__ == "__main__":
    argv = sys.argv[1:]
    if "--scene" not in argv:
        argv = ["--scene", "wave"] + argv
    gen_scene.main(argv)
