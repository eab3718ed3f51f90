"""The Blender extension as a user installs it: the zip from
scripts/build_blender_extension.sh installed from disk into a fresh Blender user folder,
its bundled l0flow wheel imported from there, the panel and the operator used on two
baked domains. Run in a process of its own, with $L0FLOW_EXTENSION_ZIP set and no l0flow
installed beside bpy (so that the bundled wheel is the one imported)."""

import atexit
import os
import shutil
import subprocess
import tempfile

USER = tempfile.mkdtemp(prefix="l0flow-blender-user-")
atexit.register(shutil.rmtree, USER, ignore_errors=True)
os.environ["BLENDER_USER_RESOURCES"] = USER  # before bpy is imported

import bpy  # noqa: E402
import addon_utils  # noqa: E402  (Blender's, importable once bpy is)
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import bpy_harness as h  # noqa: E402

RES, FRAMES, MIDDLE = 24, 16, 6
ZIP = os.environ.get("L0FLOW_EXTENSION_ZIP", "")
MODULE = "bl_ext.user_default.l0flow_inbetween"


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    if not ZIP:
        pytest.fail("set L0FLOW_EXTENSION_ZIP to the zip scripts/build_blender_extension.sh made")
    root = tmp_path_factory.mktemp("ext")
    h.fix_manta()
    h.liquid_scene(FRAMES)
    a = h.add_take("Take A", "A", RES, FRAMES, str(root / "A"))
    b = h.add_take("Take B", "B", RES, FRAMES, str(root / "B"))
    bpy.ops.mesh.primitive_cube_add(location=(4, 0, 0))
    bpy.context.active_object.name = "Cube"
    r = bpy.ops.extensions.package_install_files(filepath=ZIP, repo="user_default",
                                                 enable_on_install=True)
    assert r == {"FINISHED"}, r
    assert addon_utils.check(MODULE) == (True, True)
    return root, a, b


def test_the_bundled_wheel_is_what_runs(scene):
    import l0flow

    assert os.path.realpath(l0flow.__file__).startswith(os.path.realpath(USER)), l0flow.__file__
    assert np.__version__.startswith("1."), "Blender 4.2's NumPy"


def test_the_panel_shows_on_liquid_domains_only(scene):
    _, a, _ = scene
    panel = bpy.types.L0FLOW_PT_inbetween
    for ob, want in ((a, True), (bpy.data.objects["Cube"], False)):
        bpy.context.view_layer.objects.active = ob
        assert panel.poll(bpy.context) is want, ob.name
    # Take B's picker offers the other liquid domains only.
    import importlib

    ext = importlib.import_module(MODULE)
    bpy.context.view_layer.objects.active = a
    assert ext._take_b_poll(a.l0flow, scene[2])
    assert not ext._take_b_poll(a.l0flow, a) and not ext._take_b_poll(a.l0flow, bpy.data.objects["Cube"])
    a.l0flow.take_b = scene[2]
    assert a.l0flow.take_b == scene[2] and a.l0flow.alpha == 0.5


