"""DSNet soft tissue for Blender: bakes or plays a motion on an SMPL body through libdsnet.

The panel (3D view > sidebar > DSNet) takes a motion (an AMASS ``.npz`` / ``.smpl`` file, or a
procedural one), a body file (empty: libdsnet's demo body), dynamics (the demo, none, or a
file), betas and a gain.

- **Bake** creates the body mesh, bakes the motion through libdsnet into a PC2 file next to the
  .blend (``<blend>_<object>.pc2``; in the temp directory while the file is unsaved) and adds a
  Mesh Cache modifier that plays it from the scene's start frame. From the UI the bake runs as a
  modal operator, one chunk per timer tick, with a progress bar in the panel and the window's
  progress cursor; Esc cancels (the partial cache and the new body are deleted). From a script
  or in background mode it runs to the end at once.
- **Live** creates the body mesh and drives it from a frame-change handler: each frame that follows
  the previous one steps the character (the soft tissue carries on); jumping back, skipping ahead
  or scrubbing resets the character at the new frame (its tissue starts at rest, as at the motion's
  first frame), so play forward from where you want to judge the motion. **Stop Live** (or
  deleting the object, or disabling the extension) removes the handler.
- **Soft Tissue on Mesh** adds dynamic offsets to the active mesh, an existing SMPL-topology body
  (the model's vertex count and order) skinned by an Armature modifier whose bones carry the
  model's joint names (``pelvis``, ``left_hip``, ...): at every frame change the pose bones'
  orientations (armature space, relative to their rest) give the SMPL pose, the pelvis bone's
  head the translation; the character steps (same reset rule as Live) and its offsets times the
  gain go into a shape key, "DSNet offsets", which the armature then skins. The rig may be z up
  (SMPL's y up rotated +90 deg about x) or y up, told apart by the mesh's extent;
  the armature object's own transform is not read.

The dsnet Python package with libdsnet inside comes with the extension as a bundled wheel
(blender_manifest.toml ``wheels``), which Blender installs into the extension's own site-packages.
"""

import sys
import tempfile
from pathlib import Path

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, FloatProperty, FloatVectorProperty, IntProperty, PointerProperty, StringProperty

NUM_BETAS = 10
_KINDS = ("walk", "run", "jump", "arms", "demo")


def _runtime():
    # Imported on first use: the dsnet wheel is installed when the extension is enabled, and a
    # failure should reach the user as an operator error, not break registration.
    from . import runtime

    return runtime


# ---------------------------------------------------------------------------------------------
# settings


class DSNetSettings(bpy.types.PropertyGroup):
    """The panel's inputs (Scene.dsnet)."""

    motion_path: StringProperty(name="Motion", subtype="FILE_PATH",
                                description="AMASS .npz or .smpl motion file; empty: the procedural motion below")
    procedural_kind: EnumProperty(name="Procedural", items=[(k, k.title(), f"dsnet.procedural {k}") for k in _KINDS],
                                  default="walk", description="The procedural motion used when no motion file is set")
    procedural_seconds: FloatProperty(name="Seconds", default=4.0, min=0.1, max=600.0,
                                      description="Length of the procedural motion")
    body_path: StringProperty(name="Body", subtype="FILE_PATH",
                              description="*.body.safetensors; empty: libdsnet's embedded demo body")
    dynamics: EnumProperty(name="Dynamics", default="DEMO", items=[
        ("DEMO", "Demo", "libdsnet's embedded demo dynamics (with the demo body)"),
        ("FILE", "File", "A *.dsnet.safetensors file made for the body"),
        ("NONE", "None", "Plain SMPL skinning, no soft tissue"),
    ])
    dynamics_path: StringProperty(name="Dynamics file", subtype="FILE_PATH", description="*.dsnet.safetensors")
    betas: FloatVectorProperty(name="Betas", size=NUM_BETAS, default=(0.0,) * NUM_BETAS, soft_min=-3.0, soft_max=3.0,
                               description="Shape coefficients (fitted to the body's count)")
    use_motion_betas: BoolProperty(name="Betas from the motion", default=False,
                                   description="Use the motion file's betas instead of the ones here")
    gain: FloatProperty(name="Gain", default=1.0, min=0.0, soft_max=3.0, description="Dynamic offsets times this")
    frame_start: IntProperty(name="Start frame", default=1, description="Scene frame of the motion's first frame")
    progress: FloatProperty(name="Progress", default=0.0, min=0.0, max=1.0, subtype="FACTOR")
    baking: BoolProperty(default=False)


