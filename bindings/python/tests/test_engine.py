"""Engine meshes and output frames from the binding (dsnet.engine): a seam-split remap of the demo
body, interleaved vertex buffers against the plain outputs, the frames against the body's own axes,
transforms, winding and the root helpers. The references are numpy computations on the plain
outputs (``ch.vertices``, ``ch.normals``, ...), independent of the code under test."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

PYTHON_DIR = Path(__file__).resolve().parents[1]  # bindings/python
sys.path.insert(0, str(PYTHON_DIR))

import dsnet  # noqa: E402
from dsnet import engine  # noqa: E402
from dsnet_testutil import skip_without_library  # noqa: E402

pytestmark = skip_without_library()

# SMPL -> engine: (axis matrix P, scale s), engine = s P smpl, written out from the conventions.
FRAMES = {
    "smpl": (np.eye(3), 1.0),
    "unity": (np.diag([-1.0, 1.0, 1.0]), 1.0),
    "unreal": (np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]), 100.0),
}


@pytest.fixture(scope="module")
def stepped():
    model = dsnet.Model(dynamics="demo")
    ch = model.character([0.5, -0.3])
    for f in range(3):
        pose = 0.3 * np.sin(0.37 * np.arange(72) + 0.21 * f)
        ch.step(pose, [0.1 * f, 0.02, 0.3 * f])
    return model, ch


def seam_split(positions, faces):
    """Split along x = 0: faces with centroid x > 0 keep their vertices, the others use copies of
    the shared ones; engine vertices are the model's reversed, then the copies."""
    v = len(positions)
    left = positions[faces].mean(axis=1)[:, 0] > 0
    on_left = np.zeros(v, bool)
    on_right = np.zeros(v, bool)
    on_left[faces[left].ravel()] = True
    on_right[faces[~left].ravel()] = True
    shared = np.flatnonzero(on_left & on_right)
    order = np.arange(v)[::-1]
    indices = np.concatenate([order, shared])
    first = np.empty(v, np.int64)
    first[order] = np.arange(v)
    copy = np.full(v, -1)
    copy[shared] = v + np.arange(len(shared))
    engine_faces = first[faces]
    right = engine_faces[~left]
    orig = faces[~left]
    right[copy[orig] >= 0] = copy[orig][copy[orig] >= 0]
    engine_faces[~left] = right
    return indices, engine_faces, len(shared)


def test_a_seam_split_remap_gives_the_model_outputs_in_engine_order(stepped):
    model, ch = stepped
    indices, engine_faces, shared = seam_split(ch.shaped_template, model.faces)
    assert shared > 50
    with dsnet.VertexRemap(model, indices) as remap:
        assert len(remap) == model.num_vertices + shared
        verts = ch.vertices_remapped(remap)
        np.testing.assert_array_equal(verts, ch.vertices[indices])
        np.testing.assert_array_equal(verts[engine_faces], ch.vertices[model.faces])  # the same mesh
        np.testing.assert_array_equal(ch.normals_remapped(remap), ch.normals[indices])
        offsets = ch.dynamic_offsets_remapped(remap)
        assert np.abs(offsets).max() > 0
        np.testing.assert_array_equal(offsets, ch.dynamic_offsets[indices])
        buf = ch.vertex_buffer(stride=24, normal_offset=12, normal_format="f32", remap=remap)
        floats = buf.view(np.float32).reshape(-1, 6)
        np.testing.assert_array_equal(floats[:, :3], verts)
        np.testing.assert_array_equal(floats[:, 3:], ch.normals[indices])
    with pytest.raises(dsnet.Error) as e:
        ch.vertices_remapped(remap)
    assert "closed" in e.value.message


