"""Cache writers and readers (PC2, MDD, OBJ, NPZ), ``dsnet bake`` end to end (an AMASS-style 120 Hz
file to a PC2 equal to stepping the binding on the resampled poses), the gain, Ctrl-C, and the
preview picture."""

from __future__ import annotations

import os
import struct
import subprocess
import sys

import numpy as np
import pytest

from dsnet_testutil import PYTHON_DIR, REPO, skip_without_library

import dsnet.cache as C
import dsnet.motion as M
from dsnet import procedural

RNG = np.random.default_rng(3)


def test_pc2_header_follows_the_format_and_round_trips(tmp_path):
    frames = RNG.standard_normal((5, 7, 3)).astype(np.float32)
    with C.PC2Writer(tmp_path / "a.pc2", 7, start_frame=3) as w:
        for f in frames[:2]:
            w.write(f)
        w.write_many(frames[2:])
    raw = (tmp_path / "a.pc2").read_bytes()
    magic, version, nv, start, sampling, nf = struct.unpack("<12siiffi", raw[:32])
    assert (magic, version, nv, start, sampling, nf) == (b"POINTCACHE2\0", 1, 7, 3.0, 1.0, 5)
    assert len(raw) == 32 + 5 * 7 * 12
    np.testing.assert_array_equal(np.frombuffer(raw[32:], "<f4").reshape(5, 7, 3), frames)
    data, s, smp = C.read_pc2(tmp_path / "a.pc2")
    np.testing.assert_array_equal(data, frames)
    (tmp_path / "b.pc2").write_bytes(raw[:-4])
    with pytest.raises(C.CacheError, match="bytes"):
        C.read_pc2(tmp_path / "b.pc2")
    (tmp_path / "c.pc2").write_bytes(b"POINTCACHE3\0" + raw[12:])
    with pytest.raises(C.CacheError, match="magic"):
        C.read_pc2(tmp_path / "c.pc2")


def test_mdd_is_big_endian_and_an_early_close_rewrites_it(tmp_path):
    frames = RNG.standard_normal((6, 4, 3)).astype(np.float32)
    with C.MDDWriter(tmp_path / "a.mdd", 4, 6, fps=60.0) as w:
        w.write_many(frames)
    raw = (tmp_path / "a.mdd").read_bytes()
    assert struct.unpack(">ii", raw[:8]) == (6, 4) and len(raw) == 8 + 6 * 4 + 6 * 4 * 12
    np.testing.assert_array_equal(np.frombuffer(raw[8:32], ">f4"), (np.arange(6) / 60).astype(np.float32))
    data, times = C.read_mdd(tmp_path / "a.mdd")
    np.testing.assert_array_equal(data, frames)
    with C.MDDWriter(tmp_path / "b.mdd", 4, 6, fps=30.0) as w:  # interrupted after 4 of 6 frames
        w.write_many(frames[:4])
    data, times = C.read_mdd(tmp_path / "b.mdd")
    np.testing.assert_array_equal(data, frames[:4])
    np.testing.assert_array_equal(times, (np.arange(4) / 30).astype(np.float32))


def test_obj_single_and_sequence_with_faces_and_normals(tmp_path):
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], np.float32)
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])  # a tetrahedron, outward
    with C.OBJWriter(tmp_path / "one.obj", faces, sequence=False) as w:
        w.write(v)
    rv, rn, rf = C.read_obj(tmp_path / "one.obj")
    np.testing.assert_allclose(rv, v)
    np.testing.assert_array_equal(rf, faces)
    assert rn.shape == (4, 3) and np.allclose(np.linalg.norm(rn, axis=1), 1, atol=1e-5)
    assert (np.einsum("ij,ij->i", rn, v - v.mean(0)) > 0).all()  # normals point out
    with C.OBJWriter(tmp_path / "seq.obj", faces, start_frame=10) as w:
        w.write_many([v, v + 1])
    paths = C.obj_sequence_paths(tmp_path / "seq.obj", 2, 10)
    assert [p.name for p in paths] == ["seq_000010.obj", "seq_000011.obj"]
    np.testing.assert_allclose(C.read_obj(paths[1])[0], v + 1)


