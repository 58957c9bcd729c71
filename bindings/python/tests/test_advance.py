"""The game-loop calls of the binding (issue 10): Character.advance at any rate, teleport, gain,
vertex weights, level of detail, Model.advance_batch and interpolate_pose, on the demo dynamics.

Exactness claims are bit-for-bit (np.array_equal): advance runs the same library code as step."""

from __future__ import annotations

import numpy as np
import pytest

import dsnet  # noqa: E402  (dsnet_testutil puts the package on sys.path)
from dsnet_testutil import skip_without_library

pytestmark = skip_without_library()


def walk(t, j=24):
    p = np.zeros(3 * j, dtype=np.float32)
    p[3] = 0.5 * np.sin(6 * t)
    p[6] = -0.5 * np.sin(6 * t)
    p[3 * 16 + 2] = -1.0 + 0.3 * np.cos(6 * t)
    p[3 * 17 + 2] = 1.0 - 0.3 * np.cos(6 * t)
    return p, np.array([0.0, 0.05 * abs(np.sin(12 * t)), 1.2 * t], dtype=np.float32)


@pytest.fixture(scope="module")
def model():
    return dsnet.Model(dynamics="demo", isa="scalar")


def test_advance_at_the_model_rate_equals_step(model):
    a, b = model.character(), model.character()
    for f in range(20):
        p, t = walk(f / 60)
        va = a.step(p, t)
        vb = b.advance(p, t, dt=1 / 60)
        assert np.array_equal(va, vb), f
        assert np.array_equal(a.dynamic_offsets, b.dynamic_offsets)
    assert np.abs(b.dynamic_offsets).max() > 1e-4


def test_advance_at_120_hz_lands_on_every_second_call(model):
    stepped, advanced = model.character(), model.character()
    for call in range(24):
        p, t = walk(call / 120)
        v = advanced.advance(p, t, dt=1 / 120)
        if call % 2 == 0:
            assert np.array_equal(stepped.step(p, t), v)
        else:
            assert advanced.time_since_model_frame == pytest.approx(1 / 120, abs=1e-12)


def test_bad_dt_is_refused_and_changes_nothing(model):
    c = model.character()
    p, t = walk(0.0)
    c.advance(p, t, dt=1 / 60)
    before = c.save_state()
    for dt in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(dsnet.Error) as e:
            c.advance(p, t, dt=dt)
        assert e.value.status == "INVALID_ARGUMENT" and "dt" in str(e.value)
        assert c.save_state() == before


def test_teleport_equals_a_fresh_character(model):
    c, fresh = model.character(), model.character()
    for f in range(30):
        c.step(*walk(f / 60))
    p, t = walk(0.5)
    t = t + np.float32(100.0)
    c.teleport(p, t)
    fresh.step(p, t)
    for f in range(31, 40):
        p, t = walk(f / 60)
        t = t + np.float32(100.0)
        assert np.array_equal(c.step(p, t), fresh.step(p, t))


def test_gain_weights_and_level_of_detail(model):
    one, two, still, lod = (model.character() for _ in range(4))
    two.gain = 2.0
    assert two.gain == 2.0
    w = np.ones(model.num_vertices, dtype=np.float32)
    w[:100] = 0.0
    still.set_vertex_weights(w)
    lod.decode_interval = 4
    assert lod.decode_interval == 4
    for f in range(12):
        for c in (one, two, still, lod):
            c.step(*walk(f / 60))
    assert np.array_equal(two.dynamic_offsets, one.dynamic_offsets * np.float32(2))
    assert not still.dynamic_offsets[:100].any()
    assert np.array_equal(still.dynamic_offsets[100:], one.dynamic_offsets[100:])
    assert np.array_equal(lod.latent, one.latent)
    with pytest.raises(dsnet.Error, match="gain"):
        one.gain = float("nan")
    with pytest.raises(dsnet.Error, match="interval"):
        one.decode_interval = 0
    with pytest.raises(dsnet.Error, match="value 3"):
        bad = w.copy()
        bad[3] = 2.0
        one.set_vertex_weights(bad)
    one.set_dynamics_enabled(False)
    for f in range(12, 24):
        one.step(*walk(f / 60))
    assert not one.dynamic_offsets.any()


def test_model_playback_params(model):
    ramped = dsnet.Model(dynamics="demo", isa="scalar", startup_ramp_seconds=1.0, teleport_distance=0.0)
    a, b = model.character(), ramped.character()
    for f in range(6):
        a.step(*walk(f / 60))
        b.step(*walk(f / 60))
    assert 0 < np.abs(b.dynamic_offsets).max() < 0.2 * np.abs(a.dynamic_offsets).max()
    with pytest.raises(dsnet.Error, match="max_steps_per_advance"):
        dsnet.Model(dynamics="demo", max_steps_per_advance=1001)
    with pytest.raises(dsnet.Error, match="vertex_weights"):
        dsnet.Model(dynamics="demo", vertex_weights=np.ones(10, dtype=np.float32))


def test_advance_batch_agrees_with_single_advances(model):
    chars = [model.character() for _ in range(5)]
    singles = [model.character() for _ in range(5)]
    for call in range(12):
        poses, transls = zip(*(walk(call / 90 + i * 0.1) for i in range(5)))
        out = model.advance_batch(chars, np.stack(poses), np.stack(transls), dt=1 / 90)
        for i, c in enumerate(singles):
            v = c.advance(poses[i], transls[i], dt=1 / 90)
            np.testing.assert_allclose(out[i], v, atol=1e-6)  # batched sums: f32 rounding


def test_interpolate_pose_is_a_slerp():
    a = np.array([0.3, -0.2, 0.1, 0.0, 0.0, 0.0], dtype=np.float32)
    b = np.array([1.2, 0.4, -0.7, 0.0, 2.5, 0.0], dtype=np.float32)
    assert np.array_equal(dsnet.interpolate_pose(a, b, 0.0), a)
    assert np.array_equal(dsnet.interpolate_pose(a, b, 1.0), b)
    mid = dsnet.interpolate_pose(a, b, 0.5)
    # The second joint rotates about y only: halfway is half the angle.
    np.testing.assert_allclose(mid[3:], [0.0, 1.25, 0.0], atol=1e-6)
    with pytest.raises(dsnet.Error, match="multiple of 3"):
        dsnet.interpolate_pose(a[:4], b[:4], 0.5)


def test_parallel_step_is_bit_identical_to_one_thread():
    # A hero character on two threads (parallel_step): the same bits as the one-thread model,
    # for steps and for advance calls at 144 Hz (most of them run no model frame).
    one = dsnet.Model(dynamics="demo")
    two = dsnet.Model(dynamics="demo", threads=2, parallel_step=True)
    assert two.params["parallel_step"] and two.params["threads"] == 2
    a, b = one.character(), two.character()
    for f in range(40):
        p, t = walk(f / 60)
        if f < 20:
            va, vb = a.step(p, t), b.step(p, t)
        else:
            va, vb = a.advance(p, t, dt=1 / 144), b.advance(p, t, dt=1 / 144)
        assert np.array_equal(va, vb), f
        assert np.array_equal(a.dynamic_offsets, b.dynamic_offsets), f
    assert a.save_state() == b.save_state()
    assert np.abs(b.dynamic_offsets).max() > 1e-4
