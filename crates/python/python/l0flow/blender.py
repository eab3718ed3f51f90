"""In-betweens in Blender: a new liquid domain whose cache is the in-between of two baked
domains, meshed by Blender's own mesher.

Run inside Blender (``bpy``)::

    import bpy, l0flow.blender as lb
    a, b = bpy.data.objects["Take A"], bpy.data.objects["Take B"]
    half = lb.make_inbetween(a, b, alpha=0.5, result_name="In-between", bake_mesh=True)

The takes are liquid domains baked with *Cache Type: Modular* (or *All*) and *Is
Resumable* (without it Blender writes no ``phi``), in one *Data File Format* (Uni Cache or
OpenVDB), of one resolution and frame range. The new domain is a copy of take A's object and settings, at A's place, with
its own cache folder: ``data/`` holds the whole in-between cache l0flow writes (the level
set, the FLIP particles and velocities carried along the material flow, flags, the
scene's obstacles), so Blender's *Bake Mesh* meshes it as it meshes its own takes. The two
registrations are kept in the new cache folder's ``l0flow/``: another α for the same takes
does not register again.

A wedge of baked domains — takes at points of one or two parameters — gives the take at
any point between them (:func:`make_space_inbetween`, an :class:`l0flow.Space` built in
the new cache folder's ``l0flow/space``)::

    corners = {(0, 0): bpy.data.objects["s0_h0"], (1, 0): bpy.data.objects["s1_h0"],
               (0, 1): bpy.data.objects["s0_h1"], (1, 1): bpy.data.objects["s1_h1"]}
    mid = lb.make_space_inbetween(corners, (0.5, 0.5), bake_mesh_too=True)

Errors are :class:`BlenderError` (a ``ValueError``) with a message for a report; nothing
is written before the takes are checked.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

from . import _l0flow as _core
from .space import Space


class BlenderError(ValueError):
    """A take or setting that cannot make an in-between, in words for a Blender report."""


@dataclass(frozen=True)
class Take:
    """A baked liquid domain, as the in-between reads it."""

    name: str
    cache: str
    """The domain's cache folder (absolute)."""
    data: str
    """Its ``data/`` folder."""
    frame_start: int
    frame_end: int
    resolution: int
    data_format: str


def _bpy():
    import bpy  # type: ignore[import-not-found]  # Blender's own module

    return bpy


def fluid_modifier(obj):
    """The object's Fluid modifier, when it is a liquid domain; else None."""
    if obj is None or getattr(obj, "modifiers", None) is None:
        return None
    for md in obj.modifiers:
        if md.type == "FLUID" and md.fluid_type == "DOMAIN":
            if md.domain_settings.domain_type == "LIQUID":
                return md
    return None


def _frame_files(data_format: str, frame: int) -> tuple[str, str]:
    """The file that says a frame has data, and the one holding its level set."""
    if data_format == "OPENVDB":
        f = f"fluid_data_{frame:04d}.vdb"
        return f, f
    return f"pp_{frame:04d}.uni", f"phi_{frame:04d}.uni"


def take(obj) -> Take:
    """Checks that ``obj`` is a liquid domain with a complete, resumable bake (Uni Cache or
    OpenVDB)."""
    bpy = _bpy()
    md = fluid_modifier(obj)
    name = getattr(obj, "name", str(obj))
    if md is None:
        raise BlenderError(f"{name} is not a liquid domain (Physics: Fluid, Type Domain, Liquid)")
    ds = md.domain_settings
    cache = os.path.abspath(bpy.path.abspath(ds.cache_directory))
    data = os.path.join(cache, "data")
    start, end = ds.cache_frame_start, ds.cache_frame_end
    fmt = ds.cache_data_format
    if fmt not in ("UNI", "OPENVDB"):
        raise BlenderError(
            f"{name}: its cache format is {fmt}; l0flow reads Uni Cache and OpenVDB bakes "
            "(Cache > Format)"
        )
    if not os.path.isdir(data):
        raise BlenderError(f"{name} is not baked: {data} does not exist (Bake Data first)")
    missing = [f for f in range(start, end + 1)
               if not os.path.isfile(os.path.join(data, _frame_files(fmt, f)[0]))]
    if missing:
        raise BlenderError(
            f"{name} is not baked over its frame range {start}..{end}: no data for frame "
            f"{missing[0]} in {data} (Bake Data first)"
        )
    if not ds.cache_resumable:
        # Without it Blender keeps no level set (UNI: no phi files; OpenVDB: no phi grid).
        raise BlenderError(
            f"{name}: its bake has no level set (phi): bake it with Cache > Is Resumable "
            "on, or Blender writes no phi"
        )
    no_phi = [f for f in range(start, end + 1)
              if not os.path.isfile(os.path.join(data, _frame_files(fmt, f)[1]))]
    if no_phi:
        raise BlenderError(
            f"{name}: its bake has no level set (phi) for frame {no_phi[0]}: bake it with "
            "Cache > Is Resumable on, or Blender writes no phi"
        )
    return Take(name, cache, data, start, end, ds.resolution_max, fmt)


