"""l0flow In-between: the liquid take between two baked liquid domains, made in Blender.

A panel in the Physics tab of a liquid domain (take A) picks take B and α; *Make
In-between* adds a new domain — a copy of take A's, at its place — whose cache folder holds
the in-between as a whole Blender cache (level set, FLIP particles, velocities), so that
*Bake Mesh* meshes it as Blender meshes its own bakes. The work is the l0flow library's
(``l0flow.blender``), bundled as a wheel; from the UI the registrations run off Blender's
main thread with progress in the status bar, and Esc cancels.

Its *Parameter space* sub-panel makes the take at a point between several baked domains
(a wedge along one parameter, or takes over two): list the domains with their points, pick
the point, *Make Space Point*. The space (every take registered onto every other) is kept
in the new cache folder, so another point of the same domains registers nothing.
"""

import os

import bpy
from bpy.props import (BoolProperty, CollectionProperty, FloatProperty, IntProperty,
                       PointerProperty, StringProperty)

from .worker import InbetweenJob, SpacePointJob


def _lb():
    import l0flow.blender as lb

    return lb


def _is_liquid_domain(obj) -> bool:
    return _lb().fluid_modifier(obj) is not None


def _take_b_poll(self, obj):
    return obj is not bpy.context.object and _is_liquid_domain(obj)


class L0FLOW_Settings(bpy.types.PropertyGroup):
    """The panel's choices, kept on take A's object."""

    take_b: PointerProperty(
        name="Take B", type=bpy.types.Object, poll=_take_b_poll,
        description="The other baked liquid domain (α = 1)")
    alpha: FloatProperty(
        name="α", default=0.5, min=0.0, max=1.0,
        description="0 gives this take, 1 take B")
    result_name: StringProperty(
        name="Name", default="In-between", description="The new domain's name")
    bake_mesh: BoolProperty(
        name="Bake mesh", default=True,
        description="Bake Blender's mesh of the in-between once its cache is written")


class _RunsAJob:
    """The modal half of an operator whose long part is a worker job (``worker``): the
    job's progress in the status bar, Esc to cancel it, and ``_job_done(context)`` on the
    main thread once it has written its cache."""

    _job = None
    _timer = None
    _what = "job"

    def _start_job(self, context, job):
        self._job = job
        job.start()
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.1, window=context.window)
        wm.progress_begin(0, 100)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def _stop(self, context):
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        wm.progress_end()
        context.workspace.status_text_set(None)

    def modal(self, context, event):
        job = self._job
        if event.type == "ESC":
            job.cancel()
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        context.window_manager.progress_update(int(100 * job.progress))
        context.workspace.status_text_set(f"l0flow: {job.message} (Esc cancels)")
        if not job.done:
            return {"RUNNING_MODAL"}
        self._stop(context)
        if job.cancelled:
            self.report({"WARNING"}, f"l0flow: {self._what} cancelled; nothing was added")
            return {"CANCELLED"}
        if job.error:
            self.report({"ERROR"}, job.error)
            return {"CANCELLED"}
        try:
            self._job_done(context)
        except BaseException as e:
            self.report({"ERROR"}, str(e) or type(e).__name__)
            return {"CANCELLED"}
        return {"FINISHED"}

    def cancel(self, context):
        if self._job is not None:
            self._job.cancel()
        self._stop(context)


class L0FLOW_OT_make_inbetween(_RunsAJob, bpy.types.Operator):
    """Make a new liquid domain holding the in-between of two baked domains"""

    bl_idname = "l0flow.make_inbetween"
    bl_label = "Make In-between"
    bl_options = {"REGISTER", "UNDO"}

    take_a: StringProperty(name="Take A", description="Take A's domain object (α = 0)")
    take_b: StringProperty(name="Take B", description="Take B's domain object (α = 1)")
    alpha: FloatProperty(name="α", default=0.5, min=0.0, max=1.0)
    result_name: StringProperty(name="Name", default="In-between")
    bake_mesh: BoolProperty(name="Bake mesh", default=False)

    _what = "in-between"

    def _objects(self):
        objs = []
        for label, name in (("take A", self.take_a), ("take B", self.take_b)):
            ob = bpy.data.objects.get(name)
            if ob is None:
                raise _lb().BlenderError(f"no object named {name!r} for {label}")
            objs.append(ob)
        return objs

    def _cache(self, a):
        lb = _lb()
        name = self.result_name.strip() or "In-between"
        return os.path.join(os.path.dirname(a.cache.rstrip(os.sep)), bpy.path.clean_name(name))

    def _finish(self, context, obj_a):
        lb = _lb()
        a = lb.take(obj_a)
        new = lb.new_domain(obj_a, self.result_name.strip() or "In-between", self._cache(a))
        if self.bake_mesh:
            lb.bake_mesh(new)
        for ob in context.view_layer.objects:
            ob.select_set(False)
        new.select_set(True)
        context.view_layer.objects.active = new
        self.report({"INFO"}, f"{new.name}: the in-between at α = {self.alpha:.2f}")

    def execute(self, context):
        # The synchronous path: scripts, and Blender without a window.
        lb = _lb()
        try:
            obj_a, obj_b = self._objects()
            a, b = lb.take(obj_a), lb.take(obj_b)
            lb.check_pair(a, b)
            lb.write_inbetween_cache(a, b, self.alpha, self._cache(a))
            self._finish(context, obj_a)
        except BaseException as e:  # reports, never tracebacks
            self.report({"ERROR"}, str(e) or type(e).__name__)
            return {"CANCELLED"}
        return {"FINISHED"}

    def invoke(self, context, event):
        lb = _lb()
        try:
            obj_a, obj_b = self._objects()
            a, b = lb.take(obj_a), lb.take(obj_b)
            lb.check_pair(a, b)
        except BaseException as e:
            self.report({"ERROR"}, str(e) or type(e).__name__)
            return {"CANCELLED"}
        job = InbetweenJob(lb.write_inbetween_cache, a, b, self.alpha, self._cache(a))
        return self._start_job(context, job)

    def _job_done(self, context):
        self._finish(context, bpy.data.objects[self.take_a])


