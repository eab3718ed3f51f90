"""l0flow In-between: the liquid take between two baked liquid domains, made in Blender.

A panel in the Physics tab of a liquid domain (take A) picks take B and α; *Make
In-between* adds a new domain — a copy of take A's, at its place — whose cache folder holds
the in-between as a whole Blender cache (level set, FLIP particles, velocities), so that
*Bake Mesh* meshes it as Blender meshes its own bakes. The work is the l0flow library's
(``l0flow.blender``), bundled as a wheel; from the UI the registrations run off Blender's
main thread with progress in the status bar, and Esc cancels.
"""

import os

import bpy
from bpy.props import BoolProperty, FloatProperty, PointerProperty, StringProperty

from .worker import InbetweenJob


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


class L0FLOW_OT_make_inbetween(bpy.types.Operator):
    """Make a new liquid domain holding the in-between of two baked domains"""

    bl_idname = "l0flow.make_inbetween"
    bl_label = "Make In-between"
    bl_options = {"REGISTER", "UNDO"}

    take_a: StringProperty(name="Take A", description="Take A's domain object (α = 0)")
    take_b: StringProperty(name="Take B", description="Take B's domain object (α = 1)")
    alpha: FloatProperty(name="α", default=0.5, min=0.0, max=1.0)
    result_name: StringProperty(name="Name", default="In-between")
    bake_mesh: BoolProperty(name="Bake mesh", default=False)

    _job = None
    _timer = None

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
        self._job = InbetweenJob(lb.write_inbetween_cache, a, b, self.alpha, self._cache(a))
        self._job.start()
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
            self.report({"WARNING"}, "l0flow: in-between cancelled; nothing was added")
            return {"CANCELLED"}
        if job.error:
            self.report({"ERROR"}, job.error)
            return {"CANCELLED"}
        try:
            self._finish(context, bpy.data.objects[self.take_a])
        except BaseException as e:
            self.report({"ERROR"}, str(e) or type(e).__name__)
            return {"CANCELLED"}
        return {"FINISHED"}

    def cancel(self, context):
        if self._job is not None:
            self._job.cancel()
        self._stop(context)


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


CLASSES = (L0FLOW_Settings, L0FLOW_OT_make_inbetween, L0FLOW_PT_inbetween)


def register():
    for c in CLASSES:
        bpy.utils.register_class(c)
    bpy.types.Object.l0flow = PointerProperty(type=L0FLOW_Settings)


def unregister():
    del bpy.types.Object.l0flow
    for c in reversed(CLASSES):
        bpy.utils.unregister_class(c)
