"""The Blender round trip: two baked liquid domains, the in-between domain l0flow makes of
them, and Blender's own mesh of it — one drop, half-way, of a size between the takes'."""

import os
import subprocess

import numpy as np
import pytest

import bpy
import bpy_harness as h
import l0flow
import l0flow.blender as lb

RES, FRAMES, MIDDLE = 24, 16, 6
CELL = 1.0 / RES  # the mesh file's units: the domain spans one unit


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    root = tmp_path_factory.mktemp("blender")
    h.fix_manta()
    h.liquid_scene(FRAMES)
    a = h.add_take("Take A", "A", RES, FRAMES, str(root / "A"))
    b = h.add_take("Take B", "B", RES, FRAMES, str(root / "B"))
    return root, a, b


def mesh_file(cache, frame):
    return os.path.join(cache, "mesh", f"fluid_mesh_{frame:04d}.bobj.gz")


def between(x, lo, hi, slack):
    lo, hi = min(lo, hi), max(lo, hi)
    return lo - slack <= x <= hi + slack


@pytest.fixture(scope="module")
def vdb_scene(scene, tmp_path_factory):
    """The same two takes baked in OpenVDB (Blender's default 16-bit depth, blosc)."""
    root = tmp_path_factory.mktemp("blender_vdb")
    a = h.add_take("VDB A", "A", RES, FRAMES, str(root / "A"), fmt="OPENVDB")
    b = h.add_take("VDB B", "B", RES, FRAMES, str(root / "B"), fmt="OPENVDB")
    return root, a, b


def check_meshed_between(root, cache):
    """Blender's mesh of the in-between at the middle frame lies between the takes': the
    total volume within 2 %, one pool and one drop, each between the takes' in volume and
    place, the drop away from both takes' drops."""
    pa, pb, pm = (h.pieces(mesh_file(c, MIDDLE)) for c in (str(root / "A"), str(root / "B"), cache))
    print("pieces (volume, centroid) A", pa, "in-between", pm, "B", pb)
    va, vb, vm = (sum(p[0] for p in ps) for ps in (pa, pb, pm))
    assert between(vm, va, vb, 0.02 * max(va, vb)), (va, vm, vb)
    # One pool and one drop in each: no ghost of either take's drop beside the in-between's.
    assert len(pa) == len(pb) == len(pm) == 2, (pa, pb, pm)
    for (xa, ca), (xb, cb), (xm, cm) in zip(pa, pb, pm):
        assert between(xm, xa, xb, 0.05 * max(xa, xb)), (xa, xm, xb)
        for k in range(3):
            assert between(cm[k], ca[k], cb[k], CELL), (k, ca, cm, cb)
    drop_a, drop_b, drop_m = pa[1][1], pb[1][1], pm[1][1]
    gap = np.linalg.norm(np.subtract(drop_a, drop_b))
    assert gap > 3 * CELL
    for d in (drop_a, drop_b):
        assert np.linalg.norm(np.subtract(drop_m, d)) > gap / 4, "a drop sits where a take's is"


def test_the_inbetween_domain_meshes_between_the_takes(scene):
    root, a, b = scene
    new = lb.make_inbetween(a, b, alpha=0.5, result_name="In-between", bake_mesh_too=True)
    cache = bpy.path.abspath(lb.fluid_modifier(new).domain_settings.cache_directory)
    assert new.name == "In-between" and tuple(new.location) == tuple(a.location)
    # The whole cache, every frame, and Blender's mesh of every frame.
    for f in range(1, FRAMES + 1):
        for stem in ("phi", "pp", "pVel", "vel", "flags"):
            assert os.path.isfile(os.path.join(cache, "data", f"{stem}_{f:04d}.uni")), (stem, f)
        assert os.path.isfile(mesh_file(cache, f)), f
    # The takes' own bakes are untouched.
    for t in (root / "A", root / "B"):
        assert len(os.listdir(t / "data")) > FRAMES and os.path.isfile(mesh_file(str(t), FRAMES))
    check_meshed_between(root, cache)


def test_the_openvdb_inbetween_meshes_between_the_takes(vdb_scene, tmp_path):
    root, a, b = vdb_scene
    new = lb.make_inbetween(a, b, alpha=0.5, result_name="VDB In-between", bake_mesh_too=True)
    ds = lb.fluid_modifier(new).domain_settings
    assert ds.cache_data_format == "OPENVDB"
    cache = bpy.path.abspath(ds.cache_directory)
    for f in range(1, FRAMES + 1):
        assert os.path.isfile(os.path.join(cache, "data", f"fluid_data_{f:04d}.vdb")), f
        assert os.path.isfile(mesh_file(cache, f)), f
    check_meshed_between(root, cache)
    # Its level set is `l0flow interpolate --format vdb`'s.
    flows = os.path.join(cache, "l0flow")
    exe = os.environ.get("L0FLOW_BIN", "l0flow")
    subprocess.run([exe, "-q", "interpolate", str(root / "A"), str(root / "B"),
                    "--flow-ab", os.path.join(flows, "a2b.npz"),
                    "--flow-ba", os.path.join(flows, "b2a.npz"), "--format", "vdb",
                    "--alpha", "0.5", "--frames", f"1..{FRAMES}", "-o", str(tmp_path)], check=True)
    ours = l0flow.load(os.path.join(cache, "data"), frames=(1, FRAMES))
    cli = l0flow.load(tmp_path / "alpha_0.50" / "data")
    assert np.array_equal(ours, cli)