def test_remap_errors_name_the_problem(stepped):
    model, ch = stepped
    with pytest.raises(dsnet.Error) as e:
        dsnet.VertexRemap(model, [0, 1, model.num_vertices])
    assert e.value.status == "INVALID_ARGUMENT" and "engine vertex 2 maps to model vertex 6890" in e.value.message
    with pytest.raises(dsnet.Error) as e:
        dsnet.VertexRemap(model, [])
    assert "empty" in e.value.message
    with pytest.raises(dsnet.Error):
        dsnet.VertexRemap(model, [-1])
    with pytest.raises(TypeError):
        dsnet.VertexRemap(model, [0.5])


@pytest.mark.parametrize("frame", sorted(FRAMES))
@pytest.mark.parametrize("formats", [("f32", "f32"), ("f16", "f16"), ("f32", None)])
def test_vertex_buffers_match_the_plain_outputs(stepped, frame, formats):
    model, ch = stepped
    p_fmt, n_fmt = formats
    P, s = FRAMES[frame]
    want_p = (s * ch.vertices.astype(np.float64) @ P.T).astype(np.float32)
    want_n = (ch.normals.astype(np.float64) @ P.T).astype(np.float32)
    stride = 33
    out = np.full((model.num_vertices, stride), 0xAB, np.uint8)
    ch.write_vertex_buffer(out, stride=stride, position_offset=1, position_format=p_fmt,
                           normal_offset=19, normal_format=n_fmt, frame=frame)
    dt = {"f32": np.float32, "f16": np.float16}
    pos = out[:, 1:1 + 3 * np.dtype(dt[p_fmt]).itemsize].copy().view(dt[p_fmt])
    tol = 1e-6 * s if p_fmt == "f32" else np.abs(want_p) * 2.0 ** -11 + 1e-7
    np.testing.assert_array_less(np.abs(pos.astype(np.float32) - want_p), tol + 1e-7 * s)
    if n_fmt:
        nrm = out[:, 19:19 + 3 * np.dtype(dt[n_fmt]).itemsize].copy().view(dt[n_fmt])
        np.testing.assert_allclose(nrm.astype(np.float32), want_n, atol=2.5e-4 if n_fmt == "f16" else 1e-7)
        untouched = np.concatenate([out[:, :1], out[:, 19 + 3 * np.dtype(dt[n_fmt]).itemsize:]], axis=1)
    else:
        untouched = np.concatenate([out[:, :1], out[:, 1 + 3 * np.dtype(dt[p_fmt]).itemsize:]], axis=1)
    assert (untouched == 0xAB).all()


def test_bad_layouts_raise_naming_the_field(stepped):
    model, ch = stepped
    with pytest.raises(dsnet.Error) as e:
        ch.vertex_buffer(stride=8)
    assert "layout.position_offset is 0" in e.value.message and "layout.stride 8" in e.value.message
    with pytest.raises(dsnet.Error) as e:
        ch.write_vertex_buffer(bytearray(12 * model.num_vertices - 1), stride=12)
    assert e.value.status == "BUFFER_TOO_SMALL" and "bytes" in e.value.message
    with pytest.raises(ValueError):
        ch.vertex_buffer(stride=12, frame="blender")
    with pytest.raises(ValueError):
        ch.vertex_buffer(stride=12, position_format="f64")


def test_frames_match_the_engines_axes_on_the_demo_body():
    model = dsnet.Model()
    ch = model.character()
    ch.step(np.zeros(72), [0.0, 0.0, 0.0])
    names = model.joint_names
    j = dict(zip(names, ch.joints))
    up = j["head"] - j["pelvis"]
    forward = j["left_foot"] - j["left_ankle"]
    left = j["left_hip"] - j["right_hip"]
    assert up[1] > 0.3 and forward[2] > 0.05 and left[0] > 0.1  # SMPL: y up, faces +z, left +x
    u = engine.convert_directions(np.stack([up, forward, left]), "unity")
    assert u[0, 1] > 0.3 and u[1, 2] > 0.05 and u[2, 0] < -0.1  # Unity: y up, forward +z, right +x
    r = engine.convert_directions(np.stack([up, forward, left]), "unreal")
    assert r[0, 2] > 0.3 and r[1, 0] > 0.05 and r[2, 1] < -0.1  # Unreal: z up, forward +X, right +Y
    cm = engine.convert_points(ch.vertices, "unreal")
    assert 160 < np.ptp(cm[:, 2]) < 180
    for frame, (P, s) in FRAMES.items():
        np.testing.assert_allclose(engine.convert_points(ch.vertices, frame), s * ch.vertices @ P.T, rtol=1e-6, atol=1e-6)
        assert engine.flips_winding(frame) == (np.linalg.det(P) < 0)


