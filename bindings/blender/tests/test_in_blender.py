"""The extension in a real Blender (the ``bpy`` module, headless), run by .ci/check-blender:

    BLENDER_USER_RESOURCES=<empty dir> TMPDIR=<dir> timeout 120 python test_in_blender.py dsnet-<v>.zip <work dir>

Installs the packaged zip into the isolated user directory (Blender's own extension install,
enabled on install), then checks: the dsnet package and libdsnet come from the extension's
bundled wheel; Bake on a procedural motion writes a PC2 (in the temp directory while the .blend
is unsaved, next to it once saved) whose frames equal, at several scene frames, the evaluated
mesh (Mesh Cache modifier) and the binding's own output (a character stepped frame by frame,
independent of the library's bake); the same for an AMASS file (SMPL+H, z up, 120 fps, the
file's betas); the panel's draw names only properties and operators that exist; a cancelled bake
job deletes its partial cache; a missing motion file is an operator error naming it; Live
follows the same frames forward, and a jump back restarts the character at the new frame;
disabling the extension removes its handlers. Soft Tissue on Mesh on a keyframed SMPL-named rig: the
pose read from the bones, the shape key against the library's offsets, Blender's skinning of it
against the library's. Prints ``N passed, N failed``; exits 1 on a failure.
"""

import atexit
import os
import sys
import tempfile
from pathlib import Path

import bpy
import numpy as np

ZIP, WORK = Path(sys.argv[1]).resolve(), Path(sys.argv[2]).resolve()
MODULE = "bl_ext.user_default.dsnet"
KIND, SECONDS, GAIN, START = "walk", 1.5, 1.5, 5
BETAS = [1.0, -0.5, 0.3, 0.0, 0.2, 0.0, 0.0, 0.0, 0.0, 0.1]
passed, failed = 0, 0


@atexit.register
def _no_handlers_at_exit():
    # A frame-change handler still registered when the interpreter ends (a check raised before
    # the extension was disabled) can hang the bpy module's shutdown.
    for h in list(bpy.app.handlers.frame_change_post):
        bpy.app.handlers.frame_change_post.remove(h)


def check(ok, what):
    global passed, failed
    if ok:
        passed += 1
        print(f"ok   {what}")
    else:
        failed += 1
        print(f"FAIL {what}")


def mesh_co(mesh):
    """A mesh's (or a shape key's) vertex coordinates [V, 3]."""
    points = mesh.data if isinstance(mesh, bpy.types.ShapeKey) else mesh.vertices
    a = np.empty(len(points) * 3, np.float32)
    points.foreach_get("co", a)
    return a.reshape(-1, 3)


def evaluated_co(obj):
    ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    return mesh_co(ev.data)


# --- install and enable the packaged extension into the isolated user directory ----------------
check(Path(bpy.utils.resource_path("USER")) == Path(os.environ["BLENDER_USER_RESOURCES"]).resolve(),
      f"user resources isolated in {bpy.utils.resource_path('USER')}")
r = bpy.ops.extensions.package_install_files(filepath=str(ZIP), repo="user_default", enable_on_install=True)
check(r == {"FINISHED"} and MODULE in bpy.context.preferences.addons, f"{ZIP.name} installed and enabled as {MODULE}")

import dsnet  # noqa: E402  (installed by enabling the extension)
from dsnet import _library, bake, procedural  # noqa: E402

user = Path(bpy.utils.resource_path("USER"))
check(user in Path(dsnet.__file__).parents and _library.library_path() == _library.bundled_path(),
      f"dsnet and libdsnet come from the extension's wheel ({_library.library_path()})")

# --- the reference: the binding stepping a character frame by frame -----------------------------
model = dsnet.Model(body=None, dynamics="demo")
prepared = bake.prepare(model, procedural.generate(KIND, seconds=SECONDS, fps=60.0), betas=np.float32(BETAS), up="z")
F = prepared.poses.shape[0]


def reference(first, count, prepared=prepared):
    """Frames first..first+count-1 of a character that starts at ``first``."""
    ch = model.character(prepared.betas)
    out = []
    for i in range(first, first + count):
        p, t = prepared.poses[i], prepared.trans[i]
        ch.step(p, t)
        out.append(ch.pose_with_offsets(p, t, ch.dynamic_offsets * np.float32(GAIN)).copy())
    ch.close()
    return np.array(out)


ref = reference(0, F)
plain = model.character(prepared.betas)
no_dyn = np.array([plain.pose_with_offsets(p, t, np.zeros((model.num_vertices, 3), np.float32))
                   for p, t in zip(prepared.poses, prepared.trans)])