def test_npz_streams_and_round_trips(tmp_path):
    v, o, j = (RNG.standard_normal((3, n, 3)).astype(np.float32) for n in (5, 5, 2))
    with C.NPZWriter(tmp_path / "a.npz", 5, 2, faces=[[0, 1, 2]], fps=60.0) as w:
        w.write(v[0], o[0], j[0])
        w.write_many(v[1:], o[1:], j[1:])
    z = C.read_npz(tmp_path / "a.npz")
    np.testing.assert_array_equal(z["vertices"], v)
    np.testing.assert_array_equal(z["dynamic_offsets"], o)
    np.testing.assert_array_equal(z["joints"], j)
    assert float(z["fps"]) == 60.0 and z["faces"].dtype == np.int32
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".part")]


def _amass_file(path, kind="demo", seconds=1.5):
    """A procedural motion as an AMASS SMPL+H file at 120 Hz (z-up), written with numpy directly."""
    m = M.to_up(procedural.generate(kind, seconds=seconds, fps=120, layout="smplh"), "z")
    np.savez(path, poses=m.flat_poses().astype(np.float64), trans=m.trans.astype(np.float64),
             betas=np.r_[0.8, -0.4, np.zeros(14)], mocap_framerate=np.array(120.0), gender=np.array("neutral"))
    return path


def _run(*args, **kw):
    env = dict(os.environ, PYTHONPATH=str(PYTHON_DIR))
    return subprocess.run([sys.executable, "-m", "dsnet", *map(str, args)], capture_output=True, text=True,
                          env=env, cwd=kw.get("cwd"), timeout=600)


@skip_without_library()
def test_bake_cli_amass_120hz_to_pc2_equals_stepping_the_binding(tmp_path):
    import dsnet
    from dsnet import bake as B

    src = _amass_file(tmp_path / "walk.npz")
    r = _run("bake", src, "-o", tmp_path / "walk.pc2", "--threads", "2")
    assert r.returncode == 0, r.stderr
    assert "walk.pc2" in r.stdout and "Mesh Cache" in r.stdout
    # off a terminal: no progress bar; the file's 16 betas are cut to the body's 10 with a warning
    assert r.stderr == "dsnet bake: warning: betas of %s: 16 values, the body takes 10; the rest are dropped\n" % src
    data, start, sampling = C.read_pc2(tmp_path / "walk.pc2")
    # the reference: the resampled poses (every second 120 Hz frame), y-up, stepped one by one
    model = dsnet.Model(dynamics="demo")
    motion = M.load(src)
    assert motion.num_frames == 180
    with pytest.warns(UserWarning, match="16 values"):
        prep = B.prepare(model, motion)
    assert prep.poses.shape == (90, 72) and prep.fps == 60
    ch = model.character(prep.betas)
    assert data.shape == (90, 6890, 3) and (start, sampling) == (0.0, 1.0)
    for f in range(90):
        assert ch.step(prep.poses[f], prep.trans[f]).tobytes() == np.asarray(data[f]).tobytes(), f
    assert np.abs(ch.dynamic_offsets).max() > 1e-4
    # 120 -> 60 Hz is decimation: the first frame's pose is the file's first pose mapped to SMPL, y-up
    first = M.to_up(M.to_joints(motion, 24), "y", pelvis=ch.rest_joints[0])
    np.testing.assert_array_equal(prep.poses[1], first.flat_poses()[2])


@skip_without_library()
@pytest.mark.parametrize("engine", ["library", "step"])
def test_bake_gain_offsets_only_frames_and_formats(tmp_path, engine):
    import dsnet
    from dsnet import bake as B

    model = dsnet.Model(dynamics="demo", threads=2)
    prep = B.prepare(model, procedural.generate("jump", seconds=1.0, fps=60), frames=(10, 50))
    assert prep.start_frame == 10 and prep.poses.shape[0] == 40
    res = B.bake(model, prep, tmp_path / "g.npz", gain=2.5, chunk=16, engine=engine, progress=False)
    assert res.engine == engine and res.frames == 40 and not res.interrupted
    z = C.read_npz(tmp_path / "g.npz")
    ch = model.character(prep.betas)
    for f in range(40):
        ch.step(prep.poses[f], prep.trans[f])
        off = ch.dynamic_offsets * np.float32(2.5)
        v = ch.pose_with_offsets(prep.poses[f], prep.trans[f], off)
        assert z["dynamic_offsets"][f].tobytes() == off.tobytes() and z["vertices"][f].tobytes() == v.tobytes(), f
    B.bake(model, prep, tmp_path / "o.mdd", offsets_only=True, engine=engine, progress=False)
    data, times = C.read_mdd(tmp_path / "o.mdd")
    assert (data * np.float32(2.5)).tobytes() == z["dynamic_offsets"].tobytes()  # gain 1 there
    np.testing.assert_allclose(times, (10 + np.arange(40)) / 60, rtol=1e-6)


