"""What the headless Blender tests need around PyPI's ``bpy``: the mantaflow fix, a small
liquid scene to bake, and Blender's mesh cache read back as pieces with volumes.

PyPI's ``bpy`` 4.2 builds the ``manta`` module before mantaflow has copied its base
classes' methods into the derived ones (``LevelsetGrid`` lacks ``setConst``), so every bake
fails. A throw-away domain, evaluated once, completes mantaflow's method tables;
``PyInit_manta_main`` called again then rebuilds the module's types from them. The broken
solver's objects must stay alive (destroying them throws in a destructor), so a process
that used the fix ends with ``os._exit``. Blender itself (not the PyPI module) needs none
of this.
"""

import ctypes
import gc
import glob
import gzip
import os
import struct
import sys

import bpy

_KEEP = []


def _manta_ok():
    import manta

    return hasattr(manta.LevelsetGrid, "setConst") and hasattr(manta.BasicParticleSystem, "create")


def _bpy_library():
    """The bpy extension module's shared object (``site-packages/bpy/__init__*.so``)."""
    d = os.path.dirname(bpy.__file__)
    for _ in range(6):
        hits = glob.glob(os.path.join(d, "__init__*.so"))
        if hits:
            return hits[0]
        d = os.path.dirname(d)
    raise RuntimeError("cannot find bpy's shared library")


def fix_manta():
    import manta as old

    if _manta_ok():
        return
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_cube_add()
    md = bpy.context.active_object.modifiers.new("Fluid", "FLUID")
    md.fluid_type = "DOMAIN"
    md.domain_settings.domain_type = "LIQUID"
    md.domain_settings.resolution_max = 6
    bpy.context.view_layer.update()
    types = tuple(v for v in vars(old).values() if isinstance(v, type))
    for d in gc.get_objects():
        if isinstance(d, dict) and "mantaMsg" in d and d.get("__name__") == "__main__":
            for v in list(d.values()):
                if isinstance(v, types) or (isinstance(v, dict)
                                            and any(isinstance(x, types) for x in v.values())):
                    _KEEP.append(v)
    init = ctypes.PyDLL(_bpy_library()).PyInit_manta_main
    init.restype, init.argtypes = ctypes.py_object, []
    new = init()
    _KEEP.extend([old, new])
    for v in vars(new).values():
        if isinstance(v, type):
            for _ in range(4):
                ctypes.pythonapi.Py_IncRef(ctypes.py_object(v))
    sys.modules["manta"] = new
    assert _manta_ok(), "re-initialising manta did not complete its classes"


# A drop falling into a pool, as the bundled droplets pair: take A's drop is a sphere left
# of centre, take B's an upright ellipsoid right of it and higher, take C's A's started
# lower. Blender units, the
# domain the default 2 m cube.
TAKES = {
    "A": {"centre": (-0.3, 0.0, 0.5), "radius": 0.22, "scale": (1.0, 1.0, 1.0)},
    "B": {"centre": (0.24, -0.16, 0.6), "radius": 0.19, "scale": (0.8, 0.8, 1.5)},
    # A third take for parameter spaces: A's drop, starting lower.
    "C": {"centre": (-0.3, 0.0, 0.2), "radius": 0.22, "scale": (1.0, 1.0, 1.0)},
}


def liquid_scene(frames=12, fps=12):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    sc.frame_start, sc.frame_end = 1, frames
    sc.render.fps = fps
    return sc