check(np.abs(ref - no_dyn).max() > 1e-3, f"the reference has dynamics (max |offset * gain| {np.abs(ref - no_dyn).max():.4f} m)")

# --- Bake ----------------------------------------------------------------------------------------
scene = bpy.context.scene
s = scene.dsnet
s.procedural_kind, s.procedural_seconds, s.gain, s.frame_start = KIND, SECONDS, GAIN, START
s.betas = BETAS

s.motion_path = str(WORK / "no-such-motion.npz")
before = len(bpy.data.objects)
try:
    bpy.ops.dsnet.bake()
    check(False, "a missing motion file is an operator error")
except RuntimeError as e:
    check("no-such-motion.npz" in str(e) and "does not exist" in str(e) and len(bpy.data.objects) == before,
          f"a missing motion file is an operator error naming it, no object made: {str(e).strip()}")
s.motion_path = ""


def bake_and_check(label, ref=ref):
    F = len(ref)
    r = bpy.ops.dsnet.bake()
    obj = bpy.context.view_layer.objects.active
    mod = obj.modifiers.get("DSNet cache")
    path = Path(obj["dsnet_cache"])
    check(r == {"FINISHED"} and mod is not None and mod.type == "MESH_CACHE" and path.is_file(),
          f"{label}: Bake made {obj.name} with a Mesh Cache modifier on {mod.filepath if mod else None}")
    check(obj.get("dsnet_engine") == "library", f"{label}: baked by the library's bake ({obj.get('dsnet_engine')})")
    frames, start, sampling = dsnet.cache.read_pc2(path, mmap=False)
    check(frames.shape == (F, model.num_vertices, 3), f"{label}: the PC2 holds {frames.shape[0]} frames of {frames.shape[1]} vertices")
    check(scene.frame_start == START and scene.frame_end == START + F - 1 and abs(scene.render.fps / scene.render.fps_base - prepared.fps) < 1e-6,
          f"{label}: scene frames {scene.frame_start}..{scene.frame_end} at {scene.render.fps / scene.render.fps_base:g} fps")
    for i in (0, 1, F // 2, F - 1):
        scene.frame_set(START + i)
        ev = evaluated_co(obj)
        check(np.array_equal(ev, frames[i]), f"{label}: scene frame {START + i}: the evaluated mesh equals PC2 frame {i}")
        err = np.abs(frames[i] - ref[i]).max()
        check(err <= 1e-5, f"{label}: PC2 frame {i} equals the binding's step (max |diff| {err:.2e} m)")
    return obj, path


blocker = Path(tempfile.gettempdir()) / "dsnet_blender"  # a file where the cache directory goes
blocker.write_bytes(b"")
meshes = len(bpy.data.meshes)
try:
    bpy.ops.dsnet.bake()
    check(False, "an unwritable cache location is an operator error")
except RuntimeError as e:
    check("cannot write the cache" in str(e) and len(bpy.data.objects) == before and len(bpy.data.meshes) == meshes,
          f"a bake failing after the body was made removes it: {str(e).strip()}")
blocker.unlink()

obj, path = bake_and_check("unsaved")
check(Path(tempfile.gettempdir()).resolve() in path.resolve().parents, f"unsaved .blend: the cache is in the temp directory ({path})")
bpy.ops.wm.save_as_mainfile(filepath=str(WORK / "scene.blend"))
obj, path = bake_and_check("saved")
mod = obj.modifiers["DSNet cache"]
check(path.parent == WORK and path.name.startswith("scene_") and mod.filepath.startswith("//"),
      f"saved .blend: the cache is next to it, the modifier's path relative ({mod.filepath})")

# An AMASS file (SMPL+H layout, z up, 120 fps, betas in the file): read, mapped to SMPL's joints,
# resampled to the model's 60 fps and given the file's betas, as `dsnet bake` does.
amass = WORK / "arms_smplh.npz"
m = procedural.generate("arms", seconds=1.0, fps=120.0, layout="smplh")
m.betas = np.float32([0.5, 1.0, -1.0])
dsnet.motion.save_amass(amass, m)
ref_amass = reference(0, 60, bake.prepare(model, dsnet.motion.load(amass), up="z"))
s.motion_path, s.use_motion_betas = str(amass), True
bake_and_check("AMASS file", ref_amass)
s.motion_path, s.use_motion_betas = "", False

# --- Live ----------------------------------------------------------------------------------------
ext = sys.modules[MODULE]
check(bpy.ops.dsnet.live() == {"FINISHED"}, "Live started")
live = bpy.context.view_layer.objects.active
check(ext.live_objects() == [live.name] and ext._on_frame_change in bpy.app.handlers.frame_change_post,
      f"the frame-change handler drives {live.name}")
for i in range(0, 6):  # the operator showed frame 0; play forward
    scene.frame_set(START + i)
    err = np.abs(mesh_co(live.data) - ref[i]).max()
    check(err <= 1e-5, f"live forward: frame {i} equals the binding's step (max |diff| {err:.2e} m)")
restart = reference(3, 3)
for k, i in enumerate((3, 4, 5)):  # jump back to 3: the character starts afresh there
    scene.frame_set(START + i)
    err = np.abs(mesh_co(live.data) - restart[k]).max()
    check(err <= 1e-5, f"live after jumping back: frame {i} equals a character started at 3 (max |diff| {err:.2e} m)")
check(np.abs(restart[2] - ref[5]).max() > 1e-4, "a restarted character differs from the continuous one (the reset is visible)")



# --- soft tissue on an existing mesh skinned by an armature with SMPL joint names ---------------
# The rig: one bone per joint at the rest joint (z up), pointing at its first child (else up), so
# each bone has its own rest orientation; the mesh: the rest body with the model's skinning
# weights as vertex groups and an Armature modifier. The pose bones are keyframed from a y-up
# procedural motion (SMPL rotation R_j -> basis B_j^T (C R_j C^T) B_j, C = z-up).
from mathutils import Matrix  # noqa: E402

rt = sys.modules[MODULE + ".runtime"]
C = rt.Z_UP.astype(np.float64)
RIG_START, K = 200, 8
names, parents = model.joint_names, model.parents
rig_prep = bake.prepare(model, procedural.generate("jump", seconds=1.0, fps=60.0), betas=np.float32(BETAS), up="y")
ch = model.character(rig_prep.betas)
ch.step(np.zeros(3 * model.num_joints, np.float32), np.zeros(3, np.float32))
joints_z = ch.rest_joints.astype(np.float64) @ C.T
ch.close()
arm = bpy.data.objects.new("SMPL rig", bpy.data.armatures.new("SMPL rig"))
scene.collection.objects.link(arm)
bpy.context.view_layer.objects.active = arm
bpy.ops.object.mode_set(mode="EDIT")
for j, n in enumerate(names):
    eb = arm.data.edit_bones.new(n)
    eb.head = joints_z[j]
    kids = [k for k in range(len(names)) if parents[k] == j]
    eb.tail = joints_z[kids[0]] if kids else joints_z[j] + np.array([0.0, 0.0, 0.05])
    if parents[j] >= 0:
        eb.parent = arm.data.edit_bones[names[parents[j]]]
bpy.ops.object.mode_set(mode="OBJECT")
verts, faces = rt.rest_mesh(model, rig_prep.betas)
mesh = bpy.data.meshes.new("SMPL mesh")
mesh.from_pydata(verts.tolist(), [], faces.tolist())
body = bpy.data.objects.new("SMPL mesh", mesh)
scene.collection.objects.link(body)
indptr, wj, ww = model.skinning_weights_sparse()
groups = [body.vertex_groups.new(name=n) for n in names]
for v in range(model.num_vertices):
    for e in range(indptr[v], indptr[v + 1]):
        groups[wj[e]].add([v], float(ww[e]), "REPLACE")
body.modifiers.new("Armature", "ARMATURE").object = arm
B = np.array([np.array(arm.data.bones[n].matrix_local.to_3x3()) for n in names])
for i in range(K):
    aa = rig_prep.poses[i].reshape(-1, 3).astype(np.float64)
    for j, n in enumerate(names):
        pb = arm.pose.bones[n]
        pb.rotation_mode = "QUATERNION"
        Rj = np.array(Matrix.Rotation(float(np.linalg.norm(aa[j])), 3, aa[j] if np.linalg.norm(aa[j]) > 0 else (1, 0, 0)))
        pb.rotation_quaternion = Matrix((B[j].T @ (C @ Rj @ C.T) @ B[j]).tolist()).to_quaternion()
        pb.keyframe_insert("rotation_quaternion", frame=RIG_START + i)
    pb = arm.pose.bones[names[0]]
    pb.location = B[0].T @ (C @ rig_prep.trans[i].astype(np.float64))
    pb.keyframe_insert("location", frame=RIG_START + i)
try:  # the armature itself is active: refused, naming what is needed
    bpy.ops.dsnet.rig()
    check(False, "Soft Tissue on Mesh refuses an active object that is not the body's mesh")
except RuntimeError as e:
    check("must be a mesh of the body's 6890 vertices" in str(e), f"Soft Tissue on Mesh refuses a non-mesh: {str(e).strip()}")
bpy.context.view_layer.objects.active = body
check(bpy.ops.dsnet.rig() == {"FINISHED"} and body.name in ext.live_objects(), f"Soft Tissue on Mesh drives {body.name} from {arm.name}")
rig_ref = model.character(rig_prep.betas)
key = body.data.shape_keys.key_blocks["DSNet offsets"]
largest = 0.0
for i in range(K):
    scene.frame_set(RIG_START + i)
    drv = ext.rig_driver(body.name)
    perr = max(np.abs(drv.pose - rig_prep.poses[i]).max(), np.abs(drv.trans - rig_prep.trans[i]).max())
    rig_ref.step(rig_prep.poses[i], rig_prep.trans[i])
    want = (rig_ref.dynamic_offsets.astype(np.float64) * GAIN) @ C.T
    got = mesh_co(key) - mesh_co(body.data.shape_keys.reference_key)
    err = np.abs(got - want).max()
    largest = max(largest, np.abs(want).max())
    check(perr < 1e-5 and err < 1e-5,
          f"rig frame {i}: the bones give the motion's pose (max |diff| {perr:.1e}), the shape key its offsets * gain (max |diff| {err:.1e} m)")
check(largest > 1e-3, f"the rig's offsets are not zero (max {largest:.4f} m)")
# The armature skins the shape key as the library skins the offsets (linear blend skinning).
with_key = evaluated_co(body)
key.value = 0.0
without = evaluated_co(body)
key.value = 1.0
p, t = rig_prep.poses[K - 1], rig_prep.trans[K - 1]
lib_skinned = (rig_ref.pose_with_offsets(p, t, rig_ref.dynamic_offsets * np.float32(GAIN)).astype(np.float64)
               - rig_ref.pose_with_offsets(p, t, np.zeros((model.num_vertices, 3), np.float32))) @ C.T
err = np.abs((with_key - without) - lib_skinned).max()
check(err < 1e-5, f"Blender's armature skins the offsets as the library does (max |diff| {err:.1e} m)")
rig_ref.close()

# --- the panel draws (headless Blender has no regions: a recording layout checks every property
# and operator it names) and a cancelled bake leaves no file -------------------------------------
class Layout:
    def __init__(self, seen):
        self.seen, self.enabled = seen, True

    def column(self, **_kw):
        return self

    row = column

    def prop(self, data, name, **_kw):
        self.seen.append(("prop", name, name in data.bl_rna.properties))

    def operator(self, idname, **_kw):
        group, op = idname.split(".")
        self.seen.append(("operator", idname, hasattr(getattr(bpy.ops, group), op)))

    def progress(self, **kw):
        self.seen.append(("progress", kw.get("text", ""), 0.0 <= kw["factor"] <= 1.0))

    def label(self, **kw):
        self.seen.append(("label", kw.get("text", ""), True))


class Panel:
    pass


seen = []
panel = Panel()
panel.layout = Layout(seen)
s.baking, s.progress, s.dynamics = True, 0.25, "FILE"
ext.DSNET_PT_panel.draw(panel, bpy.context)
s.baking, s.dynamics = False, "DEMO"
kinds = {k for k, _, _ in seen}
check(all(ok for _, _, ok in seen) and {"prop", "operator", "progress", "label"} <= kinds,
      f"the panel draws {len(seen)} items, each property and operator exists: {[n for _, n, _ in seen]}")

job = rt.BakeJob(model, prepared, WORK / "cancelled.pc2", gain=GAIN, chunk=16)
job.step()
partial = dsnet.cache.read_pc2(job.path, mmap=False)[0].shape[0]
job.cancel()
check(partial == 16 and not job.path.exists(), "a bake job writes whole chunks; cancelling deletes the partial cache")

# --- disabling removes the handlers --------------------------------------------------------------
bpy.ops.preferences.addon_disable(module=MODULE)
ours = [h for h in list(bpy.app.handlers.frame_change_post) + list(bpy.app.handlers.load_pre)
        if getattr(h, "__module__", "").startswith(MODULE)]
check(MODULE not in bpy.context.preferences.addons and not ours and not hasattr(bpy.types.Scene, "dsnet"),
      "disabling the extension removes its handlers and settings")
shape = mesh_co(live.data).copy()
scene.frame_set(START + 10)
check(np.array_equal(mesh_co(live.data), shape), "after disabling, frame changes no longer move the live mesh")

plain.close()
model.close()
print(f"\n{passed} passed, {failed} failed")
sys.exit(1 if failed else 0)
