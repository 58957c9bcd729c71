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

if os.environ.get("DSNET_TEST_INSTALLED") != "1":  # else: the installed package (.ci/check-wheel)
    sys.path.insert(0, str(PYTHON_DIR))

import dsnet  # noqa: E402
from dsnet_testutil import skip_without_library  # noqa: E402
from dsnet import _library  # noqa: E402

TOLERANCE_M = 1e-5


needs_library = skip_without_library()


def run_python(code: str, env_update: dict) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    if os.environ.get("DSNET_TEST_INSTALLED") != "1":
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


@pytest.mark.skipif(_library.bundled_path().is_file(), reason="the package bundles libdsnet: DSNET_LIBRARY is not read")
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


# --- dynamics (issue 3) ------------------------------------------------------------------------

RESEARCH_BODY = FIXTURES / "research_small.body.safetensors"
RESEARCH_DYNAMICS = FIXTURES / "research_small.dsnet.safetensors"


@pytest.fixture(scope="module")
def research():
    return dsnet.Model(body=RESEARCH_BODY, dynamics=RESEARCH_DYNAMICS)


@pytest.fixture(scope="module")
def research_cases():
    return load_file(str(FIXTURES / "research_small.cases.safetensors"))


@needs_library
def test_research_parity_streamed(research, research_cases):
    """Frames 0..39 streamed one at a time reproduce the research code from frame 2 on (1e-5 m
    on vertices and offsets, 1e-5 on latents); frames 0 and 1 give no dynamic offsets."""
    k = research_cases
    assert research.has_dynamics and (research.feature_width, research.latent_width) == (204, 8)
    assert research.frame_rate == 60.0
    plain = dsnet.Model(body=RESEARCH_BODY)
    ch, smpl = research.character(k["betas"]), plain.character(k["betas"])
    worst = {"vertices": 0.0, "offsets": 0.0, "latents": 0.0}
    for f in range(40):
        verts = ch.step(k["poses"][f], k["transl"][f])
        smpl.step(k["poses"][f], k["transl"][f])
        if f < 2:
            assert not ch.dynamic_offsets.any()
            np.testing.assert_array_equal(verts, smpl.vertices)
            continue
        i = f - 2
        worst["vertices"] = max(worst["vertices"], float(np.abs(verts - k["vertices"][i]).max()))
        worst["offsets"] = max(worst["offsets"], float(np.abs(ch.dynamic_offsets - k["offsets"][i]).max()))
        worst["latents"] = max(worst["latents"], float(np.abs(ch.latent - k["latents"][i]).max()))
        # rest offsets = pose correctives (the plain model's) + dynamic offsets
        np.testing.assert_allclose(ch.rest_offsets, smpl.rest_offsets + ch.dynamic_offsets, atol=1e-6)
    for name, value in worst.items():
        assert value <= 1e-5, (name, value)


@needs_library
def test_state_save_restore_is_bit_identical(research, research_cases):
    k = research_cases
    a = research.character(k["betas"])
    for f in range(15):
        a.step(k["poses"][f], k["transl"][f])
    blob = a.save_state()
    assert isinstance(blob, bytes) and blob[:4] == b"DSNS"
    b = research.character()
    b.restore_state(blob)
    assert b.frame_index == 15
    for f in range(15, 40):
        np.testing.assert_array_equal(a.step(k["poses"][f], k["transl"][f]), b.step(k["poses"][f], k["transl"][f]))
    # Rewind a to frame 15 and replay.
    a.restore_state(blob)
    c = research.character()
    c.restore_state(blob)
    np.testing.assert_array_equal(a.step(k["poses"][15], k["transl"][15]), c.step(k["poses"][15], k["transl"][15]))


