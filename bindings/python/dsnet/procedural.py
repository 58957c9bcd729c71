"""Procedural motions to try the runtime on without a motion file (none may be shipped): a walk, a
run, a jump with a landing, arm swings, and the quick start's walk with a jump.

    m = dsnet.procedural.generate("jump", seconds=3.0, fps=120, speed=1.0, seed=0)
    dsnet.motion.save_amass("jump.npz", m)      # AMASS-style, z-up
    dsnet.motion.save_smpl("jump.smpl", m)      # Meshcapade .smpl, y-up

The motions are on SMPL's 24 joints (``layout="smplh"``/``"smplx"`` give the same body motion on
those skeletons, hands at rest) in SMPL's y-up frame, facing and moving along +z. ``seed`` varies
the small per-joint sway (as in captured motion every joint moves a little, so every pose blend
shape is used); the same arguments always give the same motion.
"""

from __future__ import annotations

import numpy as np

from .motion import LAYOUTS, Motion, MotionError, to_joints

__all__ = ["KINDS", "generate"]

#: The kinds of motion :func:`generate` makes.
KINDS = ("walk", "run", "jump", "arms", "demo")

_L_HIP, _R_HIP, _SPINE1, _L_KNEE, _R_KNEE = 1, 2, 3, 4, 5
_L_ANKLE, _R_ANKLE, _HEAD, _L_SHOULDER, _R_SHOULDER, _L_ELBOW, _R_ELBOW = 7, 8, 15, 16, 17, 18, 19


def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def _gait(pose, t, cadence, amp, knee, arm, active):
    """Adds a walking/running gait (cadence: strides per second) weighted by ``active`` [F]."""
    s = active * np.sin(2 * np.pi * cadence * t)
    pose[:, _L_HIP, 0] += amp * s
    pose[:, _R_HIP, 0] -= amp * s
    pose[:, _L_KNEE, 0] += knee * (0.5 + 0.5 * s) * active
    pose[:, _R_KNEE, 0] += knee * (0.5 - 0.5 * s) * active
    pose[:, _L_SHOULDER, 0] -= arm * s
    pose[:, _R_SHOULDER, 0] += arm * s
    pose[:, _L_ELBOW, 1] -= (0.3 + arm * 0.8) * active
    pose[:, _R_ELBOW, 1] += (0.3 + arm * 0.8) * active
    pose[:, _SPINE1, 1] += 0.1 * s
    pose[:, _HEAD, 1] -= 0.05 * s
    return s


def _jump(pose, t, start, height):
    """A jump at ``start`` seconds: crouch (0.25 s), flight (0.5 s), landing (0.25 s). Returns the
    root's height offset [F] and a mask of the jump's frames."""
    flight, land, end = start + 0.25, start + 0.75, start + 1.0
    jumping = (t >= start) & (t < end)
    crouch = np.where(t < flight, np.clip((t - start) / 0.25, 0, 1),
                      np.where(t >= land, 1 - (t - land) / 0.25, 0.0)) * jumping
    bend = 0.9 * crouch
    for hip in (_L_HIP, _R_HIP):
        pose[:, hip, 0] -= bend
    for k in (_L_KNEE, _R_KNEE):
        pose[:, k, 0] += 2 * bend
    for a in (_L_ANKLE, _R_ANKLE):
        pose[:, a, 0] -= bend
    air = (t >= flight) & (t < land)
    u = np.clip((t - flight) / 0.5, 0, 1)
    up = np.where(air, 4 * height * u * (1 - u), 0.0)
    lift = np.where(air, 1.2 * (1 - np.abs(2 * u - 1)), 0.0)
    pose[:, _L_SHOULDER, 2] -= lift
    pose[:, _R_SHOULDER, 2] += lift
    return up - 0.25 * bend, jumping


