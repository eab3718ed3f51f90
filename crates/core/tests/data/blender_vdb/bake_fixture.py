"""Bakes the fixtures' liquid cache with PyPI bpy 4.2.0 (headless):
    python bake_fixture.py OUT DEPTH COMPRESS     e.g.  OUT 16 BLOSC  (Blender's defaults)  /  OUT 32 ZIP
The scene is bpy_harness's take "A" (tests/blender/bpy_harness.py: add_take), 16^3, 8 frames,
data only (mesh off), Modular cache, OpenVDB; the fixtures are OUT/data/fluid_data_0004.vdb."""
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                "../../../../../tests/blender"))
import bpy  # noqa: E402
import bpy_harness as h  # noqa: E402

out, depth, compress = os.path.abspath(sys.argv[1]), sys.argv[2], sys.argv[3]
RES, FRAMES = 16, 8
h.fix_manta()
h.liquid_scene(FRAMES)  # frames 1..8, 12 fps
dom = h.add_take("A", "A", RES, FRAMES, out, fmt="OPENVDB", mesh=False,
                 vdb_depth=depth, vdb_compress=compress)
ds = dom.modifiers["Fluid"].domain_settings
print("depth", ds.openvdb_data_depth, "compress", ds.openvdb_cache_compress_type)
h.exit_now(0)