def _settings_model(s: DSNetSettings):
    """The model of the panel's body and dynamics."""
    dyn = {"DEMO": "demo", "NONE": "none"}.get(s.dynamics) or bpy.path.abspath(s.dynamics_path)
    if s.dynamics == "FILE" and not s.dynamics_path:
        raise ValueError("Dynamics is File but no dynamics file is set")
    return _runtime().load_model(bpy.path.abspath(s.body_path) if s.body_path else "", dyn)


def _settings_inputs(s: DSNetSettings):
    """The model and the prepared motion of the panel's settings."""
    rt = _runtime()
    model = _settings_model(s)
    motion = rt.load_motion(bpy.path.abspath(s.motion_path) if s.motion_path else "", s.procedural_kind,
                            s.procedural_seconds)
    betas = motion.betas if (s.use_motion_betas and s.motion_path) else np.array(s.betas, np.float32)
    return model, rt.prepare(model, motion, betas)


def _body_object(context, model, prepared, name):
    """A new mesh object with the rest body of ``prepared``'s betas, linked to the scene."""
    verts, faces = _runtime().rest_mesh(model, prepared.betas)
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(verts))
    mesh.vertices.foreach_set("co", verts.ravel())
    mesh.loops.add(faces.size)
    mesh.loops.foreach_set("vertex_index", faces.ravel())
    mesh.polygons.add(len(faces))
    mesh.polygons.foreach_set("loop_start", np.arange(0, faces.size, 3, dtype=np.int32))
    mesh.polygons.foreach_set("loop_total", np.full(len(faces), 3, np.int32))
    mesh.polygons.foreach_set("use_smooth", np.ones(len(faces), bool))
    mesh.update()
    mesh.validate()
    obj = bpy.data.objects.new(name, mesh)
    context.collection.objects.link(obj)
    for o in context.view_layer.objects.selected:
        o.select_set(False)
    obj.select_set(True)
    context.view_layer.objects.active = obj
    return obj


def _set_scene_range(scene, s, prepared):
    fps = prepared.fps
    scene.render.fps = max(1, round(fps))
    scene.render.fps_base = scene.render.fps / fps
    scene.frame_start = s.frame_start
    scene.frame_end = s.frame_start + prepared.poses.shape[0] - 1


def cache_path(obj_name: str) -> Path:
    """Where a bake of ``obj_name`` goes: next to the .blend, else in the temp directory."""
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in obj_name)
    if bpy.data.filepath:
        blend = Path(bpy.data.filepath)
        return blend.parent / f"{blend.stem}_{safe}.pc2"
    return Path(tempfile.gettempdir()) / "dsnet_blender" / f"{safe}.pc2"


# ---------------------------------------------------------------------------------------------
# bake


