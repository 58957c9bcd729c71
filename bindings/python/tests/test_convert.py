"""Tests of ``python -m dsnet.convert smpl`` (docs/FORMAT.md section 1).

The inputs are the golden synthetic bodies laid out like the official files (copied into
tests/fixtures); the expected values are the files' own arrays, and the SMPL forward check uses
the vertices computed by the smplx package.
"""

from __future__ import annotations

import io
import json
import pickle
import struct
import subprocess
import sys

import numpy as np
import pytest

from dsnet_testutil import (
    FIXTURES,
    REPO,
    assert_one_line_failure,
    blocked_modules_dir,
    csr_dense,
    load_cases,
    numpy_smpl,
    read,
    run_module,
)
from dsnet import convert
from dsnet._format import DsnetError, bf16_bits_to_f32, f32_to_bf16_bits

BODY_INPUTS = ["body_small.npz", "body_small.pkl", "body_small_chumpy.pkl"]
FLOAT_TENSORS = ["template", "shape_dirs", "pose_dirs", "joint_regressor.values", "skinning.weights"]


@pytest.fixture(scope="module")
def blocked(tmp_path_factory):
    """Import blockers for chumpy, scipy and torch (the converter must need none of them)."""
    return blocked_modules_dir(tmp_path_factory.mktemp("block"))


@pytest.fixture(scope="module")
def official():
    """The arrays of body_small.npz."""
    with np.load(FIXTURES / "body_small.npz") as z:
        return {k: z[k] for k in z.files}


def _convert(tmp_path, blocked, name, *extra, out="out.body.safetensors"):
    out_path = tmp_path / out
    result = run_module("dsnet.convert", ["smpl", name if "/" in str(name) else FIXTURES / name, "-o", out_path, *extra], blocked)
    return result, out_path


def _ok(tmp_path, blocked, name, *extra, out="out.body.safetensors"):
    result, path = _convert(tmp_path, blocked, name, *extra, out=out)
    assert result.returncode == 0, result.stderr
    assert result.stderr == ""
    return read(path)


def test_import_blocker_works(blocked):
    """The blocker really makes chumpy/scipy imports fail, so the tests below would catch them."""
    for name in ("chumpy", "scipy"):
        r = subprocess.run([sys.executable, "-c", f"import {name}"], env={"PYTHONPATH": str(blocked)}, capture_output=True, text=True)
        assert r.returncode != 0 and "must not be imported" in r.stderr


@pytest.mark.parametrize("name", BODY_INPUTS)
def test_converts_official_layouts_without_chumpy_or_scipy(tmp_path, blocked, name):
    f = _ok(tmp_path, blocked, name)
    assert f.metadata["format"] == "dsnet-body"
    assert f.metadata["format_version"] == "1"
    assert f.metadata["source"] == name


def test_npz_pkl_and_chumpy_pkl_give_identical_tensors(tmp_path, blocked):
    files = [_ok(tmp_path, blocked, n, out=f"{i}.body.safetensors") for i, n in enumerate(BODY_INPUTS)]
    first = files[0]
    for other in files[1:]:
        assert sorted(other.names()) == sorted(first.names())
        for t in first.names():
            assert other.dtypes[t] == first.dtypes[t], t
            assert np.array_equal(other.raw(t), first.raw(t)), t
        meta = {k: v for k, v in other.metadata.items() if k != "source"}
        assert meta == {k: v for k, v in first.metadata.items() if k != "source"}