def check_pair(a: Take, b: Take) -> None:
    """Two takes an in-between can be made of: one resolution, one frame range."""
    if a.resolution != b.resolution:
        raise BlenderError(
            f"{a.name} has resolution {a.resolution} but {b.name} has {b.resolution}: "
            "bake both at one resolution"
        )
    if (a.frame_start, a.frame_end) != (b.frame_start, b.frame_end):
        raise BlenderError(
            f"{a.name} spans frames {a.frame_start}..{a.frame_end} but {b.name} spans "
            f"{b.frame_start}..{b.frame_end}: bake both over one frame range"
        )
    if a.data_format != b.data_format:
        raise BlenderError(
            f"{a.name} is baked as {a.data_format} but {b.name} as {b.data_format}: bake both "
            "in one Data File Format"
        )
    if os.path.samefile(a.cache, b.cache):
        raise BlenderError(f"{a.name} and {b.name} share one cache folder: they are one take")


def _flows(a: Take, b: Take, folder: str, progress: Callable | None) -> tuple:
    """The two registrations, kept in ``folder`` and reused while the takes are unchanged."""
    os.makedirs(folder, exist_ok=True)
    stamp = os.path.join(folder, "takes.json")

    def signature(t: Take) -> dict[str, Any]:
        files = sorted(os.listdir(t.data))
        stem = "fluid_data_" if t.data_format == "OPENVDB" else "phi_"
        phi = [f for f in files if f.startswith(stem)]
        newest = max(os.path.getmtime(os.path.join(t.data, f)) for f in phi)
        return {"cache": t.cache, "phi_files": len(phi), "newest": newest,
                "frames": [t.frame_start, t.frame_end]}

    want = {"a": signature(a), "b": signature(b), "l0flow": _core.__version__}
    ab, ba = os.path.join(folder, "a2b.npz"), os.path.join(folder, "b2a.npz")
    have = None
    if os.path.isfile(stamp) and os.path.isfile(ab) and os.path.isfile(ba):
        try:
            with open(stamp) as f:
                have = json.load(f)
        except (OSError, ValueError):
            have = None
    if have == want:
        return _core.load_flow(ab), _core.load_flow(ba)
    frames = (a.frame_start, a.frame_end)
    fab = _core.register(a.data, b.data, frames=frames, progress=progress)
    fab.save(ab)
    fba = _core.register(b.data, a.data, frames=frames, progress=progress)
    fba.save(ba)
    with open(stamp, "w") as f:
        json.dump(want, f, indent=1)
    return fab, fba


def write_inbetween_cache(a: Take, b: Take, alpha: float, cache: str,
                          progress: Callable | None = None) -> dict[str, Any]:
    """Writes the in-between of two takes at ``alpha`` as a Blender cache folder
    ``cache`` (``data/``, ``config/``; an existing ``data/`` and ``mesh/`` there are
    replaced), registering the takes first unless ``cache/l0flow/`` holds their flows.
    Returns the in-between's report (``l0flow interpolate``'s)."""
    check_pair(a, b)
    if not 0.0 <= alpha <= 1.0:
        raise BlenderError(f"alpha {alpha} is outside [0, 1]")
    created = _writable(cache)
    work = os.path.join(cache, "l0flow")
    out = os.path.join(work, "out")
    try:
        fab, fba = _flows(a, b, work, progress)
        shutil.rmtree(out, ignore_errors=True)
        report = _core.interpolate(a.data, b.data, fab, fba, alpha=alpha, out=out,
                                   frames=(a.frame_start, a.frame_end),
                                   format="vdb" if a.data_format == "OPENVDB" else "uni")
    except BaseException:
        # Interrupted or failed: a folder made for it goes again, an old one keeps its cache.
        if created:
            shutil.rmtree(cache, ignore_errors=True)
        else:
            shutil.rmtree(out, ignore_errors=True)
        raise
    # Only now, with the whole in-between made, is the cache's old content replaced.
    _replace_cache(cache, os.path.join(out, f"alpha_{alpha:.2f}"))
    shutil.rmtree(out, ignore_errors=True)
    return report