def _liquid_poll(self, obj):
    return _is_liquid_domain(obj)


class L0FLOW_SpaceTake(bpy.types.PropertyGroup):
    """One baked domain of a parameter space and its point."""

    domain: PointerProperty(name="Domain", type=bpy.types.Object, poll=_liquid_poll,
                            description="A baked liquid domain")
    s: FloatProperty(name="s", default=0.0, description="The take's first parameter")
    h: FloatProperty(name="h", default=0.0, description="Its second (two-parameter spaces)")


class L0FLOW_SpaceSettings(bpy.types.PropertyGroup):
    """The scene's parameter space: its domains, the point asked for."""

    takes: CollectionProperty(type=L0FLOW_SpaceTake)
    two_parameters: BoolProperty(name="Two parameters", default=True,
                                 description="Points (s, h); off: points s on a line")
    s: FloatProperty(name="s", default=0.5, description="The point's first parameter")
    h: FloatProperty(name="h", default=0.5, description="The point's second parameter")
    result_name: StringProperty(name="Name", default="Space point",
                                description="The new domain's name")
    bake_mesh: BoolProperty(name="Bake mesh", default=True,
                            description="Bake Blender's mesh of the point once its cache is written")


def _parse_point(text: str) -> tuple:
    try:
        values = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise _lb().BlenderError(f"point {text!r}: write s or s,h (numbers)") from None
    if len(values) not in (1, 2):
        raise _lb().BlenderError(f"point {text!r}: a space has one or two parameters")
    return values


def _parse_takes(text: str) -> dict:
    """``"Domain=s[,h];Other=s[,h]"`` as {point: object}."""
    takes = {}
    for item in filter(None, (x.strip() for x in text.split(";"))):
        name, eq, at = item.rpartition("=")
        if not eq:
            raise _lb().BlenderError(f"take {item!r}: write Domain=s or Domain=s,h")
        ob = bpy.data.objects.get(name)
        if ob is None:
            raise _lb().BlenderError(f"no object named {name!r} for the take at {at}")
        takes[_parse_point(at)] = ob
    return takes


class L0FLOW_OT_make_space_point(_RunsAJob, bpy.types.Operator):
    """Make a new liquid domain holding the take at a point between baked domains"""

    bl_idname = "l0flow.make_space_point"
    bl_label = "Make Space Point"
    bl_options = {"REGISTER", "UNDO"}

    takes: StringProperty(name="Takes",
                          description="The domains and their points: Domain=s,h;Other=s,h")
    point: StringProperty(name="Point", default="0.5,0.5", description="s or s,h")
    result_name: StringProperty(name="Name", default="Space point")
    bake_mesh: BoolProperty(name="Bake mesh", default=False)

    _what = "space point"
    _plan = None

    def _select(self, context, new):
        for ob in context.view_layer.objects:
            ob.select_set(False)
        new.select_set(True)
        context.view_layer.objects.active = new
        self.report({"INFO"}, f"{new.name}: the take at {self.point}")

    def execute(self, context):
        # The synchronous path: scripts, and Blender without a window.
        lb = _lb()
        try:
            takes = _parse_takes(self.takes)
            new = lb.make_space_inbetween(takes, _parse_point(self.point),
                                          result_name=self.result_name,
                                          bake_mesh_too=self.bake_mesh)
        except BaseException as e:  # reports, never tracebacks
            self.report({"ERROR"}, str(e) or type(e).__name__)
            return {"CANCELLED"}
        self._select(context, new)
        return {"FINISHED"}

    def invoke(self, context, event):
        # Building a space registers every take onto every other (minutes at 64³): in a
        # thread, with progress in the status bar and Esc to stop it.
        lb = _lb()
        try:
            at = _parse_point(self.point)
            self._plan = lb.space_point_plan(_parse_takes(self.takes), at, self.result_name)
        except BaseException as e:
            self.report({"ERROR"}, str(e) or type(e).__name__)
            return {"CANCELLED"}
        job = SpacePointJob(lb.write_space_cache, self._plan.takes, at, self._plan.cache)
        return self._start_job(context, job)

    def _job_done(self, context):
        new = _lb().finish_space_point(self._plan, self._job.report, self.bake_mesh)
        self._select(context, new)


