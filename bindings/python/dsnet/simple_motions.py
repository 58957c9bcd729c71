"""Small pose-sequence builders for the soft-tissue simulation and its training data: a jump with
a landing, hops, walks and runs, arm swings and turns, as ``(poses [F, 72], transl [F, 3])`` at a
given frame rate, in the SMPL conventions of the README (y up, facing +z, the body's left +x,
axis-angle per joint relative to its parent).

These are deliberately simple stand-ins until the procedural motion generator
(``dsnet.procedural``) is available; everything here produces the same ``(poses, transl, fps)``
triple the simulator (:mod:`dsnet.simulate`) takes, so the generator plugs in unchanged.

Joint rotation signs on the demo body (checked in tests/test_simulate.py): a negative x rotation
of a hip swings the thigh forward (flexion), a positive x rotation of a knee bends the shin back,
a negative x rotation of an ankle lifts the toes, a positive x rotation of a spine joint leans
forward, a positive z rotation of the left shoulder (negative for the right) raises the arm
sideways and a negative x rotation swings it forward.
"""

from __future__ import annotations

from typing import Optional, Tuple

import numpy as np

#: Gravity (m/s²) of the jumps' flight phase.
GRAVITY = 9.81
#: Thigh and shin lengths of the demo body (metres, hip-knee and knee-ankle, rest pose).
THIGH, SHIN = 0.38, 0.40

PELVIS, L_HIP, R_HIP, SPINE1, L_KNEE, R_KNEE, SPINE2, L_ANKLE, R_ANKLE, SPINE3 = range(10)
NECK, L_COLLAR, R_COLLAR, HEAD, L_SHOULDER, R_SHOULDER, L_ELBOW, R_ELBOW = 12, 13, 14, 15, 16, 17, 18, 19

Motion = Tuple[np.ndarray, np.ndarray]


def _hermite(t, t0, t1, y0, y1, v0, v1):
    """Cubic Hermite from (t0, y0, slope v0) to (t1, y1, slope v1), evaluated at t in [t0, t1]."""
    d = t1 - t0
    s = (t - t0) / d
    h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s
    h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
    return h00 * y0 + h10 * d * v0 + h01 * y1 + h11 * d * v1


def _crouch(poses: np.ndarray, frame: int, alpha: float, lean: float = 0.5) -> None:
    """Bends both legs with the feet flat (hip -alpha, knee +2 alpha, ankle -alpha about x) and
    leans the spine forward by ``lean * alpha`` to keep the balance."""
    p = poses[frame]
    for hip, knee, ankle in ((L_HIP, L_KNEE, L_ANKLE), (R_HIP, R_KNEE, R_ANKLE)):
        p[3 * hip] += -alpha
        p[3 * knee] += 2 * alpha
        p[3 * ankle] += -alpha
    p[3 * SPINE1] += lean * alpha * 0.5
    p[3 * SPINE2] += lean * alpha * 0.5


def _leg_alpha(drop: float) -> float:
    """The crouch angle that lowers the hips by ``drop`` metres with the feet on the ground."""
    c = 1.0 - max(drop, 0.0) / (THIGH + SHIN)
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


