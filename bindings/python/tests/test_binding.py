"""The ctypes binding (dsnet.Model / dsnet.Character) over the built libdsnet.

The library is the one ``DSNET_LIBRARY`` names (CI: target/release), else the repository's
target/release or target/debug build; these tests are skipped, loudly, only when none exists.
Parity is against the golden smplx float64 cases of body_small, 1e-5 m (the issue's bound for an
f32 runtime; typical errors are ~5e-7 m).
"""

from __future__ import annotations

import copy
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from safetensors.numpy import load_file

PYTHON_DIR = Path(__file__).resolve().parents[1]  # bindings/python
REPO = PYTHON_DIR.parents[1]
FIXTURES = REPO / "tests" / "fixtures"
BODY = FIXTURES / "body_small.body.safetensors"
CASES = FIXTURES / "body_small.cases.safetensors"

sys.path.insert(0, str(PYTHON_DIR))

import dsnet  # noqa: E402
from dsnet import _library  # noqa: E402

TOLERANCE_M = 1e-5


def _library_available() -> bool:
    try:
        _library.library_path()
        return True
    except dsnet.Error:
        return False


needs_library = pytest.mark.skipif(not _library_available(), reason="libdsnet not built and DSNET_LIBRARY not set")


def run_python(code: str, env_update: dict) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(PYTHON_DIR)
    for k, v in env_update.items():
        if v is None:
            env.pop(k, None)
        else:
            env[k] = v
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def body_small():
    return dsnet.Model(body=BODY)


@pytest.fixture(scope="module")
def cases():
    return load_file(str(CASES))


@pytest.fixture(scope="module")
def demo():
    return dsnet.Model()


# --- importing and loading -------------------------------------------------------------------


