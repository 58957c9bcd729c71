"""The extension's side that talks to libdsnet, without bpy (so it can be read and tested alone).

Everything here works in Blender's world: z up, metres, -y forward (the front view looks at the
character's face). Motions are turned into that world by :func:`dsnet.bake.prepare` with
``up="z"``; the rest mesh is the shaped template rotated the same way (+90 deg about x, about the
world origin, as :func:`dsnet.motion.to_up` rotates the posed body).

- :func:`load_model` loads (and keeps) a body with its dynamics;
- :func:`load_motion` reads an AMASS ``.npz`` / ``.smpl`` file or makes a procedural motion;
- :class:`BakeJob` bakes a prepared motion chunk by chunk into a PC2 file (the operator's modal
  loop calls :meth:`BakeJob.step` once per timer tick, so Blender's UI shows the progress);
- :class:`LiveDriver` steps a character frame by frame for the frame-change handler.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Dict, Optional, Tuple

import numpy as np

import dsnet
from dsnet import bake as _bake
from dsnet import cache as _cache
from dsnet import motion as _motion
from dsnet import procedural as _procedural

__all__ = ["load_model", "load_motion", "prepare", "rest_mesh", "BakeJob", "LiveDriver", "Z_UP"]

#: y-up (SMPL) to z-up (Blender): +90 deg about x, written out exactly.
Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]], np.float32)

_MODELS: Dict[Tuple[str, str], dsnet.Model] = {}


def load_model(body: str = "", dynamics: str = "demo") -> dsnet.Model:
    """The model of ``body`` (a ``*.body.safetensors`` path, ``""`` for the embedded demo body) and
    ``dynamics`` (``"demo"``, ``"none"`` or a ``*.dsnet.safetensors`` path); loaded once and kept
    (models are immutable) until :func:`forget_models`."""
    key = (os.path.abspath(body) if body else "", dynamics if dynamics in ("demo", "none") else os.path.abspath(dynamics))
    model = _MODELS.get(key)
    if model is None:
        if body and not Path(body).is_file():
            raise FileNotFoundError(f"body file {body!r} does not exist")
        if dynamics not in ("demo", "none") and not Path(dynamics).is_file():
            raise FileNotFoundError(f"dynamics file {dynamics!r} does not exist")
        if dynamics == "demo" and body:
            raise ValueError("the demo dynamics fit the demo body only: clear the body file or choose a dynamics file")
        model = dsnet.Model(body=body or None, dynamics=None if dynamics == "none" else dynamics,
                            threads=min(4, os.cpu_count() or 1))
        _MODELS[key] = model
    return model


def forget_models() -> None:
    """Closes every kept model (the extension's unregister calls it)."""
    for m in _MODELS.values():
        m.close()
    _MODELS.clear()


def load_motion(path: str = "", kind: str = "walk", seconds: float = 4.0) -> _motion.Motion:
    """The motion file ``path`` (AMASS ``.npz`` or ``.smpl``), or, when ``path`` is empty, the
    procedural motion ``kind`` of ``seconds`` (:func:`dsnet.procedural.generate`, 60 fps)."""
    if path:
        if not Path(path).is_file():
            raise FileNotFoundError(f"motion file {path!r} does not exist")
        return _motion.load(path)
    return _procedural.generate(kind, seconds=seconds, fps=60.0)


def prepare(model: dsnet.Model, motion: _motion.Motion, betas) -> _bake.Prepared:
    """``motion`` on ``model`` in Blender's z-up world at the model's frame rate, with ``betas``
    (fitted to the body's count)."""
    return _bake.prepare(model, motion, betas=np.asarray(betas, np.float32), up="z")


def rest_mesh(model: dsnet.Model, betas) -> Tuple[np.ndarray, np.ndarray]:
    """``(vertices [V, 3] float32, faces [F, 3] int32)``: the shaped template of ``betas`` in the
    z-up world (what the object's mesh holds before a cache or the live driver moves it)."""
    b = _motion.fit_betas(np.asarray(betas, np.float32), model.num_betas, "betas")
    ch = model.character(b)
    try:
        ch.step(np.zeros(3 * model.num_joints, np.float32), np.zeros(3, np.float32))
        v = ch.shaped_template @ Z_UP.T
    finally:
        ch.close()
    return np.ascontiguousarray(v, np.float32), np.ascontiguousarray(model.faces, np.int32)


class BakeJob:
    """Bakes ``prepared`` (with dynamic offsets times ``gain``) into the PC2 file ``path``, ``chunk``
    frames per :meth:`step`, through the library's bake (:meth:`dsnet.Model.baker`; a library
    without it is stepped frame by frame, as ``python -m dsnet bake`` does)."""

    def __init__(self, model: dsnet.Model, prepared: _bake.Prepared, path, gain: float = 1.0, chunk: int = 32):
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise OSError(f"cannot write the cache {self.path}: {e.strerror}: {e.filename}") from None
        self.total = int(prepared.poses.shape[0])
        self.done = 0
        self.chunk = int(chunk)
        self._poses, self._trans = prepared.poses, prepared.trans
        self._baker, self.engine = _bake._engine(model, prepared.betas, gain, self.chunk, "auto")
        self._writer = _cache.PC2Writer(self.path, model.num_vertices)

    @property
    def finished(self) -> bool:
        return self.done >= self.total

    @property
    def fraction(self) -> float:
        return self.done / self.total if self.total else 1.0

    def step(self) -> int:
        """Bakes and writes the next chunk; returns the frames done so far."""
        if not self.finished:
            k = min(self.chunk, self.total - self.done)
            v, _, _ = self._baker.run(self._poses[self.done:self.done + k], self._trans[self.done:self.done + k])
            self._writer.write_many(v)
            self._writer.flush()
            self.done += k
        return self.done

    def close(self) -> None:
        """Closes the cache (a valid PC2 of the frames done) and frees the bake."""
        self._writer.close()
        self._baker.close()

    def cancel(self) -> None:
        """Closes and deletes the partial cache."""
        self.close()
        self.path.unlink(missing_ok=True)


class LiveDriver:
    """A character stepped by the timeline: :meth:`frame` with index ``i`` right after ``i - 1``
    steps the character once (its soft tissue carries on from the previous frame); any other
    index (a jump back, a skip ahead, scrubbing) resets the character and starts it afresh at
    ``i``, as if the motion began there. Outside the motion it returns ``None``."""

    def __init__(self, model: dsnet.Model, prepared: _bake.Prepared, gain: float = 1.0):
        self.model, self.prepared, self.gain = model, prepared, np.float32(gain)
        self.character = model.character(prepared.betas)
        self.last: Optional[int] = None
        self.resets = 0

    @property
    def num_frames(self) -> int:
        return int(self.prepared.poses.shape[0])

    def frame(self, i: int) -> Optional[np.ndarray]:
        """The vertices ``[V, 3]`` at motion frame ``i`` (``None`` outside ``0..num_frames-1``)."""
        if not 0 <= i < self.num_frames:
            self.last = None
            return None
        if self.last is not None and i == self.last:
            return self.character.vertices
        if self.last is None or i != self.last + 1:
            self.character.reset()
            self.resets += 1
        p, t = self.prepared.poses[i], self.prepared.trans[i]
        v = self.character.step(p, t)
        if self.gain != 1:
            v = self.character.pose_with_offsets(p, t, self.character.dynamic_offsets * self.gain)
        self.last = i
        return v

    def close(self) -> None:
        self.character.close()


def matrix_to_axis_angle(R: np.ndarray) -> np.ndarray:
    """Axis-angle vectors ``[..., 3]`` of rotation matrices ``[..., 3, 3]`` (through the unit
    quaternion, Shepperd's branch choice: accurate near 0 and 180 degrees)."""
    R = np.asarray(R, np.float64)
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    cand = np.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1)
    k = np.argmax(cand, -1)
    q = np.empty(R.shape[:-2] + (4,))
    for b in range(4):
        sel = k == b
        if not sel.any():
            continue
        r = R[sel]
        s = 2.0 * np.sqrt(np.maximum(cand[sel, b], 1e-300))
        if b == 0:
            q[sel] = np.stack([s / 4, (r[:, 2, 1] - r[:, 1, 2]) / s, (r[:, 0, 2] - r[:, 2, 0]) / s, (r[:, 1, 0] - r[:, 0, 1]) / s], -1)
        elif b == 1:
            q[sel] = np.stack([(r[:, 2, 1] - r[:, 1, 2]) / s, s / 4, (r[:, 0, 1] + r[:, 1, 0]) / s, (r[:, 0, 2] + r[:, 2, 0]) / s], -1)
        elif b == 2:
            q[sel] = np.stack([(r[:, 0, 2] - r[:, 2, 0]) / s, (r[:, 0, 1] + r[:, 1, 0]) / s, s / 4, (r[:, 1, 2] + r[:, 2, 1]) / s], -1)
        else:
            q[sel] = np.stack([(r[:, 1, 0] - r[:, 0, 1]) / s, (r[:, 0, 2] + r[:, 2, 0]) / s, (r[:, 1, 2] + r[:, 2, 1]) / s, s / 4], -1)
    q *= np.where(q[..., :1] < 0, -1.0, 1.0)  # w >= 0: angle in [0, pi]
    v = q[..., 1:]
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(n, q[..., :1])
    return np.where(n > 1e-12, v / np.maximum(n, 1e-300) * angle, 2.0 * v)