def jump(
    fps: float = 60.0,
    height: float = 0.2,
    crouch: float = 0.12,
    absorb_time: float = 0.15,
    settle: float = 1.5,
    arms: float = 0.5,
    lead_in: float = 0.3,
) -> Motion:
    """A vertical jump: stand ``lead_in`` s, crouch by ``crouch`` m (0.35 s), push off (0.15 s) to
    a flight of apex ``height`` m, land with the hips still moving down at the take-off speed
    and stop them within ``absorb_time`` s (the landing the simulation's checks are about), rise
    (0.5 s) and stand ``settle`` s. The leg angles follow smooth curves of time (the legs pre-flex
    in flight), the feet stay near the ground while it is touched. The arms swing up by ``arms``
    rad at the push and back down on landing. Returns ``(poses [F, 72], transl [F, 3])``;
    :func:`landing_frame` gives the touch-down frame."""
    v0 = float(np.sqrt(2 * GRAVITY * height))
    flight = 2 * v0 / GRAVITY
    drop = max(v0 * absorb_time / 2, 0.02)
    t_crouch, t_push, t_rise = 0.35, 0.15, 0.5
    times = np.cumsum([lead_in, t_crouch, t_push, flight, absorb_time, t_rise, settle])
    n = int(round(times[-1] * fps)) + 1
    t = np.arange(n) / fps
    # h: the hips' height change; a: the legs' crouch angle (a smooth curve of time: the legs
    # pre-flex in flight, so the knees bend at a finite rate at touch-down); arm: the arm raise.
    a_crouch, a_absorb, a_flight = _leg_alpha(crouch), _leg_alpha(drop), 0.15
    h = np.zeros(n)
    a = np.zeros(n)
    arm = np.zeros(n)
    for i, ti in enumerate(t):
        if ti < times[0]:
            pass
        elif ti < times[1]:
            h[i] = _hermite(ti, times[0], times[1], 0.0, -crouch, 0.0, 0.0)
            a[i] = _hermite(ti, times[0], times[1], 0.0, a_crouch, 0.0, 0.0)
            arm[i] = _hermite(ti, times[0], times[1], 0.0, -0.3 * arms, 0.0, 0.0)
        elif ti < times[2]:
            h[i] = _hermite(ti, times[1], times[2], -crouch, 0.0, 0.0, v0)
            a[i] = _hermite(ti, times[1], times[2], a_crouch, 0.0, 0.0, 0.0)
            arm[i] = _hermite(ti, times[1], times[2], -0.3 * arms, arms, 0.0, 0.0)
        elif ti < times[3]:
            tau = ti - times[2]
            h[i] = v0 * tau - 0.5 * GRAVITY * tau**2
            a[i] = a_flight * (0.5 - 0.5 * np.cos(np.pi * tau / flight))
            arm[i] = arms
        elif ti < times[4]:
            h[i] = _hermite(ti, times[3], times[4], 0.0, -drop, -v0, 0.0)
            a[i] = _hermite(ti, times[3], times[4], a_flight, a_absorb, 0.0, 0.0)
            arm[i] = _hermite(ti, times[3], times[4], arms, 0.0, 0.0, 0.0)
        elif ti < times[5]:
            h[i] = _hermite(ti, times[4], times[5], -drop, 0.0, 0.0, 0.0)
            a[i] = _hermite(ti, times[4], times[5], a_absorb, 0.0, 0.0, 0.0)
    poses = np.zeros((n, 72))
    transl = np.zeros((n, 3))
    transl[:, 1] = h
    for i in range(n):
        _crouch(poses, i, a[i])
        poses[i, 3 * L_SHOULDER] = -arm[i]
        poses[i, 3 * R_SHOULDER] = -arm[i]
    return poses, transl


def landing_frame(transl: np.ndarray) -> int:
    """The touch-down frame of a :func:`jump`: the first frame after the highest one whose hip
    height is back at or below zero."""
    y = np.asarray(transl)[:, 1]
    apex = int(np.argmax(y))
    return apex + int(np.argmax(y[apex:] <= 0.0))


def hops(fps: float = 60.0, count: int = 3, height: float = 0.08, settle: float = 1.0) -> Motion:
    """``count`` small jumps in a row (each a :func:`jump` of ``height`` without the long
    settle), then ``settle`` s standing."""
    parts = [jump(fps, height=height, crouch=0.06, settle=0.05, arms=0.2, lead_in=0.05) for _ in range(count)]
    poses = np.concatenate([p for p, _ in parts])
    transl = np.concatenate([t for _, t in parts])
    return _then_stand(poses, transl, fps, settle)


def _then_stand(poses: np.ndarray, transl: np.ndarray, fps: float, seconds: float) -> Motion:
    """The motion followed by ``seconds`` of standing at its last root position, the last pose
    blended back to the rest pose over the first 0.3 s."""
    n = int(round(seconds * fps))
    if n <= 0:
        return poses, transl
    k = np.minimum(np.arange(1, n + 1) / max(0.3 * fps, 1.0), 1.0)
    w = 0.5 - 0.5 * np.cos(np.pi * k)
    tail_p = poses[-1][None, :] * (1 - w)[:, None]
    tail_t = np.repeat(transl[-1:], n, axis=0)
    tail_t[:, 1] = transl[-1, 1] * (1 - w)
    return np.concatenate([poses, tail_p]), np.concatenate([transl, tail_t])


def _yaw(angle: np.ndarray) -> np.ndarray:
    """Unit z-forward directions rotated by ``angle`` about y: [F, 3]."""
    return np.stack([np.sin(angle), np.zeros_like(angle), np.cos(angle)], axis=1)