def test_a_point_of_a_space_of_three_domains_meshes_among_them(scene, tmp_path_factory):
    """The take at (0.25, 0.25) between A at (0, 0), B at (1, 0) and C at (0, 1): its
    cache carries all three takes' particles (the nearest scheme), and Blender's mesh of
    it has one pool and one drop, inside the range of the three takes'."""
    root, a, b = scene
    croot = tmp_path_factory.mktemp("blender_c")
    c = h.add_take("Take C", "C", RES, FRAMES, str(croot / "C"))
    new = lb.make_space_inbetween({(0, 0): a, (1, 0): b, (0, 1): c}, (0.25, 0.25),
                                  result_name="Space point", bake_mesh_too=True)
    cache = bpy.path.abspath(lb.fluid_modifier(new).domain_settings.cache_directory)
    for f in range(1, FRAMES + 1):
        for stem in ("phi", "pp", "flags"):
            assert os.path.isfile(os.path.join(cache, "data", f"{stem}_{f:04d}.uni")), (stem, f)
    space = l0flow.Space(os.path.join(cache, "l0flow", "space"))
    assert space.complete and len(space.points) == 3
    assert np.allclose(space.weights((0.25, 0.25)), [0.5, 0.25, 0.25])
    takes = [str(root / "A"), str(root / "B"), str(croot / "C")]
    ps = [h.pieces(mesh_file(t, MIDDLE)) for t in takes]
    pm = h.pieces(mesh_file(cache, MIDDLE))
    print("pieces A", ps[0], "B", ps[1], "C", ps[2], "space point", pm)
    vols = [sum(p[0] for p in q) for q in ps]
    vm = sum(p[0] for p in pm)
    assert min(vols) * 0.98 <= vm <= max(vols) * 1.02, (vols, vm)
    drops = [q[1] for q in ps if len(q) > 1]
    assert len(pm) == 2, pm  # one pool, one drop: no ghost of any take's drop
    for k in range(3):
        lo = min(d[1][k] for d in drops) - CELL
        hi = max(d[1][k] for d in drops) + CELL
        assert lo <= pm[1][1][k] <= hi, (k, drops, pm[1])
    assert min(d[0] for d in drops) * 0.95 <= pm[1][0] <= max(d[0] for d in drops) * 1.05


def test_its_level_set_is_l0flow_interpolate(scene, tmp_path):
    root, a, b = scene
    new = bpy.data.objects.get("In-between") or lb.make_inbetween(a, b, alpha=0.5)
    cache = bpy.path.abspath(lb.fluid_modifier(new).domain_settings.cache_directory)
    flows = os.path.join(cache, "l0flow")
    exe = os.environ.get("L0FLOW_BIN", "l0flow")
    subprocess.run([exe, "-q", "interpolate", str(root / "A"), str(root / "B"),
                    "--flow-ab", os.path.join(flows, "a2b.npz"),
                    "--flow-ba", os.path.join(flows, "b2a.npz"),
                    "--alpha", "0.5", "--frames", f"1..{FRAMES}", "-o", str(tmp_path)], check=True)
    ours = l0flow.load(os.path.join(cache, "data"), frames=(1, FRAMES))
    cli = l0flow.load(tmp_path / "alpha_0.50" / "data")
    assert np.array_equal(ours, cli)


def test_a_new_alpha_does_not_register_again(scene):
    _, a, b = scene
    new = lb.make_inbetween(a, b, alpha=0.25, result_name="Quarter")
    cache = bpy.path.abspath(lb.fluid_modifier(new).domain_settings.cache_directory)
    flow = os.path.join(cache, "l0flow", "a2b.npz")
    before = os.path.getmtime(flow)
    lb.make_inbetween(a, b, alpha=0.75, result_name="Quarter 2", cache_directory=cache)
    assert os.path.getmtime(flow) == before