class L0FLOW_OT_space_take_add(bpy.types.Operator):
    """Add a domain to the parameter space (the active one, if it is a liquid domain)"""

    bl_idname = "l0flow.space_take_add"
    bl_label = "Add Take"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        t = context.scene.l0flow_space.takes.add()
        if _is_liquid_domain(context.object):
            t.domain = context.object
        return {"FINISHED"}


class L0FLOW_OT_space_take_remove(bpy.types.Operator):
    """Remove a domain from the parameter space"""

    bl_idname = "l0flow.space_take_remove"
    bl_label = "Remove Take"
    bl_options = {"REGISTER", "UNDO"}

    index: IntProperty(default=-1)

    def execute(self, context):
        takes = context.scene.l0flow_space.takes
        if 0 <= self.index < len(takes):
            takes.remove(self.index)
        return {"FINISHED"}


def space_arguments(sp) -> tuple[str, str]:
    """The panel's space as the operator's ``takes`` and ``point``."""
    def at(s, h):
        return f"{s!r},{h!r}" if sp.two_parameters else f"{s!r}"
    takes = ";".join(f"{t.domain.name}={at(t.s, t.h)}" for t in sp.takes if t.domain)
    return takes, at(sp.s, sp.h)


class L0FLOW_PT_inbetween(bpy.types.Panel):
    """In the Physics tab of a liquid domain."""

    bl_label = "l0flow In-between"
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "physics"
    bl_options = {"DEFAULT_CLOSED"}

    @classmethod
    def poll(cls, context):
        return _is_liquid_domain(getattr(context, "object", None))

    def draw(self, context):
        obj = context.object
        s = obj.l0flow
        col = self.layout.column()
        col.label(text=f"Take A: {obj.name}")
        col.prop(s, "take_b")
        col.prop(s, "alpha", slider=True)
        col.prop(s, "result_name")
        col.prop(s, "bake_mesh")
        row = col.row()
        row.enabled = s.take_b is not None
        op = row.operator(L0FLOW_OT_make_inbetween.bl_idname)
        op.take_a = obj.name
        op.take_b = s.take_b.name if s.take_b else ""
        op.alpha = s.alpha
        op.result_name = s.result_name
        op.bake_mesh = s.bake_mesh


class L0FLOW_PT_space(bpy.types.Panel):
    """The take at a point between several baked domains."""

    bl_label = "Parameter space"
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "physics"
    bl_parent_id = "L0FLOW_PT_inbetween"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        sp = context.scene.l0flow_space
        col = self.layout.column()
        col.prop(sp, "two_parameters")
        for i, t in enumerate(sp.takes):
            row = col.row(align=True)
            row.prop(t, "domain", text="")
            row.prop(t, "s")
            if sp.two_parameters:
                row.prop(t, "h")
            row.operator(L0FLOW_OT_space_take_remove.bl_idname, text="", icon="X").index = i
        col.operator(L0FLOW_OT_space_take_add.bl_idname, icon="ADD")
        row = col.row(align=True)
        row.prop(sp, "s", text="Point s")
        if sp.two_parameters:
            row.prop(sp, "h", text="h")
        col.prop(sp, "result_name")
        col.prop(sp, "bake_mesh")
        takes, point = space_arguments(sp)
        row = col.row()
        row.enabled = sum(1 for t in sp.takes if t.domain) >= 2
        op = row.operator(L0FLOW_OT_make_space_point.bl_idname)
        op.takes, op.point = takes, point
        op.result_name, op.bake_mesh = sp.result_name, sp.bake_mesh


CLASSES = (L0FLOW_Settings, L0FLOW_OT_make_inbetween, L0FLOW_PT_inbetween,
           L0FLOW_SpaceTake, L0FLOW_SpaceSettings, L0FLOW_OT_make_space_point,
           L0FLOW_OT_space_take_add, L0FLOW_OT_space_take_remove, L0FLOW_PT_space)


def register():
    for c in CLASSES:
        bpy.utils.register_class(c)
    bpy.types.Object.l0flow = PointerProperty(type=L0FLOW_Settings)
    bpy.types.Scene.l0flow_space = PointerProperty(type=L0FLOW_SpaceSettings)


def unregister():
    del bpy.types.Scene.l0flow_space
    del bpy.types.Object.l0flow
    for c in reversed(CLASSES):
        bpy.utils.unregister_class(c)