@skip_without_library()
def test_bake_interrupted_leaves_a_valid_truncated_cache(tmp_path):
    import dsnet
    from dsnet import bake as B

    model = dsnet.Model(dynamics="demo")
    prep = B.prepare(model, procedural.generate("walk", seconds=1.0, fps=60))

    def ctrl_c(done):
        if done >= 32:
            raise KeyboardInterrupt

    for ext in ("pc2", "mdd", "npz"):
        res = B.bake(model, prep, tmp_path / f"i.{ext}", chunk=16, progress=False, on_chunk=ctrl_c)
        assert res.interrupted and res.frames == 32 and res.total == 60
    assert C.read_pc2(tmp_path / "i.pc2")[0].shape == (32, 6890, 3)
    assert C.read_mdd(tmp_path / "i.mdd")[0].shape == (32, 6890, 3)
    assert C.read_npz(tmp_path / "i.npz")["vertices"].shape == (32, 6890, 3)


@skip_without_library()
def test_baker_state_equals_a_stepped_character():
    import dsnet

    model = dsnet.Model(dynamics="demo", threads=2)
    m = procedural.generate("arms", seconds=0.5, fps=60)
    b = model.baker([0.3], chunk=16)
    ch = model.character([0.3])
    for s in range(0, 30, 16):
        v, o, j = b.run(m.flat_poses()[s:s + 16], m.trans[s:s + 16])
        for f in range(len(v)):
            assert ch.step(m.flat_poses()[s + f], m.trans[s + f]).tobytes() == v[f].tobytes()
        assert b.save_state() == ch.save_state()
    with pytest.raises(dsnet.Error, match="bake frame 3"):
        p = m.flat_poses()[:5].copy()
        p[3, 0] = np.nan
        b.run(p, m.trans[:5])
    b.close()


@skip_without_library()
def test_preview_picture_is_not_blank_and_coloured_by_offsets(tmp_path):
    pytest.importorskip("matplotlib")
    import matplotlib.image as mpimg

    src = _amass_file(tmp_path / "demo.npz", seconds=3.0)
    r = _run("preview", src, "-o", tmp_path / "p.png", "--count", "4")
    assert r.returncode == 0, r.stderr
    img = mpimg.imread(tmp_path / "p.png")[..., :3]
    h, w, _ = img.shape
    assert h > 500 and w > 700
    body = img[: int(h * 0.62)]  # the strip of bodies above the plot
    r_, g, b = body[..., 0], body[..., 1], body[..., 2]
    drawn = (np.abs(body - 1).sum(-1) > 0.1).mean()  # not white background
    warm = ((r_ - b > 0.25) & (r_ > 0.5)).mean()  # yellow to red: coloured by offset
    assert 0.05 < drawn < 0.8, drawn
    assert warm > 0.01, warm
    assert body.std() > 0.1
    # from a baked .npz too
    r = _run("bake", src, "-o", tmp_path / "b.npz", "--frames", "0:60")
    assert r.returncode == 0, r.stderr
    r = _run("preview", tmp_path / "b.npz", "-o", tmp_path / "q.png")
    assert r.returncode == 0, r.stderr and (tmp_path / "q.png").stat().st_size > 20000


def test_cli_errors_are_messages_not_tracebacks(tmp_path):
    (tmp_path / "bad.npz").write_bytes(b"nope")
    r = _run("bake", tmp_path / "bad.npz", "-o", tmp_path / "x.pc2")
    assert r.returncode == 2 and "not an .npz" in r.stderr and "Traceback" not in r.stderr
    r = _run("motion", "walk", "-o", tmp_path / "w.smpl", "--seconds", "1")
    assert r.returncode == 0 and M.load(tmp_path / "w.smpl").num_frames == 120
    r = _run("bake", tmp_path / "w.smpl", "-o", tmp_path / "x.abc")
    assert r.returncode == 2 and "unknown format" in r.stderr