def locomotion(
    fps: float = 60.0,
    seconds: float = 3.0,
    speed: float = 1.2,
    cadence: Optional[float] = None,
    run: bool = False,
    turn_rate: float = 0.0,
    arm_swing: float = 0.4,
    settle: float = 1.0,
) -> Motion:
    """A walk (or with ``run`` a run: longer strides, deeper knees, a flight bounce) at ``speed``
    m/s for ``seconds`` s, ``cadence`` strides per second (default from the speed), turning at
    ``turn_rate`` rad/s about y, arms swinging ``arm_swing`` rad against the legs, then
    ``settle`` s standing. Starts and stops over 0.4 s ramps."""
    if cadence is None:
        cadence = (1.4 if run else 0.9) * max(speed, 0.3) ** 0.5
    n = int(round(seconds * fps))
    t = np.arange(n) / fps
    ramp = np.clip(np.minimum(t, seconds - t) / 0.4, 0.0, 1.0)
    ramp = 0.5 - 0.5 * np.cos(np.pi * ramp)
    phase = 2 * np.pi * cadence * t
    hip_amp = (0.55 if run else 0.35) * ramp
    knee_amp = (1.1 if run else 0.6) * ramp
    poses = np.zeros((n, 72))
    for sign, hip, knee, ankle, shoulder, elbow in (
        (1.0, L_HIP, L_KNEE, L_ANKLE, L_SHOULDER, L_ELBOW),
        (-1.0, R_HIP, R_KNEE, R_ANKLE, R_SHOULDER, R_ELBOW),
    ):
        ph = phase + (0.0 if sign > 0 else np.pi)
        poses[:, 3 * hip] = -hip_amp * np.sin(ph)
        poses[:, 3 * knee] = knee_amp * np.maximum(0.0, np.sin(ph + 0.6)) ** 2 + 0.05 * ramp
        poses[:, 3 * ankle] = 0.2 * ramp * np.sin(ph - 0.5)
        poses[:, 3 * shoulder] = arm_swing * ramp * np.sin(ph)  # opposite to the same-side leg
        poses[:, 3 * shoulder + 2] = sign * 0.1 * ramp
        poses[:, 3 * elbow + 1] = -sign * (0.3 if run else 0.1) * ramp * (1 + 0.5 * np.sin(ph))
    poses[:, 3 * SPINE1] = (0.15 if run else 0.05) * ramp
    poses[:, 3 * SPINE2 + 1] = 0.08 * ramp * np.sin(phase)
    yaw = np.cumsum(np.full(n, turn_rate / fps) * ramp)
    poses[:, 1] = yaw  # root yaw about y
    forward = _yaw(yaw) * (speed * ramp)[:, None]
    transl = np.cumsum(forward, axis=0) / fps
    bounce = (0.05 if run else 0.02) * ramp
    transl[:, 1] = -bounce * 0.5 + bounce * 0.5 * np.cos(2 * phase)
    transl[:, 0] += 0.02 * ramp * np.sin(phase)
    return _then_stand(poses, transl, fps, settle)


def arm_swings(fps: float = 60.0, seconds: float = 3.0, frequency: float = 1.0, amplitude: float = 0.9, settle: float = 1.0) -> Motion:
    """Both arms swinging forward and back in opposition at ``frequency`` Hz and ``amplitude``
    rad, with a raise sideways and a torso twist, standing in place; then ``settle`` s still."""
    n = int(round(seconds * fps))
    t = np.arange(n) / fps
    ramp = np.clip(np.minimum(t, seconds - t) / 0.3, 0.0, 1.0)
    ph = 2 * np.pi * frequency * t
    poses = np.zeros((n, 72))
    poses[:, 3 * L_SHOULDER] = amplitude * ramp * np.sin(ph)
    poses[:, 3 * R_SHOULDER] = -amplitude * ramp * np.sin(ph)
    poses[:, 3 * L_SHOULDER + 2] = 0.5 * amplitude * ramp * (1 - np.cos(ph)) / 2
    poses[:, 3 * R_SHOULDER + 2] = -0.5 * amplitude * ramp * (1 - np.cos(ph)) / 2
    poses[:, 3 * SPINE2 + 1] = 0.15 * ramp * np.sin(ph)
    poses[:, 3 * SPINE3 + 1] = 0.1 * ramp * np.sin(ph)
    transl = np.zeros((n, 3))
    return _then_stand(poses, transl, fps, settle)


def random_motion(rng: np.random.Generator, fps: float = 60.0) -> Tuple[str, Motion]:
    """One motion of a random kind (jump, hops, walk, run, turn, arm swings) with random
    parameters: the training set's generator. Returns ``(kind, (poses, transl))``."""
    kind = str(rng.choice(["jump", "hops", "walk", "run", "turn", "arms"]))
    if kind == "jump":
        return kind, jump(fps, height=rng.uniform(0.05, 0.35), crouch=rng.uniform(0.06, 0.18), absorb_time=rng.uniform(0.1, 0.25), settle=1.0, arms=rng.uniform(0.0, 1.2))
    if kind == "hops":
        return kind, hops(fps, count=int(rng.integers(2, 5)), height=rng.uniform(0.03, 0.12))
    if kind == "walk":
        return kind, locomotion(fps, seconds=rng.uniform(2.0, 4.0), speed=rng.uniform(0.6, 1.8), arm_swing=rng.uniform(0.2, 0.6))
    if kind == "run":
        return kind, locomotion(fps, seconds=rng.uniform(2.0, 3.5), speed=rng.uniform(2.0, 4.0), run=True, arm_swing=rng.uniform(0.4, 0.9))
    if kind == "turn":
        return kind, locomotion(fps, seconds=rng.uniform(2.0, 4.0), speed=rng.uniform(0.5, 2.5), run=bool(rng.integers(0, 2)), turn_rate=rng.uniform(-1.5, 1.5))
    return kind, arm_swings(fps, seconds=rng.uniform(2.0, 3.5), frequency=rng.uniform(0.5, 2.0), amplitude=rng.uniform(0.4, 1.2))