def test_tensors_equal_the_official_arrays(tmp_path, blocked, official):
    f = _ok(tmp_path, blocked, "body_small.npz")
    V, J = official["v_template"].shape[0], official["weights"].shape[1]
    f32 = lambda a: np.asarray(a, dtype=np.float32)  # noqa: E731
    assert f.dtypes["template"] == "F32" and np.array_equal(f.array("template"), f32(official["v_template"]))
    assert np.array_equal(f.array("shape_dirs"), f32(official["shapedirs"].reshape(3 * V, -1).T))
    assert np.array_equal(f.array("pose_dirs"), f32(official["posedirs"].reshape(3 * V, -1).T))
    assert f.array("pose_dirs").shape == (9 * (J - 1), 3 * V)
    # Row k of shape_dirs is vertex-major: entry 3v+c is shapedirs[v, c, k].
    assert f.array("shape_dirs")[3, 3 * 7 + 2] == f32(official["shapedirs"][7, 2, 3])
    jr = csr_dense(f, "joint_regressor", "indices", "values", (J, V))
    assert np.array_equal(jr, f32(official["J_regressor"]).astype(np.float64))
    assert f.array("joint_regressor.values").size == np.count_nonzero(official["J_regressor"])
    sk = csr_dense(f, "skinning", "joints", "weights", (V, J))
    assert np.array_equal(sk, f32(official["weights"]).astype(np.float64))
    assert f.array("skinning.weights").size == np.count_nonzero(official["weights"])  # nothing truncated
    assert f.dtypes["triangles"] == "I32" and np.array_equal(f.array("triangles"), official["f"].astype(np.int32))
    parents = official["kintree_table"][0].astype(np.int64)
    parents[0] = -1
    assert json.loads(f.metadata["parents"]) == parents.tolist()
    names = json.loads(f.metadata["joint_names"])
    assert names == convert.SMPL_JOINT_NAMES and names[0] == "pelvis" and names[23] == "right_hand"
    assert f.metadata["family"] == "smpl"
    assert f.metadata["num_betas"] == "10" and f.metadata["num_expression"] == "0"


def test_converted_body_reproduces_smplx(tmp_path, blocked):
    """The layout conventions (transposes, CSR, parents) are right: a float64 LBS over the
    converted f32 tensors matches smplx's golden vertices. Tolerance 1e-6 m: the only error is
    the f32 storage of the arrays (measured about 1e-7 m)."""
    f = _ok(tmp_path, blocked, "body_small_chumpy.pkl")
    cases = load_cases(FIXTURES / "body_small.cases.safetensors")
    for i in range(cases["betas"].shape[0]):
        verts, joints = numpy_smpl(f, cases["betas"][i], cases["poses"][i], cases["transl"][i])
        assert np.abs(verts - cases["vertices"][i]).max() < 1e-6
        assert np.abs(joints - cases["joints"][i]).max() < 1e-6


@pytest.mark.parametrize("dtype, tag, rel", [("f16", "F16", 2.0**-11), ("bf16", "BF16", 2.0**-8)])
def test_reduced_precision_storage(tmp_path, blocked, official, dtype, tag, rel):
    """f16/bf16 store only the blend shapes; every element is within half an ulp of the f32
    value (round to nearest: 2^-11 relative for f16, 2^-8 for bf16; plus f16's subnormal step)."""
    f = _ok(tmp_path, blocked, "body_small.npz", "--dtype", dtype)
    ref = _ok(tmp_path, blocked, "body_small.npz", out="ref.body.safetensors")
    for name in ("shape_dirs", "pose_dirs"):
        assert f.dtypes[name] == tag
        x = ref.array(name).astype(np.float64)
        y = f.array(name).astype(np.float64)
        bound = rel * np.abs(x) + (2.0**-25 if dtype == "f16" else 0.0)
        assert np.all(np.abs(y - x) <= bound), name
        assert np.abs(y - x).max() > 0  # really reduced
    for name in ("template", "joint_regressor.values", "skinning.weights"):
        assert f.dtypes[name] == "F32" and np.array_equal(f.raw(name), ref.raw(name))


def test_bf16_rounds_to_nearest_even():
    bits = np.array([0x3F808000, 0x3F818000, 0x3F808001, 0x3F807FFF, 0xBF818000], dtype=np.uint32)
    got = f32_to_bf16_bits(bits.view(np.float32))
    assert got.tolist() == [0x3F80, 0x3F82, 0x3F81, 0x3F80, 0xBF82]
    assert bf16_bits_to_f32(np.array([0x3F80], np.uint16))[0] == 1.0


