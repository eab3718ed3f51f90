"""Blender's own mesh of an in-between cache, against its mesh of the two takes.

Opens take A's .blend (its liquid domain's mesh settings are the ones Blender meshes with),
adds a copy of the domain pointing at the in-between's cache folder (as l0flow.blender
does), bakes its mesh, and prints, at each frame asked, the whole mesh's volume and its
separate pieces (volume, centre x and z) for take A, the in-between and take B, from
Blender's `mesh/fluid_mesh_####.bobj.gz` files (the takes' meshes baked with the same
settings). Exit status 1 when an in-between frame's volume lies outside the takes' (more
than --slack, 2 % by default) or its piece count is neither take's.

Usage (a Python with the bpy 4.2 module and the l0flow package):

    python scripts/blender_mesh_check.py --blend takeA.blend --take-a takeA_cache \\
        --take-b takeB_cache --inbetween out/alpha_0.50 [--domain Domain] \\
        [--frames 16,32,48] [--slack 0.02]

`out/alpha_0.50` is `l0flow interpolate`'s output for the two takes (a Blender cache
folder: data/, config/); its old mesh/ is replaced.
"""
import argparse
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tests", "blender"))

import bpy  # noqa: E402  (Blender's module)
import bpy_harness as h  # noqa: E402  (the mesh reader and PyPI bpy's manta fix)
import l0flow.blender as lb  # noqa: E402


def summary(ps, floor):
    ps = [p for p in ps if p[0] > floor]
    return sum(p[0] for p in ps), ps


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--blend", required=True, help="take A's .blend")
    ap.add_argument("--domain", default="Domain", help="the liquid domain's object name")
    ap.add_argument("--take-a", required=True)
    ap.add_argument("--take-b", required=True)
    ap.add_argument("--inbetween", required=True)
    ap.add_argument("--frames", default="16,32,48")
    ap.add_argument("--slack", type=float, default=0.02)
    ap.add_argument("--floor", type=float, default=2e-4,
                    help="pieces below this volume (mesh units) are not counted")
    a = ap.parse_args(argv)
    h.fix_manta()
    bpy.ops.wm.open_mainfile(filepath=os.path.abspath(a.blend))
    dom = bpy.data.objects[a.domain]
    new = lb.new_domain(dom, "In-between", os.path.abspath(a.inbetween))
    lb.bake_mesh(new)
    ok = True
    print("frame  take        volume   pieces (volume, x, z)")
    for f in [int(x) for x in a.frames.split(",")]:
        rows = {}
        for label, cache in (("A", a.take_a), ("in-between", a.inbetween), ("B", a.take_b)):
            path = os.path.join(cache, "mesh", f"fluid_mesh_{f:04d}.bobj.gz")
            rows[label] = summary(h.pieces(path), a.floor)
            tot, ps = rows[label]
            shown = ", ".join(f"({v:.5f}, {c[0]:+.3f}, {c[2]:+.3f})" for v, c in ps)
            print(f"{f:5d}  {label:10s}  {tot:.5f}  {shown}")
        (va, pa), (vm, pm), (vb, pb) = rows["A"], rows["in-between"], rows["B"]
        lo, hi = min(va, vb), max(va, vb)
        if not lo * (1 - a.slack) <= vm <= hi * (1 + a.slack):
            print(f"  frame {f}: the in-between's volume {vm:.5f} is outside "
                  f"[{lo:.5f}, {hi:.5f}] ± {100 * a.slack:.0f} %")
            ok = False
        if len(pm) not in (len(pa), len(pb)):
            print(f"  frame {f}: {len(pm)} pieces, the takes have {len(pa)} and {len(pb)}")
            ok = False
    print("RESULT:", "between the takes" if ok else "NOT between the takes")
    return 0 if ok else 1


if __name__ == "__main__":
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    h.exit_now(main(argv))
