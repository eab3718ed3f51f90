"""Make the in-between of two baked liquid domains in a .blend, from the command line.

    blender scene.blend --background --python scripts/blender_inbetween.py -- \
        --take-a "Take A" --take-b "Take B" --alpha 0.5 [--name In-between] \
        [--bake-mesh] [--cache DIR] [--save]

Needs the l0flow Python package in Blender's Python (``<blender python> -m pip install
./crates/python``, or the l0flow Blender extension, which bundles it). The takes are liquid
domains baked with Cache Type Modular (or All) and Is Resumable, in one format (Uni Cache
or OpenVDB), of one resolution and frame range. The new domain copies take A's object and settings; its cache
folder (``--cache``, or a folder named after it beside A's cache) holds the whole
in-between cache, and ``--bake-mesh`` has Blender mesh it. ``--save`` saves the .blend with
the new domain in it. This is the code the extension runs (``l0flow.blender``).
"""

import argparse
import sys

import bpy

try:
    import l0flow.blender as lb
except ImportError:
    sys.exit("l0flow is not installed in Blender's Python: "
             f"{sys.executable} -m pip install l0flow (or ./crates/python)")


def main(argv):
    ap = argparse.ArgumentParser(prog="blender_inbetween.py")
    ap.add_argument("--take-a", required=True, help="take A's domain object (α = 0)")
    ap.add_argument("--take-b", required=True, help="take B's domain object (α = 1)")
    ap.add_argument("--alpha", type=float, default=0.5)
    ap.add_argument("--name", default="In-between", help="the new domain's name")
    ap.add_argument("--cache", help="the new domain's cache folder")
    ap.add_argument("--bake-mesh", action="store_true", help="bake Blender's mesh of it")
    ap.add_argument("--save", action="store_true", help="save the .blend afterwards")
    a = ap.parse_args(argv)
    objs = []
    for name in (a.take_a, a.take_b):
        ob = bpy.data.objects.get(name)
        if ob is None:
            sys.exit(f"no object named {name!r} in {bpy.data.filepath or 'this file'}")
        objs.append(ob)
    try:
        new = lb.make_inbetween(objs[0], objs[1], alpha=a.alpha, result_name=a.name,
                                bake_mesh_too=a.bake_mesh, cache_directory=a.cache,
                                progress=True)
    except (lb.BlenderError, OSError, ValueError) as e:
        sys.exit(f"l0flow: {e}")
    print(f"made {new.name}: cache {lb.fluid_modifier(new).domain_settings.cache_directory}")
    if a.save:
        bpy.ops.wm.save_mainfile()


if __name__ == "__main__":
    main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else [])
