"""The soft-tissue simulation (dsnet.simulate, docs/TRAINING.md section 1) checked on itself: a body
at rest has no dynamics and perturbed flesh comes back to rest; after a jump's landing the belly
lags, overshoots and settles as a damped oscillation with a period and decay in the documented
ranges; the stiff regions move less than 10 % of the soft ones; the rest-pose offsets, posed by
libdsnet, give back the simulated surface; numpy alone gives scipy's result.

One jump (about 200 frames) is simulated once for the module; the rest are short runs.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

PYTHON_DIR = Path(__file__).resolve().parents[1]  # bindings/python
sys.path.insert(0, str(PYTHON_DIR))

import dsnet  # noqa: E402
from dsnet import simple_motions, simulate  # noqa: E402
from dsnet_testutil import skip_without_library  # noqa: E402

pytestmark = skip_without_library()

#: Documented ranges (docs/TRAINING.md, "Plausibility checks") of the belly's landing response.
PERIOD_S = (0.15, 0.30)
OVERSHOOT = (0.1, 0.8)  # first rebound / first (downward) peak
DECAY = (0.1, 0.6)  # second downward peak / first
SETTLED = 0.05  # |belly| from 1 s after touch-down on, relative to the first peak
STIFF_OVER_SOFT = 0.10


@pytest.fixture(scope="module")
def sim():
    return simulate.SoftTissueSimulator()


@pytest.fixture(scope="module")
def jump(sim):
    poses, transl = simple_motions.jump()
    return poses, transl, sim.simulate(poses, transl, fps=60.0)


def test_standing_still_has_no_dynamics(sim):
    pose = np.zeros(72)
    pose[3 * 16 + 2] = 0.3  # an arm raised, held
    poses = np.tile(pose, (30, 1))
    transl = np.tile([0.3, 0.0, -1.0], (30, 1))
    r = sim.simulate(poses, transl)
    assert np.abs(r.offsets).max() < 1e-9


def test_perturbed_flesh_decays_to_rest(sim):
    regions = simulate.body_regions(sim.rig)
    u0 = np.zeros((sim.rig.num_vertices, 3))
    u0[regions["belly"], 2] = 0.02  # the belly pushed 2 cm forward
    poses, transl = np.zeros((91, 72)), np.zeros((91, 3))
    r = sim.simulate(poses, transl, initial_offsets=u0)
    mag = np.linalg.norm(r.world_offsets, axis=2).max(1)
    assert mag[0] == pytest.approx(0.02, rel=1e-6)
    assert mag[-1] < 0.01 * mag[0], mag[::10]  # after 1.5 s


def test_belly_overshoots_and_settles_after_landing(jump, sim):
    poses, transl, r = jump
    belly = simulate.body_regions(sim.rig)["belly"]
    land = simple_motions.landing_frame(transl)
    y = r.world_offsets[land:, belly, 1].mean(1)  # vertical, world frame
    m = simulate.landing_response(y, r.fps)
    assert m["lag"] > 0.005, "the belly lags by more than 5 mm at the landing"
    assert PERIOD_S[0] <= m["period"] <= PERIOD_S[1], m
    assert OVERSHOOT[0] <= m["overshoot"] <= OVERSHOOT[1], m
    assert DECAY[0] <= m["decay"] <= DECAY[1], m
    assert m["residual"] < SETTLED, m


def test_stiff_regions_move_less_than_a_tenth_of_soft_ones(jump, sim):
    _, _, r = jump
    regions = simulate.body_regions(sim.rig)
    peak = np.linalg.norm(r.offsets, axis=2).max(0)  # per vertex, over the jump
    soft = np.mean([peak[regions[n]].mean() for n in simulate.SOFT_REGIONS])
    for name in simulate.STIFF_REGIONS:
        assert peak[regions[name]].mean() < STIFF_OVER_SOFT * soft, (name, peak[regions[name]].mean(), soft)
    assert np.all((sim.softness >= 0) & (sim.softness <= 1))
    for name in simulate.SOFT_REGIONS:
        assert sim.softness[regions[name]].mean() > 0.5, name
    for name in simulate.STIFF_REGIONS:
        assert sim.softness[regions[name]].mean() < 0.1, name


def test_rest_offsets_posed_by_libdsnet_give_the_simulated_surface(jump):
    poses, transl, r = jump
    model = dsnet.Model(dynamics="demo")
    ch = model.character()
    land = simple_motions.landing_frame(transl)
    for i in (land - 20, land + 3, land + 10):
        verts = ch.pose_with_offsets(poses[i], transl[i], r.offsets[i])
        np.testing.assert_allclose(verts, r.vertices[i], atol=2e-6)


def test_numpy_alone_gives_the_scipy_result(jump):
    pytest.importorskip("scipy")
    poses, transl, r = jump
    plain = simulate.SoftTissueSimulator(params=simulate.SimulationParams(use_scipy=False))
    land = simple_motions.landing_frame(transl)
    r2 = plain.simulate(poses[: land + 6], transl[: land + 6])
    np.testing.assert_allclose(r2.offsets, r.offsets[: land + 6], atol=1e-8)


def test_many_motions_at_once_equal_one_at_a_time(sim):
    a = simple_motions.jump(height=0.1, settle=0.1, lead_in=0.0)
    b = simple_motions.arm_swings(seconds=0.5, settle=0.0)
    together = sim.simulate_many([a, b])
    for motion, r in zip((a, b), together):
        alone = sim.simulate(*motion)
        assert r.offsets.shape == alone.offsets.shape
        np.testing.assert_allclose(r.offsets, alone.offsets, atol=1e-8)


def test_motion_builders_rotate_the_way_they_say():
    model = dsnet.Model()
    ch = model.character()

    def joints(pose):
        ch.step(pose, [0.0, 0.0, 0.0])
        return ch.joints

    rest = joints(np.zeros(72))
    for joint, axis, angle, child, coord, sign in (
        (1, 0, -0.5, 4, 2, +1),  # left hip: negative x swings the knee forward (+z)
        (4, 0, 0.5, 7, 2, -1),  # left knee: positive x bends the shin back
        (3, 0, 0.5, 12, 2, +1),  # spine1: positive x leans forward
        (16, 2, 0.5, 18, 0, +1),  # left shoulder: positive z raises the arm sideways (+x)
        (16, 0, -0.5, 18, 2, +1),  # left shoulder: negative x swings the arm forward
        (7, 0, -0.5, 10, 1, +1),  # left ankle: negative x lifts the toes
    ):
        p = np.zeros(72)
        p[3 * joint + axis] = angle
        assert sign * (joints(p)[child, coord] - rest[child, coord]) > 0.02, (joint, axis)


def test_bad_motion_shapes_are_refused(sim):
    with pytest.raises(ValueError, match="poses"):
        sim.simulate(np.zeros((5, 71)), np.zeros((5, 3)))
    with pytest.raises(ValueError, match="transl"):
        sim.simulate(np.zeros((5, 72)), np.zeros((4, 3)))
    with pytest.raises(ValueError, match="fps"):
        sim.simulate(np.zeros((5, 72)), np.zeros((5, 3)), fps=0)
