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
sc = h.liquid_scene(FRAMES)  # frames 1..8, 12 fps
bpy.ops.mesh.primitive_cube_add(size=2.0, location=(0, 0, 0))
dom = bpy.context.active_object
dom.name = "A"
md = dom.modifiers.new("Fluid", "FLUID")
md.fluid_type = "DOMAIN"
ds = md.domain_settings
ds.domain_type = "LIQUID"
ds.resolution_max = RES
for side in ("front", "back", "right", "left", "top", "bottom"):
    setattr(ds, "use_collision_border_" + side, True)
ds.time_scale = 0.5
ds.cache_type = "MODULAR"
ds.cache_data_format = "OPENVDB"
ds.openvdb_data_depth = depth
ds.openvdb_cache_compress_type = compress
ds.cache_resumable = True
ds.use_mesh = False
ds.cache_frame_start, ds.cache_frame_end = 1, FRAMES
spec = h.TAKES["A"]
bpy.ops.mesh.primitive_cube_add(size=2.0, location=(0, 0, -0.75))
pool = bpy.context.active_object
pool.scale = (1.0, 1.0, 0.25)
bpy.ops.mesh.primitive_uv_sphere_add(radius=spec["radius"], location=spec["centre"])
drop = bpy.context.active_object
drop.scale = spec["scale"]
flows = bpy.data.collections.new("A flows")
sc.collection.children.link(flows)
ds.fluid_group = flows
for ob in (pool, drop):
    for c in list(ob.users_collection):
        c.objects.unlink(ob)
    flows.objects.link(ob)
    m = ob.modifiers.new("Fluid", "FLUID")
    m.fluid_type = "FLOW"
    m.flow_settings.flow_type = "LIQUID"
    m.flow_settings.flow_behavior = "GEOMETRY"
    m.flow_settings.flow_source = "MESH"
os.makedirs(out, exist_ok=True)
ds.cache_directory = out  # last: changing a Fluid setting deletes the bake it points at
bpy.context.view_layer.update()
with bpy.context.temp_override(scene=sc, view_layer=sc.view_layers[0], active_object=dom,
                               object=dom, selected_objects=[dom]):
    ok = "FINISHED" in bpy.ops.fluid.bake_data()
print("depth", ds.openvdb_data_depth, "compress", ds.openvdb_cache_compress_type, "ok", ok)
h.exit_now(0 if ok else 1)