class DSNET_OT_bake(bpy.types.Operator):
    """Create the body mesh, bake the motion through libdsnet to a PC2 cache and play it with a Mesh Cache modifier"""

    bl_idname = "dsnet.bake"
    bl_label = "Bake"
    bl_options = {"REGISTER", "UNDO"}

    _job = None
    _timer = None
    _obj_name = ""

    def _start(self, context):
        s = context.scene.dsnet
        model, prepared = _settings_inputs(s)
        obj = _body_object(context, model, prepared, "DSNet body")
        self._obj_name = obj.name
        self._job = _runtime().BakeJob(model, prepared, cache_path(obj.name), gain=s.gain)
        self._prepared = prepared
        s.baking, s.progress = True, 0.0

    def _finish(self, context):
        job, s = self._job, context.scene.dsnet
        job.close()
        obj = bpy.data.objects[self._obj_name]
        mod = obj.modifiers.new("DSNet cache", "MESH_CACHE")
        mod.cache_format = "PC2"
        mod.filepath = bpy.path.relpath(str(job.path)) if bpy.data.filepath else str(job.path)
        mod.time_mode = "FRAME"
        mod.play_mode = "SCENE"
        mod.frame_start = float(s.frame_start)
        mod.interpolation = "NONE"
        mod.forward_axis, mod.up_axis = "POS_Y", "POS_Z"  # the cache is in Blender's world already
        obj["dsnet_cache"] = str(job.path)
        obj["dsnet_engine"] = job.engine
        _set_scene_range(context.scene, s, self._prepared)
        s.baking, s.progress = False, 1.0
        self.report({"INFO"}, f"DSNet: baked {job.total} frames to {job.path} ({job.engine})")

    def _discard(self):
        """Cancels the job (deleting its partial cache) and removes the body it made."""
        if self._job is not None:
            self._job.cancel()
            self._job = None
        obj = bpy.data.objects.get(self._obj_name) if self._obj_name else None
        if obj is not None:
            mesh = obj.data
            bpy.data.objects.remove(obj)
            if mesh.users == 0:
                bpy.data.meshes.remove(mesh)

    def _fail(self, context, err):
        context.scene.dsnet.baking = False
        self.report({"ERROR"}, f"DSNet bake: {err}")
        return {"CANCELLED"}

    def execute(self, context):
        try:
            self._start(context)
            wm = context.window_manager
            wm.progress_begin(0, self._job.total)
            try:
                while not self._job.finished:
                    wm.progress_update(self._job.step())
            finally:
                wm.progress_end()
            self._finish(context)
        except Exception as err:  # every failure reaches the user as the operator's report
            self._discard()
            return self._fail(context, err)
        return {"FINISHED"}

    def invoke(self, context, event):
        if context.window is None:  # background / script: no event loop to tick a modal operator
            return self.execute(context)
        try:
            self._start(context)
        except Exception as err:
            self._discard()
            return self._fail(context, err)
        wm = context.window_manager
        wm.progress_begin(0, self._job.total)
        self._timer = wm.event_timer_add(0.01, window=context.window)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        wm, s = context.window_manager, context.scene.dsnet
        if event.type == "ESC":
            self._end_modal(context)
            self._discard()
            s.baking = False
            self.report({"WARNING"}, "DSNet bake cancelled")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        try:
            done = self._job.step()
        except Exception as err:
            self._end_modal(context)
            self._discard()
            return self._fail(context, err)
        s.progress = self._job.fraction
        wm.progress_update(done)
        for area in context.screen.areas if context.screen else ():
            if area.type == "VIEW_3D":
                area.tag_redraw()
        if self._job.finished:
            self._end_modal(context)
            self._finish(context)
            return {"FINISHED"}
        return {"RUNNING_MODAL"}

    def _end_modal(self, context):
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        wm.progress_end()


# ---------------------------------------------------------------------------------------------
# live

#: object name -> LiveDriver (plus its start frame) for the objects the handler drives.
_LIVE = {}


#: mesh object name -> (RigDriver, armature object name, bone name of each joint).
_RIGS = {}

SHAPE_KEY = "DSNet offsets"


def _drive_rig(name, scene, depsgraph):
    driver, arm_name, bones = _RIGS[name]
    obj, arm = bpy.data.objects.get(name), bpy.data.objects.get(arm_name)
    keys = obj.data.shape_keys if obj is not None and obj.type == "MESH" else None
    if arm is None or keys is None or SHAPE_KEY not in keys.key_blocks:
        _stop_rig(name)
        return
    pose = arm.evaluated_get(depsgraph or bpy.context.evaluated_depsgraph_get()).pose
    pbs = [pose.bones[b] for b in bones]
    rest = np.array([pb.bone.matrix_local.to_3x3() for pb in pbs])
    posed = np.array([pb.matrix.to_3x3() for pb in pbs])
    off = driver.frame(scene.frame_current, rest, posed, np.array(pbs[0].head))
    basis = np.empty(len(obj.data.vertices) * 3, np.float32)
    keys.reference_key.data.foreach_get("co", basis)
    keys.key_blocks[SHAPE_KEY].data.foreach_set("co", basis + off.ravel())
    obj.data.update()