def generate(kind: str = "walk", seconds: float = 4.0, fps: float = 60.0, speed: float = 1.0,
             seed: int = 0, layout: str = "smpl") -> Motion:
    """A procedural motion of ``kind`` (one of :data:`KINDS`) lasting ``seconds`` at ``fps``.

    - ``walk``: 1.2 m/s times ``speed``, one stride a second times ``speed``;
    - ``run``: 3 m/s times ``speed``, longer strides, more knee and arm;
    - ``jump``: standing, then a 0.35 m jump (crouch, flight, landing) every 2 s from t = 0.5 s;
    - ``arms``: standing, both arms swinging up and down and across (shoulders, elbows);
    - ``demo``: the quick start's motion, a walk with a jump at 2 s.
    """
    if kind not in KINDS:
        raise MotionError(f"kind {kind!r}: expected one of {KINDS}")
    if not (np.isfinite(seconds) and seconds > 0 and np.isfinite(fps) and fps > 0):
        raise MotionError(f"seconds {seconds} and fps {fps} must be finite and > 0")
    if not (np.isfinite(speed) and speed > 0):
        raise MotionError(f"speed {speed} must be finite and > 0")
    if layout not in LAYOUTS:
        raise MotionError(f"layout {layout!r}: expected one of {sorted(LAYOUTS)}")
    n = max(1, int(round(seconds * fps)))
    t = np.arange(n, dtype=np.float64) / fps
    rng = np.random.default_rng(seed)
    phase = 0.9 * np.arange(72) + rng.uniform(0, 2 * np.pi, 72) * (seed != 0)
    sway = 0.05 * np.sin(3.0 * t[:, None] + phase[None, :])
    pose = sway.reshape(n, 24, 3).copy()
    trans = np.zeros((n, 3))
    ones = np.ones(n)
    if kind == "walk":
        _gait(pose, t, speed, 0.5, 0.6, 0.4, ones)
        trans[:, 2] = 1.2 * speed * t
    elif kind == "run":
        s = _gait(pose, t, 1.4 * speed, 0.8, 1.2, 0.6, ones)
        pose[:, _SPINE1, 0] += 0.25  # lean forward
        trans[:, 1] = 0.04 * np.abs(np.sin(2 * np.pi * 1.4 * speed * t)) - 0.03  # bounce per step
        trans[:, 2] = 3.0 * speed * t
        del s
    elif kind == "jump":
        height = np.zeros(n)
        for start in np.arange(0.5, seconds, 2.0 / speed):
            h, _ = _jump(pose, t, start, 0.35)
            height += h
        trans[:, 1] = height
    elif kind == "arms":
        w = 2 * np.pi * 0.8 * speed * t
        pose[:, _L_SHOULDER, 2] -= 0.7 + 0.6 * np.sin(w)
        pose[:, _R_SHOULDER, 2] += 0.7 + 0.6 * np.sin(w)
        pose[:, _L_SHOULDER, 1] -= 0.5 * np.sin(0.5 * w)
        pose[:, _R_SHOULDER, 1] += 0.5 * np.sin(0.5 * w)
        pose[:, _L_ELBOW, 1] -= 0.6 * (1 + np.sin(w + 1.0))
        pose[:, _R_ELBOW, 1] += 0.6 * (1 + np.sin(w + 1.0))
    else:  # demo: the quick start's walk with a jump at 2 s
        h, jumping = _jump(pose, t, 2.0, 0.35)
        _gait(pose, t, 1.0, 0.5, 0.6, 0.4, (~jumping).astype(np.float64))
        trans[:, 1] = h
        trans[:, 2] = 1.2 * np.minimum(t, 2.0) + 0.8 * (np.clip(t, 2.0, 3.0) - 2.0) + 1.2 * np.maximum(t - 3.0, 0)
    m = Motion(poses=pose, trans=trans, fps=float(fps), betas=np.zeros(10, np.float32), gender="neutral",
               layout="smpl", up="y", source=f"procedural {kind}")
    return to_joints(m, LAYOUTS[layout]) if layout != "smpl" else m
