"""GPU skinning from the binding (docs/C_API.md, "GPU skinning"): the model's skinning weights
(padded and sparse) with a character's rest shape (shaped template + rest offsets) and skinning
transforms reproduce ``Character.step``'s vertices.

The recipe is evaluated with numpy in float32, pair by pair, as a vertex shader would; the step
blends the transforms first and adds the translation last, so the two differ by f32 rounding in
another summation order, a few ulps at metre scale (ulp(1 m) = 1.2e-7 m): the bound is 1e-6 m,
while a wrong weight, joint, transform or rest shape misses by millimetres or more.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest

PYTHON_DIR = Path(__file__).resolve().parents[1]  # bindings/python
if os.environ.get("DSNET_TEST_INSTALLED") != "1":  # else: the installed package (.ci/check-wheel)
    sys.path.insert(0, str(PYTHON_DIR))

import dsnet  # noqa: E402
from dsnet_testutil import skip_without_library  # noqa: E402
from dsnet import _library  # noqa: E402

RECIPE_TOLERANCE_M = 1e-6


pytestmark = skip_without_library()


@pytest.fixture(scope="module")
def demo():
    return dsnet.Model(dynamics="demo")


def skin_padded(transforms, joints, weights, rest):
    """sum_k w_vk T[j_vk] [rest_v; 1], float32, one influence slot at a time."""
    rest_h = np.concatenate([rest, np.ones((rest.shape[0], 1), np.float32)], axis=1)
    out = np.zeros((rest.shape[0], 3), np.float32)
    for k in range(joints.shape[1]):
        moved = np.einsum("vab,vb->va", transforms[joints[:, k]], rest_h)[:, :3]
        out += weights[:, k, None] * moved
    return out


def skin_sparse(transforms, indptr, joints, weights, rest):
    """The same from the CSR form: each entry's weighted transformed point, summed per vertex."""
    rows = np.repeat(np.arange(rest.shape[0]), np.diff(indptr.astype(np.int64)))
    rest_h = np.concatenate([rest[rows], np.ones((rows.size, 1), np.float32)], axis=1)
    moved = np.einsum("nab,nb->na", transforms[joints], rest_h)[:, :3] * weights[:, None]
    out = np.zeros((rest.shape[0], 3), np.float32)
    np.add.at(out, rows, moved)
    return out


def test_the_weights_forms_agree(demo):
    v, j = demo.num_vertices, demo.num_joints
    indptr, sj, sw = demo.skinning_weights_sparse()
    assert indptr.dtype == np.uint32 and sj.dtype == np.uint32 and sw.dtype == np.float32
    assert indptr.shape == (v + 1,) and indptr[0] == 0 and indptr[-1] == sj.size == sw.size
    counts = np.diff(indptr.astype(np.int64))
    assert (counts >= 1).all() and (sj < j).all()
    assert demo.max_influences == counts.max() <= 4  # the demo body: at most 4 per vertex
    rows = np.repeat(np.arange(v), counts)
    sums = np.zeros(v)
    np.add.at(sums, rows, sw.astype(np.float64))
    assert np.abs(sums - 1).max() < 1e-5

    joints, weights = demo.skinning_weights()
    k = demo.max_influences
    assert joints.shape == weights.shape == (v, k) and joints.dtype == np.uint32 and weights.dtype == np.float32
    slot = np.arange(sj.size) - indptr[rows].astype(np.int64)
    dense_j = np.zeros((v, k), np.uint32)
    dense_w = np.zeros((v, k), np.float32)
    dense_j[rows, slot] = sj
    dense_w[rows, slot] = sw
    np.testing.assert_array_equal(joints, dense_j)  # stored order, then (0, 0) padding
    np.testing.assert_array_equal(weights, dense_w)
    assert (counts < k).any()  # padding is exercised

    wide_j, wide_w = demo.skinning_weights(k + 3)
    np.testing.assert_array_equal(wide_j[:, :k], joints)
    np.testing.assert_array_equal(wide_w[:, :k], weights)
    assert not wide_j[:, k:].any() and not wide_w[:, k:].any()


def test_fewer_influences_keep_the_largest_renormalized(demo):
    indptr, sj, sw = demo.skinning_weights_sparse()
    for k in range(1, demo.max_influences):
        joints, weights = demo.skinning_weights(k)
        assert joints.shape == (demo.num_vertices, k)
        np.testing.assert_allclose(weights.sum(axis=1, dtype=np.float64), 1.0, atol=1e-6)
        cut = 0
        for v in range(demo.num_vertices):
            a, b = int(indptr[v]), int(indptr[v + 1])
            rj, rw = sj[a:b], sw[a:b]
            # ranked by weight, descending, ties by the lower joint; kept in stored order
            kept = sorted(sorted(range(b - a), key=lambda e: (-rw[e], rj[e]))[:k])
            expected_w = rw[kept].astype(np.float64)
            if b - a > k:
                cut += 1
                expected_w = expected_w / expected_w.sum()
            n = len(kept)
            np.testing.assert_array_equal(joints[v, :n], rj[kept])
            np.testing.assert_allclose(weights[v, :n], expected_w, rtol=0, atol=1e-7)
            assert not joints[v, n:].any() and not weights[v, n:].any()
        assert cut > 0
    joints, weights = demo.skinning_weights(1)
    assert (weights == 1.0).all()


def test_recipe_reproduces_the_step(demo):
    ch = demo.character([0.8, -0.5, 0.3, 0.2])
    j = demo.num_joints
    joints, weights = demo.skinning_weights()
    indptr, sj, sw = demo.skinning_weights_sparse()
    worst_padded = worst_sparse = moved = dynamic = 0.0
    q = np.arange(3 * j, dtype=np.float32)
    for frame in range(8):
        phase = np.float32(0.7 * frame)
        pose = 0.35 * np.sin(phase + 0.9 * q) + 0.05 * (q % 3)
        transl = np.array([0.05 * frame, 0.9 + 0.02 * np.sin(phase), -0.3 + 0.04 * frame], np.float32)
        verts = ch.step(pose, transl)
        rest = ch.shaped_template + ch.rest_offsets
        transforms = ch.skinning_transforms
        assert (transforms[:, 3] == np.array([0, 0, 0, 1], np.float32)).all()
        worst_padded = max(worst_padded, float(np.abs(skin_padded(transforms, joints, weights, rest) - verts).max()))
        worst_sparse = max(worst_sparse, float(np.abs(skin_sparse(transforms, indptr, sj, sw, rest) - verts).max()))
        moved = max(moved, float(np.abs(verts - ch.shaped_template - transl).max()))
        dynamic = max(dynamic, float(np.abs(ch.dynamic_offsets).max()))
        # without the rest offsets (the pose correctives and dynamic offsets) it misses by far more
        assert np.abs(skin_padded(transforms, joints, weights, ch.shaped_template) - verts).max() > 100 * RECIPE_TOLERANCE_M
    print(f"recipe vs step: padded {worst_padded:.3g} m, sparse {worst_sparse:.3g} m")
    assert worst_padded <= RECIPE_TOLERANCE_M
    assert worst_sparse <= RECIPE_TOLERANCE_M
    assert moved > 0.1 and dynamic > 1e-4  # a real pose, and the dynamic offsets are in the recipe


def test_refusals(demo):
    with pytest.raises(dsnet.Error) as e:
        demo.skinning_weights(0)
    assert e.value.status == "INVALID_ARGUMENT" and "influences is 0" in e.value.message
    for bad in (-1, 2.5, True, "4"):
        with pytest.raises(ValueError):
            demo.skinning_weights(bad)