def test_bad_takes_are_reported_and_nothing_is_written(scene, tmp_path):
    root, a, b = scene
    out = tmp_path / "never"
    bpy.ops.mesh.primitive_cube_add()
    cube = bpy.context.active_object
    with pytest.raises(lb.BlenderError, match="not a liquid domain"):
        lb.make_inbetween(cube, b, cache_directory=str(out))
    small = h.add_take("Small", "A", 16, FRAMES, str(tmp_path / "small"))
    with pytest.raises(lb.BlenderError, match="resolution 24 but Small has 16"):
        lb.make_inbetween(a, small, cache_directory=str(out))
    short = h.add_take("Short", "B", RES, FRAMES - 2, str(tmp_path / "short"))
    with pytest.raises(lb.BlenderError, match="frames"):
        lb.make_inbetween(a, short, cache_directory=str(out))
    flat = h.add_take("Not resumable", "B", RES, FRAMES, str(tmp_path / "flat"), resumable=False)
    with pytest.raises(lb.BlenderError, match="Is Resumable"):
        lb.make_inbetween(a, flat, cache_directory=str(out))
    vdb = h.add_take("OpenVDB", "B", RES, FRAMES, str(tmp_path / "vdb"), fmt="OPENVDB")
    with pytest.raises(lb.BlenderError, match="one Data File Format"):
        lb.make_inbetween(a, vdb, cache_directory=str(out))
    with pytest.raises(lb.BlenderError, match="cannot write"):
        lb.make_inbetween(a, b, cache_directory="/proc/l0flow-cannot-be-here")
    assert not out.exists()
    unbaked = a.copy()
    unbaked.data = a.data.copy()
    bpy.context.collection.objects.link(unbaked)
    lb.fluid_modifier(unbaked).domain_settings.cache_directory = str(tmp_path / "empty")
    with pytest.raises(lb.BlenderError, match="not baked"):
        lb.make_inbetween(unbaked, b, cache_directory=str(out))
    assert not out.exists()


def test_renders(scene, vdb_scene):
    """Cycles (CPU) renders of A, the in-between and B at the middle frame, from the UNI and
    the OpenVDB caches, into $L0FLOW_RENDER_DIR (small and quick unless $L0FLOW_RENDER_SIZE
    says otherwise)."""
    root, a, b = scene
    m = bpy.data.objects.get("In-between")
    if m is None:
        m = lb.make_inbetween(a, b, alpha=0.5, bake_mesh_too=True)
    _, va, vb = vdb_scene
    vm = bpy.data.objects.get("VDB In-between")
    if vm is None:
        vm = lb.make_inbetween(va, vb, alpha=0.5, result_name="VDB In-between",
                               bake_mesh_too=True)
    out = os.environ.get("L0FLOW_RENDER_DIR") or str(root / "renders")
    size = int(os.environ.get("L0FLOW_RENDER_SIZE", "160"))
    sc = bpy.context.scene
    sc.render.engine = "CYCLES"
    sc.cycles.device = "CPU"
    sc.cycles.samples = int(os.environ.get("L0FLOW_RENDER_SAMPLES", "8"))
    sc.render.resolution_x, sc.render.resolution_y = size, size * 3 // 4
    sc.render.resolution_percentage = 100
    if sc.camera is None:
        cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
        sc.collection.objects.link(cam)
        cam.location = (0.0, -4.6, 0.45)
        cam.rotation_euler = (1.48, 0.0, 0.0)
        sc.camera = cam
        sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
        sun.data.energy = 4.0
        sun.rotation_euler = (0.7, 0.2, 0.5)
        sc.collection.objects.link(sun)
        water = bpy.data.materials.new("Water")
        water.diffuse_color = (0.2, 0.45, 0.9, 1.0)
        water.use_nodes = True
        water.node_tree.nodes["Principled BSDF"].inputs["Base Color"].default_value = (0.15, 0.4, 0.9, 1)
        sc.world = sc.world or bpy.data.worlds.new("World")
        sc.world.color = (0.8, 0.8, 0.82)
    sc.frame_set(MIDDLE)
    # Each domain's evaluated liquid mesh as a plain object: the render then shows
    # Blender's own mesh of each cache at the middle frame.
    dg = bpy.context.evaluated_depsgraph_get()
    water = bpy.data.materials.get("Water")
    shots = []
    for label, ob in (("A", a), ("inbetween", m), ("B", b),
                      ("vdb_A", va), ("vdb_inbetween", vm), ("vdb_B", vb)):
        me = bpy.data.meshes.new_from_object(ob.evaluated_get(dg))
        me.materials.clear()
        me.materials.append(water)
        shot = bpy.data.objects.new(f"{label} at frame {MIDDLE}", me)
        shot.matrix_world = ob.matrix_world.copy()
        sc.collection.objects.link(shot)
        shots.append((label, shot))
    for o in bpy.data.objects:
        if o.type == "MESH":
            o.hide_render = True  # the domains, flows and other tests' objects
    written = []
    for label, shot in shots:
        for _, other in shots:
            other.hide_render = other is not shot
        path = os.path.join(out, f"{label}_frame{MIDDLE:02d}.png")
        sc.render.filepath = path
        bpy.ops.render.render(write_still=True)
        written.append(path)
    assert all(os.path.getsize(p) > 1000 for p in written)