@pytest.mark.parametrize("frame", sorted(FRAMES))
def test_transforms_and_winding(stepped, frame):
    model, ch = stepped
    P, s = FRAMES[frame]
    C = np.eye(4)
    C[:3, :3] = s * P
    want = C @ ch.skinning_transforms.astype(np.float64) @ np.linalg.inv(C)
    np.testing.assert_allclose(engine.convert_transforms(ch.skinning_transforms, frame), want, atol=1e-5 * s)
    v = engine.convert_points(ch.vertices, frame)
    for faces in (engine.faces_in_frame(model, frame), engine.fix_winding(model.faces, frame)):
        a, b, c = v[faces[:, 0]], v[faces[:, 1]], v[faces[:, 2]]
        assert np.einsum("ij,ij->", a, np.cross(b, c)) > 0  # outward winding: positive volume
    np.testing.assert_array_equal(engine.fix_winding(engine.fix_winding(model.faces, frame), frame), model.faces)


@pytest.mark.parametrize("frame", sorted(FRAMES))
def test_root_helpers_round_trip_and_place_the_pelvis(stepped, frame):
    model, _ = stepped
    ch = model.character([0.8])
    rest_root = ch.rest_joints[0]
    root, transl = np.array([0.4, -1.1, 0.3]), np.array([1.0, 0.05, -2.0])
    rot, pos = engine.root_to_engine(frame, root, transl, rest_root)
    back_root, back_transl = engine.root_from_engine(frame, rot, pos, rest_root)
    np.testing.assert_allclose(back_root, root, atol=1e-5)
    np.testing.assert_allclose(back_transl, transl, atol=1e-5)
    pose = np.zeros(72, np.float32)
    pose[:3] = back_root
    ch.step(pose, back_transl)
    P, s = FRAMES[frame]
    np.testing.assert_allclose(s * P @ ch.joints[0], pos, atol=1e-4 * s)
    t = engine.convert_transforms(ch.skinning_transforms[:1], frame)[0]
    np.testing.assert_allclose(t[:3, :3], rot, atol=1e-5)
    # The same rotation as a quaternion (x, y, z, w), from the matrix.
    w = np.sqrt(max(0.0, 1 + np.trace(rot))) / 2
    q = np.array([rot[2, 1] - rot[1, 2], rot[0, 2] - rot[2, 0], rot[1, 0] - rot[0, 1]]) / (4 * w)
    qroot, qtransl = engine.root_from_engine(frame, np.append(q, w), pos, rest_root)
    np.testing.assert_allclose(qroot, root, atol=1e-4)
    np.testing.assert_allclose(qtransl, transl, atol=1e-6)
    with pytest.raises(dsnet.Error) as e:
        engine.root_from_engine(frame, 2 * np.eye(3), pos, rest_root)
    assert "not a rotation matrix" in e.value.message
    with pytest.raises(dsnet.Error) as e:
        engine.root_from_engine(frame, np.eye(2), pos, rest_root)  # 4 values, but not a quaternion
    assert e.value.status == "WRONG_LENGTH"
    with pytest.raises(dsnet.Error) as e:
        engine.root_from_engine(frame, [0.0, 0.0, 0.0, 0.0], pos, rest_root)
    assert "quaternion" in e.value.message