def test_import_needs_no_library():
    r = run_python(
        "import dsnet, dsnet._library as L; import dsnet.convert; assert L._lib is None; print(dsnet.__version__)",
        {"DSNET_LIBRARY": "/nonexistent/libdsnet.so"},
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == dsnet.__version__


def test_missing_library_raises_dsnet_error():
    r = run_python(
        "import dsnet\n"
        "try:\n    dsnet.Model()\n"
        "except dsnet.Error as e:\n    print(e.status, e.message)\n",
        {"DSNET_LIBRARY": "/nonexistent/libdsnet.so"},
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("LIBRARY_NOT_FOUND ") and "/nonexistent/libdsnet.so" in r.stdout


def test_repo_build_is_found_without_env_var():
    existing = [p for p in _library.candidate_paths() if p.is_file()]
    if not existing:
        pytest.skip("no target/release or target/debug build (only DSNET_LIBRARY)")
    assert _library.candidate_paths()[0].parts[-2:] == ("release", "libdsnet.so")
    assert _library.candidate_paths()[0].parents[2] == REPO
    r = run_python("import dsnet._library as L; print(L.library_path())", {"DSNET_LIBRARY": None})
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == str(existing[0])  # release first, then debug


@needs_library
def test_library_version_matches_package():
    assert dsnet.library_version() == dsnet.__version__


# --- the demo body -----------------------------------------------------------------------------


@needs_library
def test_demo_body_shape_facts(demo):
    assert (demo.num_vertices, demo.num_faces, demo.num_joints, demo.num_betas) == (6890, 13776, 24, 10)
    faces = demo.faces
    assert faces.shape == (13776, 3) and faces.dtype == np.int32
    assert faces.min() >= 0 and faces.max() == 6889
    assert demo.joint_names[0] == "pelvis" and len(demo.joint_names) == 24
    parents = demo.parents
    assert parents[0] == -1 and all(0 <= parents[j] < j for j in range(1, 24))
    ch = demo.character()
    verts = ch.step(np.zeros(72), np.zeros(3))
    assert verts.shape == (6890, 3) and verts.dtype == np.float32
    height = verts[:, 1].max() - verts[:, 1].min()
    assert 1.5 < height < 1.9, height  # about 1.7 m, y-up


# --- parity with smplx -------------------------------------------------------------------------


@needs_library
def test_parity_with_smplx_reference(body_small, cases):
    n = cases["betas"].shape[0]
    assert n == 6
    worst_v = worst_j = 0.0
    for i in range(n):
        ch = body_small.character(cases["betas"][i])
        verts = ch.step(cases["poses"][i], cases["transl"][i])
        worst_v = max(worst_v, float(np.abs(verts - cases["vertices"][i]).max()))
        worst_j = max(worst_j, float(np.abs(ch.joints - cases["joints"][i]).max()))
        np.testing.assert_array_equal(ch.vertices, verts)
    assert worst_v <= TOLERANCE_M, worst_v
    assert worst_j <= TOLERANCE_M, worst_j


@needs_library
def test_outputs_are_consistent(body_small, cases):
    ch = body_small.character(cases["betas"][3])
    ch.step(cases["poses"][3], cases["transl"][3])
    t = ch.skinning_transforms
    assert t.shape == (24, 4, 4) and t.dtype == np.float32
    np.testing.assert_array_equal(t[:, 3, :], np.tile([0, 0, 0, 1], (24, 1)))
    # The transform of joint j maps rest joint j to posed joint j.
    rest = np.concatenate([ch.rest_joints, np.ones((24, 1), np.float32)], axis=1)
    posed = np.einsum("jab,jb->ja", t.astype(np.float64), rest.astype(np.float64))[:, :3]
    np.testing.assert_allclose(posed, ch.joints, atol=1e-5)
    # Rest offsets are the pose correctives: zero in the zero pose, not otherwise.
    assert np.abs(ch.rest_offsets).max() > 0
    zero = body_small.character(cases["betas"][3])
    zero.step(np.zeros(72), np.zeros(3))
    assert np.abs(zero.rest_offsets).max() < 1e-6
    n = ch.normals
    assert n.shape == (572, 3)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-5)
    assert ch.shaped_template.shape == (572, 3)


@needs_library
def test_fewer_betas_are_zero_padded_and_set_betas(body_small, cases):
    pose = cases["poses"][4]
    a = body_small.character([0.5, -1.0]).step(pose, [0, 0, 0])
    b = body_small.character([0.5, -1.0] + [0.0] * 8).step(pose, [0, 0, 0])
    np.testing.assert_array_equal(a, b)
    ch = body_small.character()
    ch.set_betas(np.array([0.5, -1.0], dtype=np.float64))
    np.testing.assert_array_equal(ch.step(pose, [0, 0, 0]), a)


@needs_library
def test_any_float_array_like_is_accepted(body_small, cases):
    pose = cases["poses"][5]
    ref = body_small.character().step(pose.astype(np.float32), np.zeros(3, np.float32))
    ch = body_small.character()
    np.testing.assert_array_equal(ch.step(pose.tolist(), (0, 0, 0)), ref)  # lists, ints
    np.testing.assert_array_equal(ch.step(pose.reshape(24, 3), np.zeros((1, 3))), ref)  # shapes
    strided = np.zeros((72, 2))
    strided[:, 0] = pose
    np.testing.assert_array_equal(ch.step(strided[:, 0], [0.0, 0.0, 0.0]), ref)  # non-contiguous


@needs_library
def test_returned_arrays_are_new(body_small):
    ch = body_small.character()
    v = ch.step(np.zeros(72), np.zeros(3))
    v[:] = 123.0
    j = ch.joints
    j[:] = 5.0
    assert not np.any(ch.vertices == 123.0)
    assert not np.any(ch.joints == 5.0)
    f = body_small.faces
    f[:] = -1
    assert body_small.faces.min() >= 0


# --- errors ------------------------------------------------------------------------------------


def _raises(status, fn, *args, match=None):
    with pytest.raises(dsnet.Error) as info:
        fn(*args)
    assert info.value.status == status, str(info.value)
    if match is not None:
        assert match in info.value.message, info.value.message
    return info.value


@needs_library
def test_errors_carry_status_and_message(body_small, tmp_path):
    ch = body_small.character()
    e = _raises("WRONG_LENGTH", ch.step, np.zeros(71), np.zeros(3), match="expected 72 values, got 71")
    assert e.code == 3 and str(e).startswith("WRONG_LENGTH: ")
    _raises("WRONG_LENGTH", ch.step, np.zeros(72), np.zeros(2), match="transl")
    _raises("WRONG_LENGTH", body_small.character, np.zeros(11), match="got 11")
    _raises("WRONG_LENGTH", ch.set_betas, np.zeros(11))
    _raises("NON_FINITE", body_small.character, [0.0, np.inf], match="betas")
    missing = tmp_path / "missing.body.safetensors"
    _raises("IO", dsnet.Model, missing, match=str(missing))
    garbage = tmp_path / "garbage.body.safetensors"
    garbage.write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00{not json at all}")
    _raises("MALFORMED_FILE", dsnet.Model, garbage)
    _raises("MALFORMED_FILE", dsnet.Model, BODY.read_bytes()[:-64])
    _raises("INVALID_ARGUMENT", dsnet.Model, "")
    with pytest.raises(ValueError):
        dsnet.Model(isa="mmx")
    with pytest.raises(TypeError):
        ch.step(["a"] * 72, [0, 0, 0])


@needs_library
def test_unavailable_isa_is_unsupported():
    # The scalar kernels always exist; a SIMD level is either available or refused by name.
    assert dsnet.Model(isa="scalar").isa == "scalar"
    try:
        m = dsnet.Model(isa="neon" if os.uname().machine == "x86_64" else "avx512")
    except dsnet.Error as e:
        assert e.status == "UNSUPPORTED"
    else:
        pytest.fail(f"a foreign ISA was accepted: {m.isa}")


@needs_library
def test_nan_pose_leaves_the_character_unchanged(body_small, cases):
    ch = body_small.character(cases["betas"][2])
    ch.step(cases["poses"][2], cases["transl"][2])
    before = {k: getattr(ch, k) for k in ("vertices", "joints", "rest_offsets", "skinning_transforms", "normals")}
    bad = cases["poses"][3].copy()
    bad[10] = np.nan
    _raises("NON_FINITE", ch.step, bad, cases["transl"][3], match="pose: value 10")
    _raises("NON_FINITE", ch.step, cases["poses"][3], [0.0, np.nan, 0.0], match="transl")
    _raises("NON_FINITE", ch.set_betas, [np.nan])
    assert ch.frame_index == 1
    for k, v in before.items():
        np.testing.assert_array_equal(getattr(ch, k), v, err_msg=k)
    # Still the same shape: stepping the same frame again gives the same result.
    np.testing.assert_array_equal(ch.step(cases["poses"][2], cases["transl"][2]), before["vertices"])


# --- lifetimes, copies, threads ----------------------------------------------------------------


@needs_library
def test_reset_copy_and_lifetimes(cases):
    model = dsnet.Model(body=str(BODY))
    ch = model.character(cases["betas"][1])
    model.close()  # the character keeps the model alive
    v1 = ch.step(cases["poses"][1], cases["transl"][1])
    np.testing.assert_allclose(v1, cases["vertices"][1], atol=TOLERANCE_M)
    twin = copy.copy(ch)
    ch.step(cases["poses"][2], cases["transl"][2])
    np.testing.assert_array_equal(twin.vertices, v1)
    assert (ch.frame_index, twin.frame_index) == (2, 1)
    ch.reset()
    assert ch.frame_index == 0
    ch.close()
    _raises("INVALID_ARGUMENT", ch.step, cases["poses"][1], cases["transl"][1], match="closed")


@needs_library
def test_model_shared_by_threads(body_small, cases):
    expected = [body_small.character(cases["betas"][i]).step(cases["poses"][i], cases["transl"][i]) for i in range(6)]
    errors = []

    def work(i):
        ch = body_small.character(cases["betas"][i])
        for _ in range(20):
            v = ch.step(cases["poses"][i], cases["transl"][i])
            if not np.array_equal(v, expected[i]):
                errors.append(i)
        try:
            ch.step(np.zeros(3), np.zeros(3))
        except dsnet.Error as e:  # the message is this thread's
            if "expected 72 values, got 3" not in e.message:
                errors.append(e.message)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