def _replace_cache(cache: str, made: str) -> None:
    """Moves a made cache folder's ``data/`` and ``config/`` into ``cache``, replacing its
    old ``data/``, ``config/`` and ``mesh/``."""
    for part in ("data", "config", "mesh"):
        shutil.rmtree(os.path.join(cache, part), ignore_errors=True)
    for part in ("data", "config"):
        if os.path.isdir(os.path.join(made, part)):
            shutil.move(os.path.join(made, part), os.path.join(cache, part))


def _writable(cache: str) -> bool:
    """Makes ``cache`` (if it is not there) and checks it can be written; whether it was
    made here."""
    created = not os.path.exists(cache)
    try:
        os.makedirs(cache, exist_ok=True)
        probe = os.path.join(cache, ".l0flow-write-test")
        with open(probe, "w"):
            pass
        os.remove(probe)
    except OSError as e:
        raise BlenderError(f"cannot write the cache folder {cache}: {e.strerror or e}") from e
    return created


def write_space_cache(takes: Sequence[tuple[Any, Take]], at: Any, cache: str,
                      progress: Any = False) -> dict[str, Any]:
    """Writes the in-between at the point ``at`` of baked takes at points (``(point,
    Take)`` pairs; one or two parameters) as a Blender cache folder ``cache``, building
    their parameter space in ``cache/l0flow/space`` first unless it is there for the same
    takes. Returns the point's report (``l0flow space at``'s). ``progress`` is
    ``Space.build``'s (a callable that raises stops the build). On any error, a cancel
    included, a cache folder this call made is removed whole. Touches no ``bpy``: it may
    run off Blender's main thread."""
    if len(takes) < 2:
        raise BlenderError("a parameter space needs two takes or more")
    first = takes[0][1]
    for _, t in takes[1:]:
        check_pair(first, t)
    created = _writable(cache)
    work = os.path.join(cache, "l0flow")
    folder, out = os.path.join(work, "space"), os.path.join(work, "out")
    stamp = os.path.join(work, "space_takes.json")
    want = [[list(p) if isinstance(p, (tuple, list)) else [p], t.cache] for p, t in takes]
    try:
        os.makedirs(work, exist_ok=True)
        try:
            with open(stamp) as f:
                same = json.load(f) == want
        except (OSError, ValueError):
            same = False
        if not same:
            # Other takes than the space there was built of: build afresh.
            shutil.rmtree(folder, ignore_errors=True)
            with open(stamp, "w") as f:
                json.dump(want, f)
        sp = Space.build(folder, [(p, t.data) for p, t in takes],
                         frames=(first.frame_start, first.frame_end), progress=progress)
        shutil.rmtree(out, ignore_errors=True)
        report = sp.at(at, out=out, format="vdb" if first.data_format == "OPENVDB" else "uni")
    except BaseException:
        if created:
            shutil.rmtree(cache, ignore_errors=True)
        else:
            shutil.rmtree(out, ignore_errors=True)
        raise
    point = report["points"][0]
    _replace_cache(cache, os.path.dirname(point["written"]))
    shutil.rmtree(out, ignore_errors=True)
    return report


def make_space_inbetween(takes: Mapping[Any, Any], at: Any, result_name: str = "Space point",
                         bake_mesh_too: bool = False, cache_directory: str | None = None,
                         progress: Any = False):
    """Makes the domain of the take at the point ``at`` between baked liquid domains
    (``takes`` maps each domain's point — a number, or ``(s, h)`` — to the domain object).

    The new domain copies the settings of the take nearest the point (the largest
    weight); its cache folder is ``cache_directory`` or a folder named after it beside that
    take's cache. With ``bake_mesh_too`` Blender's mesh is baked as well. Returns the new
    object. It is :func:`space_point_plan`, :func:`write_space_cache` and
    :func:`finish_space_point` in turn (the extension runs the middle one in a thread)."""
    plan = space_point_plan(takes, at, result_name, cache_directory)
    report = write_space_cache(plan.takes, at, plan.cache, progress)
    return finish_space_point(plan, report, bake_mesh_too)


class SpacePointPlan:
    """What :func:`space_point_plan` resolved: the domains, their takes, the point's
    name and cache folder."""

    def __init__(self, objects: list[Any], takes: list[tuple[Any, Take]], name: str,
                 cache: str, nearest: int):
        self.objects = objects
        self.takes = takes
        self.name = name
        self.cache = cache
        self.nearest = nearest