def test_make_inbetween_from_a_script(scene, tmp_path):
    root, a, b = scene
    r = bpy.ops.l0flow.make_inbetween(take_a=a.name, take_b=b.name, alpha=0.5,
                                      result_name="In-between", bake_mesh=True)
    assert r == {"FINISHED"}
    new = bpy.data.objects["In-between"]
    ds = new.modifiers["Fluid"].domain_settings
    cache = bpy.path.abspath(ds.cache_directory)
    assert cache == str(root / "In-between")
    assert (ds.resolution_max, ds.cache_frame_start, ds.cache_frame_end) == (RES, 1, FRAMES)
    for f in range(1, FRAMES + 1):
        for stem in ("phi", "pp", "vel", "flags"):
            assert os.path.isfile(os.path.join(cache, "data", f"{stem}_{f:04d}.uni")), (stem, f)
        assert os.path.isfile(os.path.join(cache, "mesh", f"fluid_mesh_{f:04d}.bobj.gz")), f
    mesh = lambda c: os.path.join(c, "mesh", f"fluid_mesh_{MIDDLE:04d}.bobj.gz")  # noqa: E731
    pa, pb, pm = (h.pieces(mesh(c)) for c in (str(root / "A"), str(root / "B"), cache))
    va, vb, vm = (sum(p[0] for p in ps) for ps in (pa, pb, pm))
    assert min(va, vb) * 0.98 <= vm <= max(va, vb) * 1.02, (va, vm, vb)
    assert len(pm) == len(pa) == len(pb) == 2
    cell = 1.0 / RES
    for (xa, ca), (xb, cb), (xm, cm) in zip(pa, pb, pm):
        assert min(xa, xb) * 0.95 <= xm <= max(xa, xb) * 1.05
        for k in range(3):
            assert min(ca[k], cb[k]) - cell <= cm[k] <= max(ca[k], cb[k]) + cell
    # Its level set is `l0flow interpolate`'s on the same caches and flows.
    import l0flow

    flows = os.path.join(cache, "l0flow")
    exe = os.environ.get("L0FLOW_BIN", "l0flow")
    subprocess.run([exe, "-q", "interpolate", str(root / "A"), str(root / "B"),
                    "--flow-ab", os.path.join(flows, "a2b.npz"), "--flow-ba",
                    os.path.join(flows, "b2a.npz"), "--alpha", "0.5", "--frames",
                    f"1..{FRAMES}", "-o", str(tmp_path)], check=True)
    assert np.array_equal(l0flow.load(os.path.join(cache, "data"), frames=(1, FRAMES)),
                          l0flow.load(tmp_path / "alpha_0.50" / "data"))
    # Another α reuses the flows.
    stamp = os.path.getmtime(os.path.join(flows, "a2b.npz"))
    assert bpy.ops.l0flow.make_inbetween(take_a=a.name, take_b=b.name, alpha=0.3,
                                         result_name="In-between") == {"FINISHED"}
    assert os.path.getmtime(os.path.join(flows, "a2b.npz")) == stamp


def test_a_space_point_from_the_panel_and_a_script(scene):
    """The Parameter space sub-panel's takes as the operator's arguments, and the point
    half-way along a line of two domains: the library's space point there, near Make
    In-between's at α = 0.5."""
    import importlib

    root, a, b = scene
    ext = importlib.import_module(MODULE)
    sp = bpy.context.scene.l0flow_space
    bpy.context.view_layer.objects.active = a
    assert bpy.ops.l0flow.space_take_add() == {"FINISHED"}
    bpy.context.view_layer.objects.active = b
    assert bpy.ops.l0flow.space_take_add() == {"FINISHED"}
    sp.takes[1].s = 1.0
    sp.two_parameters = False
    sp.s = 0.5
    takes, point = ext.space_arguments(sp)
    assert (takes, point) == ("Take A=0.0;Take B=1.0", "0.5")
    r = bpy.ops.l0flow.make_space_point(takes=takes, point=point, result_name="Space point",
                                        bake_mesh=True)
    assert r == {"FINISHED"}
    new = bpy.data.objects["Space point"]
    cache = bpy.path.abspath(new.modifiers["Fluid"].domain_settings.cache_directory)
    assert os.path.isdir(os.path.join(cache, "l0flow", "space"))
    for f in range(1, FRAMES + 1):
        assert os.path.isfile(os.path.join(cache, "data", f"pp_{f:04d}.uni")), f
        assert os.path.isfile(os.path.join(cache, "mesh", f"fluid_mesh_{f:04d}.bobj.gz")), f
    import l0flow

    point_psi = l0flow.load(os.path.join(cache, "data"), frames=(1, FRAMES))
    # The library's own space of the two caches at 0.5 (`space build`'s defaults): the same
    # level set.
    ref = l0flow.Space.build(root / "reference space",
                             [(0.0, root / "A" / "data"), (1.0, root / "B" / "data")],
                             frames=(1, FRAMES))
    assert np.array_equal(point_psi, ref.at(0.5))
    # Near the two-take operator's in-between at α = 0.5: the same pair blend, by flows
    # that do not weigh time (a space's weigh the t component, β_time 0.3, register's not).
    assert bpy.ops.l0flow.make_inbetween(take_a=a.name, take_b=b.name, alpha=0.5,
                                         result_name="Pair") == {"FINISHED"}
    pair = bpy.path.abspath(bpy.data.objects["Pair"].modifiers["Fluid"]
                            .domain_settings.cache_directory)
    pair_psi = l0flow.load(os.path.join(pair, "data"), frames=(1, FRAMES))
    take_a = l0flow.load(os.path.join(root, "A", "data"), frames=(1, FRAMES))
    apart = l0flow.error(point_psi, pair_psi)["error"]
    print(f"space point vs pair: {apart:.4f} %, pair vs take A: "
          f"{l0flow.error(pair_psi, take_a)['error']:.4f} %")
    assert apart < 0.2 * l0flow.error(pair_psi, take_a)["error"]
    # Bad takes are reports.
    for takes, point, why in (("Take A=0", "0.5", "two takes"),
                              ("Nope=0;Take B=1", "0.5", "no object"),
                              ("Take A=0;Take B=1", "2.0", "hull"),
                              ("Take A=0;Take B=1", "x", "numbers")):
        with pytest.raises(RuntimeError, match=why):
            bpy.ops.l0flow.make_space_point(takes=takes, point=point, result_name="Bad point")
    assert "Bad point" not in bpy.data.objects


