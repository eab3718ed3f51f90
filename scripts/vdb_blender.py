#!/usr/bin/env python3
"""Blender check of the OpenVDB route (issue #19): does Blender mesh an l0flow in-between
written as its own OpenVDB liquid cache?

1. makes the in-between with l0flow (unless --inbetween is given): `l0flow demo` for the
   flows of the bundled pair data/droplets, then
   `l0flow interpolate ... --alpha 0.5 --format vdb` -> alpha_0.50/data/fluid_data_####.vdb;
2. bakes the droplets A scene of the data generator at 32^3 x 32 frames (12 fps, time scale
   0.5: how data/droplets was made) with Cache: Modular, Format: OpenVDB, Is Resumable,
   data only, then bakes its mesh (Blender's own surface of A, for reference);
3. replaces the cache's data/fluid_data_####.vdb by the in-between's files, frees the mesh
   and bakes it again: Blender's mesher now reads the in-between's phi;
4. prints vertices and faces per frame for both bakes (Blender's fluid_mesh_####.bobj.gz).

Usage (the data generator's bpy venv):
  cargo build --release -p l0flow-cli
  /tmp/bpyenv/bin/python scripts/vdb_blender.py [--work /tmp/l0flow-vdb-blender] \
      [--inbetween OUT/alpha_0.50/data] [--half]
Exit status 0 when every frame of the in-between meshed (vertices > 0).
"""
import argparse
import gzip
import os
import shutil
import struct
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, os.path.join(REPO, "..", "shared", "datagen"))

import bpy  # noqa: E402
import bpy_manta_fix  # noqa: E402
import gen_scene  # noqa: E402


def run(cmd):
    print("+", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True)


def make_inbetween(work, half):
    exe = os.path.join(REPO, "target", "release", "l0flow")
    demo = os.path.join(work, "demo")
    if not os.path.exists(os.path.join(demo, "b2a.npz")):
        run([exe, "demo", "-o", demo])
    out = os.path.join(work, "inbetween")
    a, b = (os.path.join(REPO, "data", "droplets", v) for v in ("A", "B"))
    cmd = [exe, "interpolate", a, b, "--flow-ab", os.path.join(demo, "a2b.npz"),
           "--flow-ba", os.path.join(demo, "b2a.npz"), "--alpha", "0.5",
           "--format", "vdb", "-o", out]
    run(cmd + (["--vdb-half"] if half else []))
    return os.path.join(out, "alpha_0.50", "data")


def bobj_counts(path):
    """Vertices and triangles of Blender's gzip'd .bobj mesh (int count, floats, ...)."""
    with gzip.open(path, "rb") as f:
        b = f.read()
    nv = struct.unpack_from("<i", b, 0)[0]
    off = 4 + 12 * nv
    nn = struct.unpack_from("<i", b, off)[0]
    off += 4 + 12 * nn
    nt = struct.unpack_from("<i", b, off)[0]
    return nv, nt


def meshes(cache, frames):
    out = {}
    for n in frames:
        p = os.path.join(cache, "mesh", "fluid_mesh_%04d.bobj.gz" % n)
        out[n] = bobj_counts(p) if os.path.exists(p) else None
    return out


def bake(op, dom, scene):
    override = dict(scene=scene, view_layer=scene.view_layers[0],
                    active_object=dom, object=dom, selected_objects=[dom])
    with bpy.context.temp_override(**override):
        res = getattr(bpy.ops.fluid, op)()
    print(op, sorted(res), flush=True)
    return res


def main(argv):
    ap = argparse.ArgumentParser()
    ap.add_argument("--work", default="/tmp/l0flow-vdb-blender")
    ap.add_argument("--inbetween", help="folder of fluid_data_####.vdb (default: make it)")
    ap.add_argument("--half", action="store_true", help="in-between as half floats")
    a = ap.parse_args(argv)
    os.makedirs(a.work, exist_ok=True)
    inb = a.inbetween or make_inbetween(a.work, a.half)
    files = sorted(f for f in os.listdir(inb) if f.startswith("fluid_data_"))
    frames = [int(f[len("fluid_data_"):-len(".vdb")]) for f in files]
    cache = os.path.join(a.work, "cache")
    shutil.rmtree(cache, ignore_errors=True)

    bpy_manta_fix.apply_fix()
    scene, dom, _ = gen_scene.build("droplets", "A", 32, len(frames), "OPENVDB", cache,
                                    12, 0.5, False, vdb_depth="32", vdb_compress="BLOSC")
    ds = dom.modifiers["Fluid"].domain_settings
    ds.cache_type = "MODULAR"
    ds.use_mesh = True
    bake("bake_data", dom, scene)
    bake("bake_mesh", dom, scene)
    before = meshes(cache, frames)

    bake("free_mesh", dom, scene)
    for f in files:
        shutil.copyfile(os.path.join(inb, f), os.path.join(cache, "data", f))
    bake("bake_mesh", dom, scene)
    after = meshes(cache, frames)

    print("frame  Blender's A (verts, tris)  l0flow in-between alpha 0.50 (verts, tris)")
    ok = True
    for n in frames:
        print("%5d  %-26s %s" % (n, before[n], after[n]))
        ok = ok and after[n] is not None and after[n][0] > 0
    print("RESULT:", "every in-between frame meshed" if ok else "some frames did not mesh")
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0 if ok else 1)  # see bpy_manta_fix: never tear down the leaked solver


if __name__ == "__main__":
    main(sys.argv[1:])