def space_point_plan(takes: Mapping[Any, Any], at: Any, result_name: str = "Space point",
                     cache_directory: str | None = None) -> SpacePointPlan:
    """The domains' takes checked (one grid, one format, baked) and the new domain's name
    and cache folder, on Blender's main thread: :func:`make_space_inbetween`'s first part."""
    bpy = _bpy()
    items = list(takes.items())
    checked = [(p, take(obj)) for p, obj in items]
    if len(checked) < 2:
        raise BlenderError("a parameter space needs two takes or more")
    for _, t in checked[1:]:
        check_pair(checked[0][1], t)
    # The nearest take, by the space's weights once it is built: first by distance.
    def dist(p):
        pp = p if isinstance(p, (tuple, list)) else (p,)
        aa = at if isinstance(at, (tuple, list)) else (at,)
        return sum((float(x) - float(y)) ** 2 for x, y in zip(pp, aa))
    k = min(range(len(items)), key=lambda i: dist(items[i][0]))
    near = checked[k][1]
    name = result_name.strip() or "Space point"
    cache = os.path.abspath(cache_directory or os.path.join(
        os.path.dirname(near.cache.rstrip(os.sep)), bpy.path.clean_name(name)))
    for _, t in checked:
        if os.path.abspath(t.cache) == cache:
            raise BlenderError(f"the in-between's cache folder {cache} is {t.name}'s")
    return SpacePointPlan([obj for _, obj in items], checked, name, cache, k)


def finish_space_point(plan: SpacePointPlan, report: dict[str, Any], bake_mesh_too: bool = False):
    """The new domain of a written point (:func:`write_space_cache`'s report), a copy of the
    heaviest take's, on Blender's main thread: :func:`make_space_inbetween`'s last part."""
    w = report["points"][0]["weights"]
    heaviest = max(range(len(w)), key=lambda i: w[i]) if w else plan.nearest
    new = new_domain(plan.objects[heaviest], plan.name, plan.cache)
    if bake_mesh_too:
        bake_mesh(new)
    return new


def new_domain(obj_a, name: str, cache: str):
    """A copy of take A's domain object and settings, at A's place, pointing at ``cache``.

    The cache folder is set before anything else: a Fluid setting changed while a domain
    points at a baked cache makes Blender delete that bake."""
    bpy = _bpy()
    new = obj_a.copy()
    new.data = obj_a.data.copy()
    new.name = name
    ds = fluid_modifier(new).domain_settings
    ds.cache_directory = cache
    for coll in obj_a.users_collection:
        coll.objects.link(new)
    if ds.cache_type == "REPLAY":
        # Replay re-simulates over the cache; the in-between is meshed from its bake.
        ds.cache_type = "MODULAR"
    ds.use_mesh = True
    bpy.context.view_layer.update()
    return new


def bake_mesh(obj) -> None:
    """Bakes Blender's mesh of a domain's cache (all its frames), replacing an old one."""
    bpy = _bpy()
    ds = fluid_modifier(obj).domain_settings
    cache = os.path.abspath(bpy.path.abspath(ds.cache_directory))
    # A mesh bake resumes where the last one paused: start afresh.
    shutil.rmtree(os.path.join(cache, "mesh"), ignore_errors=True)
    ds.cache_frame_pause_mesh = 0
    ds.cache_frame_pause_data = ds.cache_frame_end
    scene = bpy.context.scene
    view_layer = bpy.context.view_layer
    with bpy.context.temp_override(scene=scene, view_layer=view_layer, active_object=obj,
                                   object=obj, selected_objects=[obj]):
        result = bpy.ops.fluid.bake_mesh()
    if "FINISHED" not in result:
        raise BlenderError(f"{obj.name}: Blender's mesh bake did not finish ({result})")


def make_inbetween(take_a, take_b, alpha: float = 0.5, result_name: str = "In-between",
                   bake_mesh_too: bool = False, cache_directory: str | None = None,
                   progress: Callable | None = None):
    """Makes the in-between domain of two baked liquid domains (objects) at ``alpha``.

    The new domain copies take A's object and settings; its cache folder is
    ``cache_directory`` or a folder named after it beside A's cache. With
    ``bake_mesh_too`` Blender's mesh is baked as well. Returns the new object."""
    bpy = _bpy()
    a, b = take(take_a), take(take_b)
    check_pair(a, b)
    name = result_name.strip() or "In-between"
    cache = os.path.abspath(cache_directory or os.path.join(
        os.path.dirname(a.cache.rstrip(os.sep)), bpy.path.clean_name(name)))
    for t in (a, b):
        if os.path.abspath(t.cache) == cache:
            raise BlenderError(f"the in-between's cache folder {cache} is {t.name}'s")
    write_inbetween_cache(a, b, alpha, cache, progress)
    new = new_domain(take_a, name, cache)
    if bake_mesh_too:
        bake_mesh(new)
    return new