@needs_library
def test_bad_blobs_raise_and_change_nothing(research, research_cases):
    k = research_cases
    ch = research.character(k["betas"])
    for f in range(4):
        ch.step(k["poses"][f], k["transl"][f])
    blob = bytearray(ch.save_state())
    target = research.character([0.3])
    before = target.vertices
    _raises("MALFORMED_FILE", target.restore_state, bytes(blob[:-1]))
    blob[len(blob) // 2] ^= 0x10
    _raises("MALFORMED_FILE", target.restore_state, bytes(blob), match="checksum")
    _raises("MALFORMED_FILE", target.restore_state, b"")
    other = dsnet.Model(body=RESEARCH_BODY).character()
    _raises("MISMATCH", target.restore_state, other.save_state())
    assert target.frame_index == 0
    np.testing.assert_array_equal(target.vertices, before)


@needs_library
def test_stage_calls_reproduce_a_step(research, research_cases):
    k = research_cases
    streamed, staged = research.character(k["betas"]), research.character(k["betas"])
    for f in range(3):
        streamed.step(k["poses"][f], k["transl"][f])
    for f in range(2):
        staged.step(k["poses"][f], k["transl"][f])
    with pytest.raises(dsnet.Error):
        staged.features()  # research start-up: frame 2's features are not complete yet
    features = streamed.features()
    assert features.shape == (204,)
    latent = staged.network_step(features)
    np.testing.assert_array_equal(latent, streamed.latent)
    offsets = staged.decode(latent)
    np.testing.assert_array_equal(offsets, streamed.dynamic_offsets)
    verts = staged.pose_with_offsets(k["poses"][2], k["transl"][2], offsets)
    np.testing.assert_array_equal(verts, streamed.vertices)
    _raises("WRONG_LENGTH", staged.network_step, features[:-1])
    _raises("WRONG_LENGTH", staged.pose_with_offsets, k["poses"][2], k["transl"][2], offsets[:-1])
    _raises("INVALID_ARGUMENT", dsnet.Model(body=RESEARCH_BODY).character().features, match="no dynamics")


@needs_library
def test_dynamics_loading_variants_and_refusals(research_cases, tmp_path):
    k = research_cases
    from_bytes = dsnet.Model(body=RESEARCH_BODY.read_bytes(), dynamics=RESEARCH_DYNAMICS.read_bytes())
    mixed = dsnet.Model(body=str(RESEARCH_BODY), dynamics=RESEARCH_DYNAMICS.read_bytes())
    files = dsnet.Model(body=RESEARCH_BODY, dynamics=RESEARCH_DYNAMICS)
    outs = []
    for m in (from_bytes, mixed, files):
        ch = m.character(k["betas"])
        for f in range(5):
            v = ch.step(k["poses"][f], k["transl"][f])
        outs.append(v)
    np.testing.assert_array_equal(outs[0], outs[2])
    np.testing.assert_array_equal(outs[1], outs[2])
    _raises("MISMATCH", dsnet.Model, None, RESEARCH_DYNAMICS, match="572")  # the demo body: other counts
    _raises("MISMATCH", dsnet.Model, RESEARCH_BODY, FIXTURES / "keras_small.dsnet.safetensors", match="raw")
    _raises("IO", dsnet.Model, RESEARCH_BODY, tmp_path / "none.dsnet.safetensors")
    _raises("INVALID_ARGUMENT", dsnet.Model, RESEARCH_BODY, "demo", match="body=None")


@needs_library
@pytest.mark.parametrize("name,latent", [("demo", 8), ("demo-z8", 8), ("demo-z100", 100)])
def test_demo_dynamics(name, latent):
    """The embedded demo dynamics: research architecture at full size on the demo body; offsets
    centimetre-sized and bounded over a long motion."""
    m = dsnet.Model(dynamics=name)
    assert m.has_dynamics and m.num_vertices == 6890 and m.latent_width == latent
    ch = m.character()
    rng = np.random.default_rng(0)
    base = rng.normal(0.0, 0.3, 72)
    largest = 0.0
    for f in range(120):
        pose = base * np.sin(0.1 * f)
        ch.step(pose, [0.01 * f, 0.0, 0.0])
        largest = max(largest, float(np.abs(ch.dynamic_offsets).max()))
    assert 1e-3 < largest < 0.2, largest  # mm to dm: centimetre-sized, bounded
    blob = ch.save_state()
    twin = m.character()
    twin.restore_state(blob)
    np.testing.assert_array_equal(ch.step(base, [0, 0, 0]), twin.step(base, [0, 0, 0]))


# --- the network handle ------------------------------------------------------------------------


@needs_library
@pytest.mark.parametrize("name", ["keras_small", "keras_gru_small", "torch_gru_small"])
def test_network_parity(name):
    """Raw-input exports reproduce Keras / PyTorch within 1e-5 over both sequences."""
    cases = load_file(str(FIXTURES / f"{name}.cases.safetensors"))
    net = dsnet.Network(FIXTURES / f"{name}.dsnet.safetensors")
    assert net.is_raw and net.input_width == cases["inputs"].shape[2]
    assert net.output_width == cases["outputs"].shape[2]
    for s in range(cases["inputs"].shape[0]):
        net.reset()
        ys = net.run(cases["inputs"][s])
        assert ys.shape == cases["outputs"][s].shape and ys.dtype == np.float32
        assert float(np.abs(ys - cases["outputs"][s]).max()) <= 1e-5
        net.reset()
        for f in range(3):
            np.testing.assert_array_equal(net.step(cases["inputs"][s][f]), ys[f])


@needs_library
def test_network_state_and_errors():
    cases = load_file(str(FIXTURES / "keras_small.cases.safetensors"))
    xs = cases["inputs"][0]
    net = dsnet.Network((FIXTURES / "keras_small.dsnet.safetensors").read_bytes())
    net.run(xs[:10])
    twin = copy.copy(net)
    np.testing.assert_array_equal(net.run(xs[10:]), twin.run(xs[10:]))  # run continues the state
    assert net.latent.shape == (net.latent_width,)
    bad = xs[:2].copy()
    bad[1, 3] = np.nan
    before = twin.step(xs[0])
    twin2 = copy.copy(net)
    _raises("NON_FINITE", net.run, bad)
    _raises("WRONG_LENGTH", net.step, xs[0][:-1])
    np.testing.assert_array_equal(net.step(xs[0]), twin2.step(xs[0]))  # nothing ran
    assert before.shape == (100,)
    _raises("IO", dsnet.Network, "/nonexistent.dsnet.safetensors")
    _raises("MALFORMED_FILE", dsnet.Network, b"\x00" * 16)
    net.close()
    _raises("INVALID_ARGUMENT", net.step, xs[0], match="closed")


@needs_library
def test_speed_options_reach_the_model():
    m = dsnet.Model(
        isa="scalar", pose_blend_shapes="f32", dense_weights="bf16", decoder_compute="bf16", threads=2, parallel_step=True
    )
    assert m.params == {
        "isa": "scalar",
        "pose_blend_shapes": "f32",
        "dense_weights": "bf16",
        "decoder_compute": "bf16",
        "threads": 2,
        "parallel_step": True,
    }
    assert m.pose_blend_shapes_storage == "f32"
    # Defaults: isa resolves to the level in use.
    d = dsnet.Model(body=BODY)
    assert d.params["isa"] == d.isa != "auto"
    assert (d.params["pose_blend_shapes"], d.params["decoder_compute"], d.params["threads"]) == ("as_stored", "f32", 0)
    assert d.pose_blend_shapes_storage == "f32"  # the fixture stores f32
    assert d.params["parallel_step"] is False
    for kwargs in ({"pose_blend_shapes": "f8"}, {"dense_weights": 3}, {"decoder_compute": "f16"}, {"threads": -1}, {"threads": 1.5}, {"parallel_step": 1}):
        with pytest.raises(ValueError, match=next(iter(kwargs))):
            dsnet.Model(**kwargs)


def _batch_motion(n, f, j=24):
    k = np.arange(3 * j)
    poses = np.stack([0.3 * np.sin(0.4 * f + 0.7 * k + 1.3 * i) for i in range(n)]).astype(np.float32)
    transls = np.array([[0.1 * i, 0.0, 0.05 * f] for i in range(n)], dtype=np.float32)
    return poses, transls


@needs_library
def test_step_batch_agrees_with_single_steps_and_thread_counts():
    m1 = dsnet.Model(dynamics="demo", threads=1)
    m3 = dsnet.Model(dynamics="demo", threads=3)
    assert (m1.threads, m3.threads) == (1, 3)
    betas = [[0.4 * i - 0.4, 0.1] for i in range(3)]
    batched1 = [m1.character(b) for b in betas]
    batched3 = [m3.character(b) for b in betas]
    single = [m1.character(b) for b in betas]
    worst = 0.0
    for f in range(4):  # frames 0, 1 are start-up frames; the network runs from frame 2
        poses, transls = _batch_motion(3, f)
        v1 = m1.step_batch(batched1, poses, transls)
        v3 = m3.step_batch(batched3, poses, transls)
        assert v1.shape == (3, m1.num_vertices, 3) and v1.dtype == np.float32
        assert np.array_equal(v1, v3), "splitting over threads changes no bit"
        for i, ch in enumerate(single):
            ref = ch.step(poses[i], transls[i])
            np.testing.assert_array_equal(v1[i], batched1[i].vertices)
            worst = max(worst, float(np.abs(v1[i] - ref).max()))
    # f32 rounding only (batched sums in another order): 1e-6 of the body's 1.7 m extent.
    assert worst <= 1.7e-6
    assert batched1[0].frame_index == 4
    # transls default to zero; an empty batch is fine.
    assert m1.step_batch(batched1, _batch_motion(3, 4)[0]).shape == (3, m1.num_vertices, 3)
    assert m1.step_batch([], np.zeros((0, 72))).shape == (0, m1.num_vertices, 3)


@needs_library
def test_step_batch_reports_refused_characters_and_steps_the_others():
    m = dsnet.Model(dynamics="demo", threads=2)
    other = dsnet.Model(dynamics="demo")
    chars = [m.character() for _ in range(3)] + [other.character()]
    poses, transls = _batch_motion(4, 0)
    m.step_batch(chars[:3], poses[:3], transls[:3])
    before = [c.vertices for c in chars]
    poses, transls = _batch_motion(4, 1)
    poses[1, 4] = np.nan
    with pytest.raises(dsnet.BatchError) as info:
        m.step_batch(chars, poses, transls)
    e = info.value
    assert isinstance(e, dsnet.Error) and e.status == "BATCH_PARTIAL"
    assert e.statuses == ["OK", "NON_FINITE", "OK", "MISMATCH"]
    assert sorted(e.errors) == [1, 3] and e.stepped == 2
    assert "pose" in e.errors[1].message and "another model" in e.errors[3].message
    assert "characters[1]" in e.message and "characters[3]" in e.message
    for i in (1, 3):
        assert np.isnan(e.vertices[i]).all()
        np.testing.assert_array_equal(chars[i].vertices, before[i])  # unchanged
    for i in (0, 2):
        np.testing.assert_array_equal(e.vertices[i], chars[i].vertices)
        assert not np.array_equal(chars[i].vertices, before[i])  # stepped

    # Whole-call failures step nothing.
    snapshot = [c.vertices for c in chars[:3]]
    poses, transls = _batch_motion(3, 2)
    _raises("INVALID_ARGUMENT", m.step_batch, [chars[0], chars[1], chars[0]], poses, transls, match="characters[2] is characters[0] again")
    _raises("WRONG_LENGTH", m.step_batch, chars[:3], poses[:2], transls)
    _raises("WRONG_LENGTH", m.step_batch, chars[:3], poses, transls[:2])
    with pytest.raises(TypeError):
        m.step_batch([chars[0], "x"], poses[:2], transls[:2])
    for c, s in zip(chars[:3], snapshot):
        np.testing.assert_array_equal(c.vertices, s)
    closed = m.character()
    closed.close()
    _raises("INVALID_ARGUMENT", m.step_batch, [chars[0], closed], poses[:2], transls[:2], match="closed")
    # Still usable afterwards.
    assert m.step_batch(chars[:3], poses, transls).shape == (3, m.num_vertices, 3)


def _demo_walk(**options):
    # The generated demo weights ("demo-z8"): the precision bounds of docs/KERNELS.md are theirs.
    m = dsnet.Model(dynamics="demo-z8", **options)
    ch = m.character([0.5, -0.2])
    k = np.arange(72)
    return np.array([ch.step(0.3 * np.sin(0.2 * f + 0.7 * k), [0, 0, 0.02 * f]) for f in range(30)])


@needs_library
@pytest.mark.parametrize("storage,bound_um", [("f16", 37.0), ("bf16", 180.0)])
def test_dense_weight_storage_reaches_the_model(storage, bound_um):
    # Bounds: docs/KERNELS.md (demo z8 walk, measured x 2). Zero difference would mean the keyword
    # was dropped on the way to the model.
    d = np.linalg.norm(_demo_walk(dense_weights=storage) - _demo_walk(), axis=-1).max() * 1e6
    assert 0.0 < d <= bound_um, d


@needs_library
def test_bf16_decoder_compute_reaches_the_model():
    # Bound: tests/kernels/decoder_cheb.rs (demo offsets <= 200 um per coordinate), sqrt(3) x for a vertex.
    d = np.linalg.norm(_demo_walk(decoder_compute="bf16") - _demo_walk(), axis=-1).max() * 1e6
    assert 0.0 < d <= 200.0 * 3**0.5, d


@needs_library
@pytest.mark.parametrize("storage,bound_um", [("f16", 3.0), ("bf16", 21.0)])
def test_pose_blend_shape_storage_reaches_the_model(storage, bound_um):
    # Bounds: docs/KERNELS.md (demo walk, measured x 2); the demo body stores f32.
    assert dsnet.Model(pose_blend_shapes=storage).pose_blend_shapes_storage == storage
    d = np.linalg.norm(_demo_walk(pose_blend_shapes=storage) - _demo_walk(), axis=-1).max() * 1e6
    assert 0.0 < d <= bound_um, d


@needs_library
def test_int8_pose_blend_shapes_reach_the_model_and_match_the_converter(tmp_path):
    # Bound: docs/KERNELS.md (demo walk 81 um measured, the 0.1 mm goal asserted).
    assert dsnet.Model(pose_blend_shapes="int8").pose_blend_shapes_storage == "int8"
    d = np.linalg.norm(_demo_walk(pose_blend_shapes="int8") - _demo_walk(), axis=-1).max() * 1e6
    assert 0.0 < d <= 100.0, d
    with pytest.raises(dsnet.Error, match="dense_weights"):
        dsnet.Model(dense_weights="int8")
    # The converter's int8 file holds the bits the loader's int8 quantization gives.
    from dsnet import convert

    official = convert.read_official(str(FIXTURES / "body_small.npz"))
    for storage in ("int8", "f32"):
        body = convert.build_body(official, storage=storage)
        (tmp_path / f"{storage}.body.safetensors").write_bytes(body.to_bytes())
    stored = dsnet.Model(body=tmp_path / "int8.body.safetensors")
    quantized = dsnet.Model(body=tmp_path / "f32.body.safetensors", pose_blend_shapes="int8")
    assert stored.pose_blend_shapes_storage == quantized.pose_blend_shapes_storage == "int8"
    pose = 0.3 * np.sin(np.arange(3 * stored.num_joints, dtype=np.float32))
    a = dsnet.Character(stored, np.zeros(3, np.float32)).step(pose, np.zeros(3, np.float32))
    b = dsnet.Character(quantized, np.zeros(3, np.float32)).step(pose, np.zeros(3, np.float32))
    assert np.array_equal(a, b)