def test_betas_keeps_first_components(tmp_path, blocked, official):
    f = _ok(tmp_path, blocked, "body_small.npz", "--betas", "4")
    V = official["v_template"].shape[0]
    assert f.metadata["num_betas"] == "4"
    assert np.array_equal(f.array("shape_dirs"), official["shapedirs"][:, :, :4].reshape(3 * V, 4).T.astype(np.float32))
    for bad in ("0", "11"):
        r, out = _convert(tmp_path, blocked, "body_small.npz", "--betas", bad, out=f"b{bad}.body.safetensors")
        assert_one_line_failure(r, "--betas")
        assert not out.exists()


def test_family_override(tmp_path, blocked):
    f = _ok(tmp_path, blocked, "body_small.npz", "--family", "custom")
    assert f.metadata["family"] == "custom"
    assert json.loads(f.metadata["joint_names"]) == [f"joint_{i}" for i in range(24)]
    r, _ = _convert(tmp_path, blocked, "body_small.npz", "--family", "smplx", out="x.body.safetensors")
    assert_one_line_failure(r, "smplx", "55 joints", "24")
    r, _ = _convert(tmp_path, blocked, "body_small.npz", "--family", "nonsense", out="y.body.safetensors")
    assert_one_line_failure(r, "--family")


def test_vertex_count_contradicting_joint_count_is_refused():
    assert convert.detect_family(24, 6890) == "smpl"
    assert convert.detect_family(52, 6890) == "smplh"
    assert convert.detect_family(55, 10475) == "smplx"
    assert convert.detect_family(24, 572) == "smpl"  # synthetic body, joint count decides
    assert convert.detect_family(30, 572) == "custom"
    with pytest.raises(DsnetError, match="pass --family"):
        convert.detect_family(55, 6890)
    with pytest.raises(DsnetError, match="pass --family"):
        convert.detect_family(24, 10475)