def _stop_rig(name):
    entry = _RIGS.pop(name, None)
    if entry is not None:
        entry[0].close()


@bpy.app.handlers.persistent
def _on_frame_change(scene, depsgraph=None):
    for name in list(_RIGS):
        _drive_rig(name, scene, depsgraph)
    for name, (driver, start) in list(_LIVE.items()):
        obj = bpy.data.objects.get(name)
        if obj is None or obj.type != "MESH":
            _stop_live(name)
            continue
        v = driver.frame(scene.frame_current - start)
        if v is not None:
            obj.data.vertices.foreach_set("co", np.ascontiguousarray(v, np.float32).ravel())
            obj.data.update()
    if not _LIVE and not _RIGS:
        _remove_handler()


@bpy.app.handlers.persistent
def _on_load(*_args):
    # Another .blend replaces the objects: the drivers of this one go.
    for name in list(_LIVE):
        _stop_live(name)
    for name in list(_RIGS):
        _stop_rig(name)
    _remove_handler()


def _remove_handler():
    while _on_frame_change in bpy.app.handlers.frame_change_post:
        bpy.app.handlers.frame_change_post.remove(_on_frame_change)


def _stop_live(name):
    entry = _LIVE.pop(name, None)
    if entry is not None:
        entry[0].close()


def live_objects():
    """Names of the objects the frame-change handler drives (for scripts and tests)."""
    return sorted(set(_LIVE) | set(_RIGS))


def rig_driver(name):
    """The :class:`runtime.RigDriver` of mesh object ``name`` (for scripts and tests)."""
    return _RIGS[name][0]


class DSNET_OT_live(bpy.types.Operator):
    """Create the body mesh and drive it frame by frame through libdsnet (play forward; a jump back or scrubbing resets the character)"""

    bl_idname = "dsnet.live"
    bl_label = "Live"
    bl_options = {"REGISTER"}

    def execute(self, context):
        s = context.scene.dsnet
        try:
            model, prepared = _settings_inputs(s)
            obj = _body_object(context, model, prepared, "DSNet live")
            _LIVE[obj.name] = (_runtime().LiveDriver(model, prepared, gain=s.gain), s.frame_start)
        except Exception as err:
            self.report({"ERROR"}, f"DSNet live: {err}")
            return {"CANCELLED"}
        if _on_frame_change not in bpy.app.handlers.frame_change_post:
            bpy.app.handlers.frame_change_post.append(_on_frame_change)
        _set_scene_range(context.scene, s, prepared)
        context.scene.frame_set(s.frame_start)
        return {"FINISHED"}