class RigDriver:
    """Soft tissue for an existing SMPL-topology mesh skinned by an armature whose bones carry the
    model's joint names: :meth:`frame` turns the bones' rest and posed orientations into the SMPL
    pose, steps a character (the same reset rule as :class:`LiveDriver`) and returns the dynamic
    offsets times ``gain`` in the mesh's space, for a shape key that the armature then skins.

    ``to_mesh`` is the rotation from SMPL's y-up frame to the armature's (and mesh's) space:
    :data:`Z_UP` for a z-up rig, the identity for a y-up one."""

    def __init__(self, model: dsnet.Model, betas, gain: float = 1.0, to_mesh=Z_UP):
        self.model, self.gain = model, np.float32(gain)
        self.betas = _motion.fit_betas(np.asarray(betas, np.float32), model.num_betas, "betas")
        self.character = model.character(self.betas)
        self.character.step(np.zeros(3 * model.num_joints, np.float32), np.zeros(3, np.float32))
        self.pelvis = self.character.rest_joints[0].astype(np.float64)
        self.character.reset()
        self.parents = model.parents
        self.C = np.asarray(to_mesh, np.float64)
        self.last: Optional[int] = None
        self.pose = np.zeros(3 * model.num_joints, np.float32)
        self.trans = np.zeros(3, np.float32)

    def smpl_pose(self, rest, posed, pelvis_head):
        """``(pose [3 J], trans [3])`` in SMPL's frame from each joint's bone orientation at rest
        and posed, ``[J, 3, 3]`` in armature space, and the posed pelvis bone head (armature space):
        the global rotation of joint j is ``posed_j rest_j^T``, its local one the parent's
        inverse times it, both carried into SMPL's frame by ``to_mesh``."""
        G = np.asarray(posed, np.float64) @ np.transpose(np.asarray(rest, np.float64), (0, 2, 1))
        G = self.C.T @ G @ self.C
        local = G.copy()
        for j, p in enumerate(self.parents):
            if p >= 0:
                local[j] = G[p].T @ G[j]
        trans = self.C.T @ np.asarray(pelvis_head, np.float64) - self.pelvis
        return matrix_to_axis_angle(local).astype(np.float32).ravel(), trans.astype(np.float32)

    def frame(self, i: int, rest, posed, pelvis_head) -> np.ndarray:
        """The offsets ``[V, 3]`` (mesh space, times gain) at scene frame ``i``."""
        self.pose, self.trans = self.smpl_pose(rest, posed, pelvis_head)
        if self.last is None or i != self.last + 1:
            self.character.reset()
        if self.last != i:
            self.character.step(self.pose, self.trans)
        self.last = i
        off = self.character.dynamic_offsets.astype(np.float64) * float(self.gain)
        return (off @ self.C.T).astype(np.float32)

    def close(self) -> None:
        self.character.close()