def add_take(name, take, res, frames, cache, fmt="UNI", resumable=True, mesh=True,
             vdb_depth=None, vdb_compress=None):
    """A liquid domain with its pool and drop (flow objects), baked data (and, with
    ``mesh``, its mesh) into ``cache``; OpenVDB at Blender's default depth and compression
    unless ``vdb_depth`` ('16', '32') or ``vdb_compress`` ('BLOSC', 'ZIP', 'NONE') say
    otherwise. The cache folder is set last: changing a Fluid setting of a domain that
    points at a bake deletes it."""
    sc = bpy.context.scene
    bpy.ops.mesh.primitive_cube_add(size=2.0, location=(0, 0, 0))
    dom = bpy.context.active_object
    dom.name = name
    md = dom.modifiers.new("Fluid", "FLUID")
    md.fluid_type = "DOMAIN"
    ds = md.domain_settings
    ds.domain_type = "LIQUID"
    ds.resolution_max = res
    for side in ("front", "back", "right", "left", "top", "bottom"):
        setattr(ds, "use_collision_border_" + side, True)
    ds.time_scale = 0.5
    ds.cache_type = "MODULAR"
    ds.cache_data_format = fmt
    if vdb_depth is not None:
        ds.openvdb_data_depth = vdb_depth
    if vdb_compress is not None:
        ds.openvdb_cache_compress_type = vdb_compress
    ds.cache_resumable = resumable
    ds.use_mesh = mesh
    ds.mesh_scale = 1
    ds.cache_frame_start, ds.cache_frame_end = 1, frames
    spec = TAKES[take]
    bpy.ops.mesh.primitive_cube_add(size=2.0, location=(0, 0, -0.75))
    pool = bpy.context.active_object
    pool.name = f"{name} pool"
    pool.scale = (1.0, 1.0, 0.25)
    bpy.ops.mesh.primitive_uv_sphere_add(radius=spec["radius"], location=spec["centre"])
    drop = bpy.context.active_object
    drop.name = f"{name} drop"
    drop.scale = spec["scale"]
    # Each domain sees its own flows only (a domain takes every flow in the scene unless
    # its Flow collection says otherwise).
    flows = bpy.data.collections.new(f"{name} flows")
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
        ob.hide_render = True
    os.makedirs(cache, exist_ok=True)
    ds.cache_directory = cache
    bpy.context.view_layer.update()
    with bpy.context.temp_override(scene=sc, view_layer=sc.view_layers[0], active_object=dom,
                                   object=dom, selected_objects=[dom]):
        assert "FINISHED" in bpy.ops.fluid.bake_data()
        if mesh:
            assert "FINISHED" in bpy.ops.fluid.bake_mesh()
    return dom


def read_bobj(path):
    """Blender's liquid mesh cache (``.bobj.gz``): vertices and triangles."""
    with gzip.open(path, "rb") as f:
        b = f.read()
    (nv,) = struct.unpack_from("<i", b, 0)
    verts = struct.unpack_from(f"<{3 * nv}f", b, 4)
    o = 4 + 12 * nv
    (nn,) = struct.unpack_from("<i", b, o)
    o += 4 + 12 * nn
    (nt,) = struct.unpack_from("<i", b, o)
    tris = struct.unpack_from(f"<{3 * nt}i", b, o + 4)
    v = [verts[3 * i:3 * i + 3] for i in range(nv)]
    t = [tris[3 * i:3 * i + 3] for i in range(nt)]
    return v, t


def pieces(path):
    """The mesh's separate pieces (connected by shared vertices): volume and centroid
    each, largest first, in the mesh file's units."""
    v, t = read_bobj(path)
    parent = list(range(len(v)))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for a, b, c in t:
        ra, rb, rc = find(a), find(b), find(c)
        parent[rb] = ra
        parent[find(rc)] = ra
    acc = {}
    for a, b, c in t:
        p0, p1, p2 = v[a], v[b], v[c]
        vol = (p0[0] * (p1[1] * p2[2] - p1[2] * p2[1])
               - p0[1] * (p1[0] * p2[2] - p1[2] * p2[0])
               + p0[2] * (p1[0] * p2[1] - p1[1] * p2[0])) / 6.0
        cen = [(p0[k] + p1[k] + p2[k]) / 4.0 for k in range(3)]
        r = find(a)
        s = acc.setdefault(r, [0.0, [0.0, 0.0, 0.0]])
        s[0] += vol
        for k in range(3):
            s[1][k] += vol * cen[k]
    out = [(vol, tuple(c / vol for c in cen)) for vol, cen in acc.values() if abs(vol) > 0]
    return sorted(out, key=lambda p: -p[0])


def exit_now(code):
    """Ends a process that used :func:`fix_manta` (see the module's text)."""
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