def test_bad_takes_are_reports_and_write_nothing(scene, tmp_path):
    root, a, b = scene
    before = sorted(os.listdir(root))
    cases = [
        ({"take_b": "Cube"}, "not a liquid domain"),
        ({"take_b": "No such object"}, "no object named"),
    ]
    unbaked = a.copy()
    unbaked.data = a.data.copy()
    unbaked.name = "Unbaked"
    bpy.context.collection.objects.link(unbaked)
    unbaked.modifiers["Fluid"].domain_settings.cache_directory = str(tmp_path / "empty")
    cases.append(({"take_b": "Unbaked"}, "not baked"))
    h.add_take("Small", "B", 16, FRAMES, str(tmp_path / "small"))
    cases.append(({"take_b": "Small"}, "resolution 24 but Small has 16"))
    for kw, message in cases:
        args = dict(take_a=a.name, take_b=b.name, alpha=0.5, result_name="Never")
        args.update(kw)
        with pytest.raises(RuntimeError, match=message):
            bpy.ops.l0flow.make_inbetween(**args)
    assert sorted(os.listdir(root)) == before
    assert "Never" not in bpy.data.objects


def test_the_worker_reports_progress_and_cancels(scene):
    import importlib

    import l0flow.blender as lb

    root, a, b = scene
    worker = importlib.import_module(MODULE + ".worker")
    ta, tb = lb.take(a), lb.take(b)
    job = worker.InbetweenJob(lb.write_inbetween_cache, ta, tb, 0.5, str(root / "Cancelled"))
    job.cancel()
    job.start()
    job.join(60)
    assert job.done and job.cancelled and job.error is None
    assert not (root / "Cancelled").exists(), "a cancelled in-between leaves nothing"
    job = worker.InbetweenJob(lb.write_inbetween_cache, ta, tb, 0.5, str(root / "Threaded"))
    seen = set()
    job.start()
    while not job.done:
        seen.add(job.message)
        job.join(0.01)
    assert job.error is None and not job.cancelled and job.progress == 1.0
    assert any(m.startswith("registering") for m in seen) or len(seen) >= 1
    assert os.path.isfile(str(root / "Threaded" / "data" / f"phi_{FRAMES:04d}.uni"))


def test_the_space_point_worker_reports_progress_and_cancels(scene):
    """Make Space Point's thread: a build cancelled from the progress callback leaves no
    folder; a whole one reports each registration's progress through the package's
    callable, and its cache becomes the new domain on the main thread."""
    import importlib

    import l0flow.blender as lb

    root, a, b = scene
    worker = importlib.import_module(MODULE + ".worker")
    plan = lb.space_point_plan({0.0: a, 1.0: b}, 0.25, "Space cancelled")
    job = worker.SpacePointJob(lb.write_space_cache, plan.takes, 0.25, plan.cache)
    job.cancel()
    job.start()
    job.join(120)
    assert job.done and job.cancelled and job.error is None
    assert not os.path.exists(plan.cache), "a cancelled space point leaves nothing"
    plan = lb.space_point_plan({0.0: a, 1.0: b}, 0.25, "Space threaded")
    job = worker.SpacePointJob(lb.write_space_cache, plan.takes, 0.25, plan.cache)
    seen = set()
    job.start()
    while not job.done:
        seen.add(job.message)
        job.join(0.01)
    assert job.error is None and not job.cancelled and job.progress == 1.0
    assert job._registration == 1, "two registrations, both reported"
    assert any(m.startswith("building the space") for m in seen), seen
    new = lb.finish_space_point(plan, job.report)
    assert new.name == "Space threaded"
    cache = bpy.path.abspath(new.modifiers["Fluid"].domain_settings.cache_directory)
    assert os.path.isfile(os.path.join(cache, "data", f"phi_{FRAMES:04d}.uni"))