def _synthetic(num_joints, shape_cols, V=12, seed=0):
    """A tiny official-layout body with ``num_joints`` joints and ``shape_cols`` shapedirs columns."""
    rng = np.random.default_rng(seed)
    weights = rng.random((V, num_joints)) * (rng.random((V, num_joints)) < 0.2)
    weights[:, 0] += 0.1
    weights /= weights.sum(1, keepdims=True)
    parents = np.array([2**32 - 1] + [(j - 1) // 2 for j in range(1, num_joints)], dtype=np.int64)
    return {
        "v_template": rng.normal(size=(V, 3)),
        "f": np.array([[i, (i + 1) % V, (i + 2) % V] for i in range(V)], dtype=np.uint32),
        "shapedirs": rng.normal(size=(V, 3, shape_cols)),
        "posedirs": rng.normal(size=(V, 3, 9 * (num_joints - 1))),
        "J_regressor": rng.random((num_joints, V)),
        "weights": weights,
        "kintree_table": np.stack([parents, np.arange(num_joints)]),
    }


def _save(tmp_path, name, arrays):
    path = tmp_path / name
    np.savez(path, **arrays)
    return path


@pytest.mark.parametrize("cols, betas, expr", [(400, 300, 100), (20, 10, 10)])
def test_smplx_expressions_follow_betas(tmp_path, blocked, cols, betas, expr):
    arrays = _synthetic(55, cols)
    path = _save(tmp_path, f"smplx{cols}.npz", arrays)
    f = _ok(tmp_path, blocked, path)
    V = arrays["v_template"].shape[0]
    sd = arrays["shapedirs"].reshape(3 * V, cols).T.astype(np.float32)
    assert f.metadata["family"] == "smplx"
    assert json.loads(f.metadata["joint_names"]) == convert.SMPLX_JOINT_NAMES
    assert (f.metadata["num_betas"], f.metadata["num_expression"]) == (str(betas), str(expr))
    assert np.array_equal(f.array("shape_dirs"), sd)
    # --betas and --expression select from each part: betas first, then expressions.
    g = _ok(tmp_path, blocked, path, "--betas", "3", "--expression", "2", out="sel.body.safetensors")
    assert (g.metadata["num_betas"], g.metadata["num_expression"]) == ("3", "2")
    split = 300 if cols > 300 else 10
    assert np.array_equal(g.array("shape_dirs"), np.concatenate([sd[:3], sd[split : split + 2]]))
    r, _ = _convert(tmp_path, blocked, path, "--expression", str(expr + 1), out="bad.body.safetensors")
    assert_one_line_failure(r, "--expression")


def test_smplh_names_and_no_expressions(tmp_path, blocked):
    path = _save(tmp_path, "smplh.npz", _synthetic(52, 16))
    f = _ok(tmp_path, blocked, path)
    assert f.metadata["family"] == "smplh"
    assert json.loads(f.metadata["joint_names"]) == convert.SMPLH_JOINT_NAMES
    assert convert.SMPLH_JOINT_NAMES[22] == "left_index1" and convert.SMPLH_JOINT_NAMES[51] == "right_thumb3"
    assert f.metadata["num_betas"] == "16" and f.metadata["num_expression"] == "0"
    r, _ = _convert(tmp_path, blocked, path, "--expression", "5", out="e.body.safetensors")
    assert_one_line_failure(r, "expression", "SMPL-X")


def test_sparse_formats_and_python2_style_strings(tmp_path, blocked, official):
    """A pickle whose strings are Python 2 ``str`` opcodes (BINSTRING, also for array data) and
    whose J_regressor is a CSR matrix reads the same as the npz."""

    class csr_matrix:  # carries scipy's pickled state; pickled under scipy's Python 2 module name
        def __init__(self, dense):
            rows, cols = np.nonzero(dense)
            self.data, self.indices = dense[rows, cols], cols.astype(np.int32)
            self.indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=dense.shape[0]))]).astype(np.int32)
            self._shape = dense.shape
            self.maxprint = 50

    class Py2StylePickler(pickle._Pickler):
        dispatch = dict(pickle._Pickler.dispatch)

        def _save_binstring(self, obj):
            raw = obj.encode("latin1") if isinstance(obj, str) else bytes(obj)
            if len(raw) < 256:
                self.write(pickle.SHORT_BINSTRING + bytes([len(raw)]) + raw)
            else:
                self.write(pickle.BINSTRING + struct.pack("<i", len(raw)) + raw)
            self.memoize(obj)

        def save_global(self, obj, name=None):
            if obj is csr_matrix:
                self.write(pickle.GLOBAL + b"scipy.sparse.csr\ncsr_matrix\n")
                self.memoize(obj)
            else:
                super().save_global(obj, name)

        dispatch[str] = _save_binstring
        dispatch[bytes] = _save_binstring

    d = dict(official)
    d["J_regressor"] = csr_matrix(official["J_regressor"])
    buf = io.BytesIO()
    Py2StylePickler(buf, protocol=2).dump(d)
    data = buf.getvalue()
    assert b"_codecs" not in data  # really no Python 3 bytes objects
    path = tmp_path / "py2.pkl"
    path.write_bytes(data)
    f = _ok(tmp_path, blocked, path)
    ref = _ok(tmp_path, blocked, "body_small.npz", out="ref.body.safetensors")
    for t in ref.names():
        assert np.array_equal(f.raw(t), ref.raw(t)), t


def test_bytes_keys_read_like_str_keys(tmp_path, blocked, official):
    """Python 3 pickles of a dict keyed by ``bytes`` (as ``encoding="bytes"`` tools write)."""
    path = tmp_path / "bytes_keys.pkl"
    path.write_bytes(pickle.dumps({k.encode(): v for k, v in official.items()}, protocol=2))
    f = _ok(tmp_path, blocked, path)
    ref = _ok(tmp_path, blocked, "body_small.npz", out="ref.body.safetensors")
    for t in ref.names():
        assert np.array_equal(f.raw(t), ref.raw(t)), t


def test_unsafe_pickle_is_refused(tmp_path, blocked):
    marker = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            import os

            return (os.system, (f"touch {marker}",))

    path = tmp_path / "evil.pkl"
    path.write_bytes(pickle.dumps({"v_template": Evil()}, protocol=2))
    r, _ = _convert(tmp_path, blocked, path)
    assert_one_line_failure(r, "evil.pkl", "system")
    assert not marker.exists()


def _without(arrays, key):
    return {k: v for k, v in arrays.items() if k != key}


