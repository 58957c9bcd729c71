"""dsnet.motion (readers, writers, joint mapping, betas, axes, interpolation, resampling),
dsnet.procedural, and the broken-file corpus (motion_corpus.py)."""

from __future__ import annotations

import ctypes
import json
import math
import re
import subprocess
import sys
import warnings

import numpy as np
import pytest

from dsnet_testutil import PYTHON_DIR, skip_without_library

import dsnet.motion as M
from dsnet import procedural

RNG = np.random.default_rng(7)


def _ref_interp_joint(a, b, t):
    """The runtime's interpolation rule (docs/C_API.md "The game loop", src/body/rotation.rs
    `interpolate_pose`) transcribed with Python floats and the math module (independent of numpy):
    the shortest-arc slerp, then the principal axis-angle vector if both inputs are within pi
    (1e-6 of slack), else of the rotation's vectors (theta + 2 pi n) k the one nearest the lerp of
    the inputs (0 on a tie, within 1e-9 of a turn)."""
    if t == 0.0:
        return list(a)
    if t == 1.0:
        return list(b)

    def quat(r):
        th = math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
        if th == 0:
            return [1.0, 0.0, 0.0, 0.0]
        s = math.sin(th / 2)
        return [math.cos(th / 2)] + [s * x / th for x in r]

    qa, qb = quat([float(x) for x in a]), quat([float(x) for x in b])
    dot = sum(x * y for x, y in zip(qa, qb))
    if dot < 0:
        qb = [-x for x in qb]
    d = min(sum(x * y for x, y in zip(qa, qb)), 1.0)
    if d > 0.9995:
        q = [(1 - t) * x + t * y for x, y in zip(qa, qb)]
        n = math.sqrt(sum(x * x for x in q))
        q = [x / n for x in q]
    else:
        w0 = math.acos(d)
        q = [(math.sin((1 - t) * w0) * x + math.sin(t * w0) * y) / math.sin(w0) for x, y in zip(qa, qb)]
    if q[0] < 0:
        q = [-x for x in q]
    s = math.sqrt(q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    near = [(1 - t) * float(x) + t * float(y) for x, y in zip(a, b)]
    if s == 0:
        n = math.sqrt(sum(x * x for x in near))
        axis, theta = ([x / n for x in near], 0.0) if n else ([0.0, 0.0, 0.0], 0.0)
    else:
        axis, theta = [x / s for x in q[1:]], 2 * math.atan2(s, q[0])
    turns = (sum(x * k for x, k in zip(near, axis)) - theta) / (2 * math.pi)
    principal = all(math.sqrt(sum(float(x) ** 2 for x in r)) <= math.pi + 1e-6 for r in (a, b))
    if principal or abs(turns) <= 0.5 + 1e-9:
        if s == 0:
            return [0.0, 0.0, 0.0]
        f = 2 * math.atan2(s, q[0]) / s
        return [f * x for x in q[1:]]
    angle = theta + 2 * math.pi * math.copysign(math.floor(abs(turns) + 0.5), turns)
    return [k * angle for k in axis]


def _poses(n_joints=24, frames=2, scale=1.5):
    p = (RNG.standard_normal((frames, n_joints, 3)) * scale).astype(np.float32)
    p[:, 0] = 0.0  # zero rotations
    p[:, 1] = p[0, 1] if frames else 0  # identical joints
    return p


def test_interpolation_matches_an_independent_transcription():
    a, b = _poses(frames=2)
    b[2] = -a[2]  # opposite rotation (shortest arc)
    b[3] = a[3] * 1.0001  # nearly identical: the nlerp branch
    b[4] = a[4] / np.linalg.norm(a[4]) * (2 * np.pi - np.linalg.norm(a[4]))  # the same rotation the long way
    for t in (0.0, 0.25, 0.5, 0.9, 1.0):
        got = M.interpolate_pose(a.reshape(-1), b.reshape(-1), t).reshape(24, 3)
        ref = np.array([_ref_interp_joint(a[j], b[j], t) for j in range(24)], np.float64).astype(np.float32)
        ulps = np.abs(got.view(np.int32).astype(np.int64) - ref.view(np.int32).astype(np.int64))
        assert ulps.max() <= 1, (t, ulps.max())  # numpy's and libm's f64 sin/acos may differ by an f64 ulp
        if t == 0.0:
            assert got.tobytes() == a.tobytes()
        if t == 1.0:
            assert got.tobytes() == b.tobytes()


def test_interpolation_about_one_axis_is_angle_lerp():
    axis = np.array([0.3, -0.5, 0.81])
    axis /= np.linalg.norm(axis)
    a, b = (axis * 0.4).astype(np.float32), (axis * 2.2).astype(np.float32)
    for t in np.linspace(0.05, 0.95, 7):
        got = M.interpolate_pose(a, b, t).astype(np.float64)
        np.testing.assert_allclose(got, axis * (0.4 + t * (2.2 - 0.4)), atol=2e-6)
    with pytest.raises(M.MotionError, match=r"\[0, 1\]"):
        M.interpolate_pose(a, b, 1.5)


def _c_interpolate():
    from dsnet import _library

    lib = _library.load()
    if not hasattr(lib, "dsnet_pose_interpolate"):
        return None
    f = lib.dsnet_pose_interpolate
    fp = ctypes.POINTER(ctypes.c_float)
    f.restype = ctypes.c_int
    f.argtypes = [fp, fp, ctypes.c_size_t, ctypes.c_double, fp, ctypes.c_size_t]

    def run(a, b, t):
        a = np.ascontiguousarray(a, np.float32)
        b = np.ascontiguousarray(b, np.float32)
        out = np.zeros_like(a)
        _library.check(lib, f(a.ctypes.data_as(fp), b.ctypes.data_as(fp), a.size, t, out.ctypes.data_as(fp), out.size))
        return out

    return run


@skip_without_library()
def test_interpolation_bit_identical_to_the_library():
    run = _c_interpolate()
    if run is None:
        pytest.skip("this libdsnet does not export dsnet_pose_interpolate yet (the lead adds it at merge)")
    for _ in range(20):
        a, b = _poses(frames=2, scale=RNG.uniform(0.01, 3))
        b[5] = -a[5]
        b[6] = a[6] * 1.00001
        for t in (0.0, 1e-7, 1 / 3, 0.5, 0.75, 1.0):
            lib = run(a.reshape(-1), b.reshape(-1), t)
            # resample goes through the library: bit-identical to what advance feeds the model.
            rows = M._library_interpolate(a.reshape(1, -1), b.reshape(1, -1), np.array([t]))
            assert rows[0].tobytes() == lib.tobytes(), t
            # numpy's fallback: the same rule; numpy's and the library's libm differ in the last bit.
            ours = M.interpolate_pose(a.reshape(-1), b.reshape(-1), t)
            np.testing.assert_array_max_ulp(ours, lib, maxulp=2)


def _motion(frames=25, fps=120.0, layout="smplh"):
    return M.Motion(poses=_poses(M.LAYOUTS[layout], frames, 0.6), trans=RNG.standard_normal((frames, 3)),
                    fps=fps, betas=RNG.standard_normal(16), layout=layout, up="z")


def test_resampling_120_to_60_is_exact_decimation_and_others_interpolate():
    m = _motion(frames=241)
    r = M.resample(m, 60)
    assert r.num_frames == 121 and r.fps == 60
    assert r.poses.tobytes() == m.poses[::2].tobytes() and r.trans.tobytes() == m.trans[::2].tobytes()
    r = M.resample(m, 100)  # frame k at k/100 s: source position 1.2 k
    assert r.num_frames == 201
    k = 7
    i, t = 8, 0.4  # 1.2 * 7 = 8.4
    np.testing.assert_array_equal(r.poses[k], M.interpolate_pose(m.poses[i], m.poses[i + 1], t))
    np.testing.assert_array_equal(r.trans[k], M.interpolate_translation(m.trans[i], m.trans[i + 1], t))
    assert M.resample(m, 120) is m
    assert M.resample(_motion(frames=100, fps=100.0), 60).num_frames == 60  # 0.99 s: frames at 0 .. 59/60 s


def test_amass_smplh_and_smplx_files(tmp_path):
    n = 12
    poses = RNG.standard_normal((n, 156)) * 0.3
    trans = RNG.standard_normal((n, 3))
    np.savez(tmp_path / "h.npz", poses=poses, trans=trans, betas=np.arange(16) / 10, mocap_framerate=120.0,
             gender=np.array("male"), dmpls=np.zeros((n, 8)))
    m = M.load(tmp_path / "h.npz")
    assert (m.layout, m.up, m.fps, m.gender, m.num_frames) == ("smplh", "z", 120.0, "male", n)
    np.testing.assert_array_equal(m.poses, poses.astype(np.float32).reshape(n, 52, 3))
    np.testing.assert_array_equal(m.betas, (np.arange(16) / 10).astype(np.float32))
    px = RNG.standard_normal((n, 165)) * 0.3
    np.savez(tmp_path / "x.npz", poses=px, trans=trans, betas=np.zeros(300), num_betas=np.array(10),
             mocap_frame_rate=60.0, gender=np.array(b"female"))
    x = M.load(tmp_path / "x.npz")
    assert (x.layout, x.fps, x.gender, x.betas.size) == ("smplx", 60.0, "female", 10)
    # the split form of the SMPL-X release: root_orient, pose_body, pose_jaw, pose_eye, pose_hand
    np.savez(tmp_path / "xs.npz", root_orient=px[:, :3], pose_body=px[:, 3:66], pose_jaw=px[:, 66:69],
             pose_eye=px[:, 69:75], pose_hand=px[:, 75:], trans=trans, mocap_frame_rate=60.0)
    np.testing.assert_array_equal(M.load(tmp_path / "xs.npz").poses, x.poses)


def test_smpl_codec_read_write_round_trip(tmp_path):
    n = 9
    body = (RNG.standard_normal((n, 22, 3)) * 0.3).astype(np.float32)
    lh, rh = (RNG.standard_normal((2, n, 15, 3)) * 0.2).astype(np.float32)
    with open(tmp_path / "a.smpl", "wb") as f:  # written by hand to the format description
        np.savez(f, codecVersion=np.array(1), smplVersion=np.array(1), gender=np.array(2),
                 shapeParameters=np.ones(10, np.float32), frameCount=np.array(n), frameRate=np.array(30.0),
                 bodyTranslation=np.ones((n, 3), np.float32), bodyPose=body, leftHandPose=lh, rightHandPose=rh)
    m = M.load(tmp_path / "a.smpl")
    assert (m.layout, m.up, m.gender, m.fps) == ("smplh", "y", "female", 30.0)
    np.testing.assert_array_equal(m.poses, np.concatenate([body, lh, rh], 1))
    M.save_smpl(tmp_path / "b.smpl", m)
    m2 = M.load_smpl(tmp_path / "b.smpl")
    for k in ("poses", "trans", "betas"):
        np.testing.assert_array_equal(getattr(m2, k), getattr(m, k))
    assert (m2.layout, m2.gender, m2.fps, m2.num_frames) == (m.layout, m.gender, m.fps, n)
    with np.load(tmp_path / "b.smpl", allow_pickle=False) as z:
        assert z["bodyPose"].shape == (n, 22, 3) and int(z["smplVersion"]) == 1 and int(z["frameCount"]) == n
    # AMASS-style writer: z-up, read back as z-up, converted back equals the original
    M.save_amass(tmp_path / "c.npz", m)
    back = M.to_up(M.load(tmp_path / "c.npz"), "y")
    np.testing.assert_allclose(back.poses, m.poses, atol=2e-6)
    np.testing.assert_allclose(back.trans, m.trans, atol=1e-6)


def test_joint_mapping():
    h = _motion(frames=4, layout="smplh")
    s = M.to_joints(h, 24, hands="index")
    assert s.layout == "smpl" and s.poses.shape == (4, 24, 3)
    np.testing.assert_array_equal(s.poses[:, :22], h.poses[:, :22])
    np.testing.assert_array_equal(s.poses[:, 22], h.poses[:, 22])  # left index-finger base
    np.testing.assert_array_equal(s.poses[:, 23], h.poses[:, 37])  # right index-finger base
    assert not M.to_joints(h, 24, hands="zero").poses[:, 22:].any()
    x = _motion(frames=4, layout="smplx")
    s = M.to_joints(x, 24)
    np.testing.assert_array_equal(s.poses[:, 22], x.poses[:, 25])
    np.testing.assert_array_equal(s.poses[:, 23], x.poses[:, 40])
    hx = M.to_joints(x, 52)
    np.testing.assert_array_equal(hx.poses[:, 22:], x.poses[:, 25:])
    up = M.to_joints(s, 55)
    np.testing.assert_array_equal(up.poses[:, :22], s.poses[:, :22])
    assert not up.poses[:, 22:].any()
    with pytest.raises(M.MotionError, match="joints"):
        M.to_joints(h, 30)
    with pytest.raises(M.MotionError, match="hands"):
        M.to_joints(h, 24, hands="thumb")


def test_betas_are_truncated_with_a_warning_or_padded():
    with pytest.warns(UserWarning, match="16 values, the body takes 10"):
        b = M.fit_betas(np.arange(16), 10)
    np.testing.assert_array_equal(b, np.arange(10, dtype=np.float32))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        np.testing.assert_array_equal(M.fit_betas([1, 2], 4), np.array([1, 2, 0, 0], np.float32))


@skip_without_library()
def test_up_axis_conversion_rotates_the_posed_mesh():
    import dsnet

    model = dsnet.Model()
    m = procedural.generate("walk", seconds=0.1, fps=60)
    ch = model.character([0.5])
    ch.step(np.zeros(72), [0, 0, 0])
    pelvis = ch.rest_joints[0]
    z = M.to_up(m, "z", pelvis=pelvis)
    assert z.up == "z"
    R = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # y-up -> z-up: +y becomes +z
    for f in (0, 5):
        vy = ch.step(m.poses[f].reshape(-1), m.trans[f]).astype(np.float64)
        vz = ch.step(z.poses[f].reshape(-1), z.trans[f]).astype(np.float64)
        np.testing.assert_allclose(vz, vy @ R.T, atol=2e-5)
    back = M.to_up(z, "y", pelvis=pelvis)
    np.testing.assert_allclose(back.poses, m.poses, atol=2e-6)
    np.testing.assert_allclose(back.trans, m.trans, atol=2e-6)


def test_broken_file_corpus_gives_errors_naming_the_problem(tmp_path):
    """Every broken file of motion_corpus.py (a hand-written case or more for each validation rule
    of the readers, and the inputs the motion fuzzer crashed on) gives a MotionError naming the key
    or shape; every deterministic mutation of a valid file (bit flips, truncations, zip header
    edits) loads into a valid motion or gives a MotionError naming the file, through each of the
    three readers. Run in a child process with a timeout, so a hang fails the test instead of
    stalling the suite."""
    code = f"""
import json, sys
sys.path[:0] = [{str(PYTHON_DIR)!r}, {str(PYTHON_DIR / 'tests')!r}]
import motion_corpus, dsnet.motion as M
out = []
def run(reader, path):
    try:
        return "loaded: " + str(motion_corpus.motion_problem(reader(path)))
    except M.MotionError as e:
        return "MotionError: " + str(e)
    except BaseException as e:
        return "CRASH " + type(e).__name__ + ": " + str(e)
for path, expected in motion_corpus.write_corpus({str(tmp_path / 'broken')!r}):
    out.append([path.name, expected, run(M.load, path)])
for path in motion_corpus.write_mutations({str(tmp_path / 'mutated')!r}):
    for reader in (M.load, M.load_amass, M.load_smpl):
        out.append([path.name, None, run(reader, path)])
print(json.dumps(out))
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    results = json.loads(r.stdout)
    broken = [x for x in results if x[1] is not None]
    mutated = [x for x in results if x[1] is None]
    assert len(broken) >= 120 and len(mutated) >= 3 * 400
    for name, expected, got in broken:
        assert got.startswith("MotionError: ") and expected in got, (name, expected, got)
    loaded = 0
    for name, _, got in mutated:
        # a mutation that still loads (a flipped timestamp, a changed member count) must be valid
        assert got == "loaded: None" or (got.startswith("MotionError: ") and name in got), (name, got)
        loaded += got == "loaded: None"
    assert loaded < len(mutated) / 2  # most mutations break the file: the corpus reaches the checks


def test_bombs_are_refused_before_allocating(tmp_path):
    """Files (all under 30 kB) whose .npy header claims 100 GB or 1 GB, an 800 MB string or 10^12
    zero-size elements, whose zip entry declares 4 GB, whose members declare 3 GB in all, or
    that hold 300 members: MotionError, and the reader's peak traced allocation (tracemalloc,
    which numpy reports its buffers to) stays under 1 MB. numpy's own loader allocates the claimed
    1 GB array before finding the data missing (the control: the measurement sees allocations)."""
    import tracemalloc

    import motion_corpus

    cases = {p.name: (p, e) for p, e in motion_corpus.write_corpus(tmp_path)}
    bombs = [n for n in cases if n.startswith("bomb_")]
    assert len(bombs) == 7
    for name in bombs:
        path, expected = cases[name]
        assert path.stat().st_size < 30000
        tracemalloc.start()
        try:
            with pytest.raises(M.MotionError, match=re.escape(expected)):
                M.load(path)
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        assert peak < 1 << 20, (name, peak)
    tracemalloc.start()
    try:
        with np.load(cases["bomb_npy_1gb.npz"][0]) as f, pytest.raises(ValueError, match="EOF"):
            f["poses"]
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak >= 1 << 30


def test_reader_takes_any_npy_layout_and_decodes_text(tmp_path):
    """Fortran-order and big-endian arrays read as numpy reads them; a gender stored as bytes or
    as UCS-4 beyond U+10FFFF (numpy's .item() raises SystemError on it) decodes, the latter to
    U+FFFD."""
    import motion_corpus

    poses = RNG.standard_normal((6, 156))
    d = {"poses": np.asfortranarray(poses).astype(">f8"), "trans": np.asfortranarray(RNG.standard_normal((6, 3))),
         "mocap_framerate": np.array(60, ">i2"), "gender": np.array(b"male")}
    np.savez(tmp_path / "a.npz", **d)
    m = M.load(tmp_path / "a.npz")
    np.testing.assert_array_equal(m.poses, poses.astype(np.float32).reshape(6, 52, 3))
    np.testing.assert_array_equal(m.trans, d["trans"].astype(np.float32))
    assert m.fps == 60.0 and m.gender == "male"
    raw = motion_corpus._with_member(motion_corpus._amass(), "gender.npy",
                                     motion_corpus.npy(">U2", (), b"\x00\x00\x00m\xff\xff\xff\xff"))
    (tmp_path / "g.npz").write_bytes(raw)
    assert M.load(tmp_path / "g.npz").gender == "m\ufffd"


def test_procedural_motions():
    for kind in procedural.KINDS:
        m = procedural.generate(kind, seconds=3.0, fps=60, seed=1)
        assert m.num_frames == 180 and m.layout == "smpl" and m.up == "y"
        assert np.isfinite(m.poses).all() and np.abs(m.poses).max() < 3
        again = procedural.generate(kind, seconds=3.0, fps=60, seed=1)
        assert again.poses.tobytes() == m.poses.tobytes()
        assert procedural.generate(kind, seconds=3.0, fps=60, seed=2).poses.tobytes() != m.poses.tobytes()
    walk = procedural.generate("walk", seconds=2.0, fps=60, speed=1.5)
    assert abs((walk.trans[-1, 2] - walk.trans[0, 2]) / (119 / 60) - 1.8) < 1e-3
    jump = procedural.generate("jump", seconds=2.0, fps=60)
    assert jump.trans[:, 1].max() > 0.2 and jump.trans[:, 1].min() < -0.1  # flight and crouch
    assert procedural.generate("walk", 1.0, 30, layout="smplx").poses.shape == (30, 55, 3)
    with pytest.raises(M.MotionError, match="kind"):
        procedural.generate("dance")


def test_resampling_keeps_a_winding_root_on_its_branch():
    # A root yaw written continuously past pi (2.6 -> 4.2 rad about y) resampled 120 -> 50 Hz: the
    # interpolated frames stay on the file's branch (the runtime's rule), not the principal vector
    # (a 2 pi jump the research features read as a spin). One axis: the slerp is the angle's lerp;
    # tolerance 4 f32 ulps of 4.2 rad.
    n = 121
    poses = np.zeros((n, M.LAYOUTS["smpl"], 3), np.float32)
    poses[:, 0, 1] = np.linspace(2.6, 4.2, n, dtype=np.float32)
    m = M.Motion(poses=poses, trans=np.zeros((n, 3), np.float32), fps=120.0, betas=np.zeros(10, np.float32),
                 layout="smpl", up="y")
    out = M.resample(m, 50.0)
    yaw = out.poses[:, 0, 1].astype(np.float64)
    i, t = M._sample_positions(n, 120.0, 50.0)
    src = poses[:, 0, 1].astype(np.float64)
    want = src[i] + t * (src[np.minimum(i + 1, n - 1)] - src[i])
    np.testing.assert_allclose(yaw, want, atol=4 * 4.2 * np.finfo(np.float32).eps)
    assert np.all(np.diff(yaw) > 0)
    np.testing.assert_array_equal(out.poses[:, 0, [0, 2]], 0.0)