class DSNET_OT_rig(bpy.types.Operator):
    """Add dynamic offsets to the active SMPL-topology mesh, read from its armature's pose bones (named like the model's joints) at every frame change"""

    bl_idname = "dsnet.rig"
    bl_label = "Soft Tissue on Mesh"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        s, obj = context.scene.dsnet, context.view_layer.objects.active
        try:
            rt = _runtime()
            model = _settings_model(s)
            if obj is None or obj.type != "MESH" or len(obj.data.vertices) != model.num_vertices:
                raise ValueError(f"the active object must be a mesh of the body's {model.num_vertices} vertices"
                                 + (f" ({obj.name} has {len(obj.data.vertices)})" if obj is not None and obj.type == "MESH" else ""))
            arm = next((m.object for m in obj.modifiers if m.type == "ARMATURE" and m.object is not None), None)
            if arm is None:
                raise ValueError(f"{obj.name} has no Armature modifier with an armature")
            names = model.joint_names
            missing = [n for n in names if n not in arm.pose.bones]
            if missing:
                raise ValueError(f"armature {arm.name} has no bones named {', '.join(missing)}")
            co = np.empty(len(obj.data.vertices) * 3, np.float32)
            obj.data.vertices.foreach_get("co", co)
            extent = np.ptp(co.reshape(-1, 3), axis=0)
            to_mesh = rt.Z_UP if extent[2] > extent[1] else np.eye(3, dtype=np.float32)
            driver = rt.RigDriver(model, np.array(s.betas, np.float32), gain=s.gain, to_mesh=to_mesh)
        except Exception as err:
            self.report({"ERROR"}, f"DSNet soft tissue: {err}")
            return {"CANCELLED"}
        if obj.data.shape_keys is None:
            obj.shape_key_add(name="Basis", from_mix=False)
        key = obj.data.shape_keys.key_blocks.get(SHAPE_KEY) or obj.shape_key_add(name=SHAPE_KEY, from_mix=False)
        key.value = 1.0
        _stop_rig(obj.name)
        _RIGS[obj.name] = (driver, arm.name, names)
        if _on_frame_change not in bpy.app.handlers.frame_change_post:
            bpy.app.handlers.frame_change_post.append(_on_frame_change)
        return {"FINISHED"}


class DSNET_OT_live_stop(bpy.types.Operator):
    """Stop driving the live bodies (the meshes keep their last shape)"""

    bl_idname = "dsnet.live_stop"
    bl_label = "Stop Live"

    def execute(self, context):
        for name in list(_LIVE):
            _stop_live(name)
        for name in list(_RIGS):
            _stop_rig(name)
        _remove_handler()
        return {"FINISHED"}


# ---------------------------------------------------------------------------------------------
# panel


class DSNET_PT_panel(bpy.types.Panel):
    bl_label = "DSNet soft tissue"
    bl_idname = "DSNET_PT_panel"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "DSNet"

    def draw(self, context):
        s = context.scene.dsnet
        col = self.layout.column()
        col.prop(s, "motion_path")
        if not s.motion_path:
            row = col.row(align=True)
            row.prop(s, "procedural_kind")
            row.prop(s, "procedural_seconds")
        col.prop(s, "body_path")
        col.prop(s, "dynamics")
        if s.dynamics == "FILE":
            col.prop(s, "dynamics_path")
        col.prop(s, "use_motion_betas")
        if not (s.use_motion_betas and s.motion_path):
            col.prop(s, "betas")
        col.prop(s, "gain")
        col.prop(s, "frame_start")
        if s.baking:
            col.progress(factor=s.progress, type="BAR", text=f"Baking {s.progress:.0%} (Esc cancels)")
        row = col.row(align=True)
        row.enabled = not s.baking
        row.operator(DSNET_OT_bake.bl_idname, icon="MOD_MESHDEFORM")
        row.operator(DSNET_OT_live.bl_idname, icon="PLAY")
        col.operator(DSNET_OT_rig.bl_idname, icon="ARMATURE_DATA")
        if _LIVE or _RIGS:
            col.operator(DSNET_OT_live_stop.bl_idname, icon="PAUSE")
            col.label(text="Live: play forward; jumping back resets")


_CLASSES = (DSNetSettings, DSNET_OT_bake, DSNET_OT_live, DSNET_OT_rig, DSNET_OT_live_stop, DSNET_PT_panel)


def register():
    for c in _CLASSES:
        bpy.utils.register_class(c)
    bpy.types.Scene.dsnet = PointerProperty(type=DSNetSettings)
    bpy.app.handlers.load_pre.append(_on_load)


def unregister():
    for name in list(_LIVE):
        _stop_live(name)
    for name in list(_RIGS):
        _stop_rig(name)
    _remove_handler()
    while _on_load in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.remove(_on_load)
    del bpy.types.Scene.dsnet
    for c in reversed(_CLASSES):
        bpy.utils.unregister_class(c)
    runtime = sys.modules.get(f"{__package__}.runtime")
    if runtime is not None:
        runtime.forget_models()