@pytest.mark.parametrize(
    "case, needles",
    [
        ("missing_file", ["does_not_exist.npz"]),
        ("garbage", ["garbage.npz", "not"]),
        ("truncated", ["truncated.npz"]),
        ("missing_array", ["posedirs"]),
        ("weights_sum", ["vertex 5", "sum"]),
        ("non_finite", ["v_template", "non-finite"]),
        ("bad_parent", ["kintree_table", "joint 3"]),
        ("bad_triangle", ["f ", "vertex"]),
        ("shape_mismatch", ["posedirs", "shape"]),
    ],
)
def test_bad_inputs_fail_with_one_line(tmp_path, blocked, official, case, needles):
    a = dict(official)
    if case == "missing_file":
        path = tmp_path / "does_not_exist.npz"
    elif case == "garbage":
        path = tmp_path / "garbage.npz"
        path.write_bytes(np.random.default_rng(1).bytes(5000))
    elif case == "truncated":
        path = tmp_path / "truncated.npz"
        path.write_bytes((FIXTURES / "body_small.npz").read_bytes()[:100000])
    else:
        if case == "missing_array":
            a = _without(a, "posedirs")
        elif case == "weights_sum":
            a["weights"] = a["weights"].copy()
            a["weights"][5] *= 1.01
        elif case == "non_finite":
            a["v_template"] = a["v_template"].copy()
            a["v_template"][3, 1] = np.nan
        elif case == "bad_parent":
            a["kintree_table"] = a["kintree_table"].copy()
            a["kintree_table"][0, 3] = 7
        elif case == "bad_triangle":
            a["f"] = a["f"].copy()
            a["f"][10, 2] = 572
        elif case == "shape_mismatch":
            a["posedirs"] = a["posedirs"][:, :, :200]
        path = _save(tmp_path, f"{case}.npz", a)
    r, out = _convert(tmp_path, blocked, path)
    assert_one_line_failure(r, *needles)
    assert not out.exists()


def test_usage_errors_are_one_line(tmp_path, blocked):
    assert_one_line_failure(run_module("dsnet.convert", [], blocked), "COMMAND")
    assert_one_line_failure(run_module("dsnet.convert", ["smpl", FIXTURES / "body_small.npz"], blocked), "-o")
    assert_one_line_failure(run_module("dsnet.convert", ["smpl", FIXTURES / "body_small.npz", "-o", tmp_path / "o", "--dtype", "f8"], blocked), "--dtype")


def test_fixtures_are_regenerated_byte_identically(blocked):
    """tests/fixtures/*.body.safetensors and *.dsnet.safetensors are exactly what
    tests/fixtures/regenerate.py writes today (deterministic writers, committed files fresh)."""
    r = subprocess.run(
        [sys.executable, str(REPO / "tests" / "fixtures" / "regenerate.py"), "--check"],
        env={"PYTHONPATH": str(blocked)},
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr


def test_int8_pose_blend_shapes(tmp_path, blocked, official):
    """--dtype int8 stores pose_dirs as I8 with one positive float32 scale per output coordinate
    (pose_dirs.scales) and leaves every other tensor f32; each weight is within half a step of
    its column's scale (symmetric rounding), and the largest magnitude of a column is +-127."""
    f = _ok(tmp_path, blocked, "body_small.npz", "--dtype", "int8")
    ref = _ok(tmp_path, blocked, "body_small.npz", out="ref.body.safetensors")
    assert f.dtypes["pose_dirs"] == "I8" and f.dtypes["pose_dirs.scales"] == "F32"
    q = f.array("pose_dirs").astype(np.float64)
    s = f.array("pose_dirs.scales").astype(np.float64)
    x = ref.array("pose_dirs").astype(np.float64)
    assert s.shape == (x.shape[1],) and np.all(s > 0) and np.all(np.isfinite(s))
    assert np.abs(q).max() <= 127
    assert np.all(np.abs(q * s - x) <= 0.5 * s * (1 + 1e-6) + 1e-12)
    nonzero = np.abs(x).max(axis=0) > 0
    assert np.all(np.abs(q).max(axis=0)[nonzero] == 127)
    for name in ("template", "shape_dirs", "joint_regressor.values", "skinning.weights"):
        assert f.dtypes[name] == "F32" and np.array_equal(f.raw(name), ref.raw(name))
