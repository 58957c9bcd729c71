"""Misusing the ctypes binding gives clear exceptions, never a crash or a changed object: wrong
dtypes and shapes, non-contiguous and Fortran-ordered arrays (same results as contiguous
copies), use after close, closing the model under live characters, objects kept alive only by
what was made from them, and hostile bytes given as a model or a state blob.
"""

from __future__ import annotations

import gc
import sys
from pathlib import Path

import numpy as np
import pytest

PYTHON_DIR = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(PYTHON_DIR))

import dsnet  # noqa: E402
from dsnet_testutil import skip_without_library  # noqa: E402

pytestmark = skip_without_library()


@pytest.fixture(scope="module")
def model():
    m = dsnet.Model(dynamics="demo")
    yield m
    m.close()


def pose(j: int, seed: int = 0) -> np.ndarray:
    return (np.random.default_rng(seed).standard_normal(3 * j) * 0.3).astype(np.float32)


def state(c) -> tuple:
    return (c.save_state(), c.vertices.tobytes(), c.frame_index)


def test_non_contiguous_and_fortran_arrays_give_the_contiguous_results(model):
    j = len(model.parents)
    p = pose(j, 1)
    a, b, c = model.character(), model.character(), model.character()
    a.step(p, (0.1, 0.9, 0.0))
    wide = np.zeros((3 * j, 2), dtype=np.float32)
    wide[:, 0] = p
    b.step(wide[:, 0], np.array([[0.1, 0.0], [0.9, 0.0], [0.0, 0.0]], dtype=np.float32)[:, 0])
    c.step(np.asfortranarray(p.reshape(j, 3)), (0.1, 0.9, 0.0))
    assert not wide[:, 0].flags.c_contiguous
    assert a.vertices.tobytes() == b.vertices.tobytes() == c.vertices.tobytes()
    d = model.character()
    d.step(p[::-1][::-1].astype(np.float64), [0.1, 0.9, 0.0])  # float64 and a view: cast
    assert d.vertices.tobytes() == a.vertices.tobytes()


@pytest.mark.parametrize(
    "bad_pose,needle",
    [
        (lambda j: np.zeros(3 * j - 1, np.float32), "pose"),
        (lambda j: np.zeros(3 * j + 3, np.float32), "pose"),
        (lambda j: np.zeros((j, 4), np.float32), "pose"),
        (lambda j: np.zeros(0, np.float32), "pose"),
        (lambda j: np.full(3 * j, np.nan, np.float32), "pose"),
        (lambda j: np.full(3 * j, 2e4, np.float32), "pose"),
        (lambda j: np.zeros(3 * j, np.complex64), "pose"),
        (lambda j: np.array(["x"] * (3 * j)), "pose"),
        (lambda j: None, "pose"),
    ],
)
def test_bad_poses_raise_and_change_nothing(model, bad_pose, needle):
    j = len(model.parents)
    c = model.character()
    c.step(pose(j, 2))
    before = state(c)
    with pytest.raises((dsnet.Error, TypeError, ValueError)) as e:
        c.step(bad_pose(j))
    assert needle in str(e.value), str(e.value)
    with pytest.raises((dsnet.Error, TypeError, ValueError)):
        c.advance(bad_pose(j), dt=1 / 60)
    assert state(c) == before


@pytest.mark.parametrize("transl", [(0.0, 0.0), (0.0, 0.0, 0.0, 0.0), (np.nan, 0.0, 0.0), (2e6, 0, 0)])
def test_bad_translations_raise(model, transl):
    c = model.character()
    before = state(c)
    with pytest.raises((dsnet.Error, TypeError, ValueError)) as e:
        c.step(pose(len(model.parents)), transl)
    assert "transl" in str(e.value), str(e.value)
    assert state(c) == before


@pytest.mark.parametrize("dt", [0.0, -1.0, float("nan"), float("inf")])
def test_bad_time_steps_raise(model, dt):
    c = model.character()
    c.advance(pose(len(model.parents)), dt=1 / 60)
    before = state(c)
    with pytest.raises(dsnet.Error) as e:
        c.advance(pose(len(model.parents), 3), dt=dt)
    assert "dt" in str(e.value), str(e.value)
    assert state(c) == before


def test_use_after_close_raises(model):
    c = model.character()
    c.close()
    c.close()  # twice is fine
    for call in (lambda: c.step(pose(len(model.parents))), lambda: c.vertices, lambda: c.save_state(), lambda: c.copy()):
        with pytest.raises(dsnet.Error) as e:
            call()
        assert "closed" in str(e.value)


def test_characters_outlive_their_closed_or_dropped_model():
    m = dsnet.Model(dynamics="demo")
    j = len(m.parents)
    c = m.character()
    m.close()  # characters hold their own reference (C API)
    c.step(pose(j))
    assert np.isfinite(c.vertices).all()
    # A character made from a temporary model keeps it alive.
    t = dsnet.Model(dynamics="demo").character()
    gc.collect()
    t.step(pose(j, 4))
    copy = t.copy()
    del t
    gc.collect()
    copy.step(pose(j, 5))
    assert np.isfinite(copy.vertices).all()


def test_returned_arrays_are_copies(model):
    c = model.character()
    c.step(pose(len(model.parents)))
    v = c.vertices
    v[:] = 0
    assert c.vertices.any(), "a returned array aliases the character's state"


@pytest.mark.parametrize(
    "blob",
    [b"", b"DSNS", b"\x00" * 64, b"DSNS" + b"\xff" * 200],
    ids=["empty", "magic", "zeros", "garbage"],
)
def test_hostile_state_blobs_raise_and_change_nothing(model, blob):
    c = model.character()
    c.step(pose(len(model.parents)))
    before = state(c)
    with pytest.raises(dsnet.Error) as e:
        c.restore_state(blob)
    assert "state" in str(e.value) or "blob" in str(e.value), str(e.value)
    assert state(c) == before
    good = bytearray(c.save_state())
    good[len(good) // 2] ^= 0x10
    with pytest.raises(dsnet.Error) as e:
        c.restore_state(bytes(good))
    assert "checksum" in str(e.value), str(e.value)
    assert state(c) == before
