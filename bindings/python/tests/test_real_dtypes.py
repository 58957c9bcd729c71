"""Array arguments must be real numbers: complex, bool, string, object, datetime and structured
arrays raise TypeError naming the argument instead of being cast (numpy would drop a complex
pose's imaginary part with only a ComplexWarning, and parse strings). Floats of any width and
integers are accepted. Checked at every binding entry that takes an array, and in the exporters'
float tensor writer; a refused call changes nothing.
"""

from __future__ import annotations

import os
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

PYTHON_DIR = Path(__file__).resolve().parents[1]  # bindings/python
FIXTURES = PYTHON_DIR.parents[1] / "tests" / "fixtures"
if os.environ.get("DSNET_TEST_INSTALLED") != "1":  # else: the installed package (.ci/check-wheel)
    sys.path.insert(0, str(PYTHON_DIR))

import dsnet  # noqa: E402
from dsnet_testutil import skip_without_library  # noqa: E402
from dsnet import _format, _library  # noqa: E402


needs_library = skip_without_library()


def non_real(n: int):
    """(label, array-like of n values) pairs of every refused kind."""
    return [
        ("complex", np.zeros(n, dtype=np.complex64)),
        ("complex-list", [0j] * n),
        ("complex128-zero-imag", np.ones(n, dtype=np.complex128)),
        ("bool", np.zeros(n, dtype=bool)),
        ("bool-list", [False] * n),
        ("str", np.array(["0.0"] * n)),
        ("bytes", np.array([b"0"] * n)),
        ("object-none", [None] * n),
        ("object-mixed", np.array([0.0] * (n - 1) + [None], dtype=object)),
        ("datetime", np.zeros(n, dtype="datetime64[s]")),
        ("timedelta", np.zeros(n, dtype="timedelta64[s]")),
        ("structured", np.zeros(n, dtype=[("x", "f4")])),
    ]


def refuses(call, what: str, bad, *args_after):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no ComplexWarning on the way to the TypeError
        with pytest.raises(TypeError, match=rf"^{what}: expected real numbers.*dtype"):
            call(bad, *args_after)


def test_real_array_accepts_floats_and_integers():
    for a in (
        np.zeros(3, np.float16),
        np.zeros(3, np.float32),
        np.zeros(3, np.float64),
        np.zeros(3, np.longdouble),
        np.zeros(3, np.int8),
        np.zeros(3, np.uint64),
        [0, 1, 2],
        [0.0, 1, 2.5],
        [],
    ):
        assert _format.real_array(a, "x").dtype.kind in "fiu"


@pytest.mark.parametrize("label,bad", non_real(3), ids=[k for k, _ in non_real(3)])
def test_real_array_refuses_and_names_the_argument(label, bad):
    with pytest.raises(TypeError, match=r"^pose: expected real numbers"):
        _format.real_array(bad, "pose")


def test_ragged_lists_are_a_type_error():
    with pytest.raises(TypeError, match=r"^pose: expected an array-like of real numbers"):
        _format.real_array([[0.0, 1.0], [2.0]], "pose")


def test_f32_tensor_refuses_complex_weights():
    with pytest.raises(TypeError, match=r"^dense.weight: expected real numbers.*complex128"):
        _format.f32_tensor(np.ones((2, 2), dtype=np.complex128), "dense.weight")
    assert _format.f32_tensor(np.ones((2, 2), dtype=np.int32), "w").dtype == "F32"


@pytest.fixture(scope="module")
def model():
    return dsnet.Model(body=None, dynamics="demo")


@needs_library
def test_character_entries_refuse_non_real(model):
    J3, V3 = 3 * model.num_joints, 3 * model.num_vertices
    pose = np.zeros(J3, np.float32)
    ch = model.character([0.5, -0.2])
    for _ in range(3):  # past the start-up frames, so the stage calls run
        ch.step(pose, [0.0, 0.0, 0.0])
    before_vertices, before_frame = ch.vertices, ch.frame_index
    features = ch.features()
    latent = ch.latent
    for (_, bad_pose), (_, bad_transl), (_, bad_offsets) in zip(non_real(J3), non_real(3), non_real(V3)):
        refuses(ch.step, "pose", bad_pose, [0.0, 0.0, 0.0])
        refuses(lambda b: ch.step(pose, b), "transl", bad_transl)
        refuses(lambda b: ch.pose_with_offsets(b, [0, 0, 0], np.zeros(V3)), "pose", bad_pose)
        refuses(lambda b: ch.pose_with_offsets(pose, b, np.zeros(V3)), "transl", bad_transl)
        refuses(lambda b: ch.pose_with_offsets(pose, [0, 0, 0], b), "offsets", bad_offsets)
    for _, bad in non_real(model.num_betas):
        refuses(model.character, "betas", bad)
        refuses(ch.set_betas, "betas", bad)
    for _, bad in non_real(model.feature_width):
        refuses(ch.network_step, "features", bad)
    for _, bad in non_real(model.latent_width):
        refuses(ch.decode, "latent", bad)
    # Nothing changed: same frame count, same outputs, and the next step is the one it would be.
    assert ch.frame_index == before_frame
    np.testing.assert_array_equal(ch.vertices, before_vertices)
    np.testing.assert_array_equal(ch.features(), features)
    np.testing.assert_array_equal(ch.latent, latent)
    twin = model.character([0.5, -0.2])
    for _ in range(4):
        twin.step(pose, [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(ch.step(pose, [0.0, 0.0, 0.0]), twin.vertices)


@needs_library
def test_step_batch_refuses_non_real(model):
    chars = [model.character(), model.character()]
    poses = np.zeros((2, 3 * model.num_joints), np.float32)
    for _, bad in non_real(poses.size):
        refuses(lambda b: model.step_batch(chars, b), "poses", bad)
    refuses(lambda b: model.step_batch(chars, poses, b), "transls", np.zeros(6, np.complex64))
    assert [c.frame_index for c in chars] == [0, 0]
    assert model.step_batch(chars, poses.astype(np.int64)).shape == (2, model.num_vertices, 3)  # integers are fine


@needs_library
def test_network_refuses_non_real():
    net = dsnet.Network(FIXTURES / "keras_small.dsnet.safetensors")
    n = net.input_width
    for _, bad in non_real(n):
        refuses(net.step, "input", bad)
    for _, bad in non_real(2 * n):
        refuses(net.run, "inputs", bad)
    # The complex case the report was about: refused, not run on its real part.
    xs = np.ones((2, n)) + 1j
    with pytest.raises(TypeError, match=r"^inputs: .*complex128"):
        net.run(xs)
    fresh = dsnet.Network(FIXTURES / "keras_small.dsnet.safetensors")
    np.testing.assert_array_equal(net.run(xs.real), fresh.run(xs.real))  # the state did not move
