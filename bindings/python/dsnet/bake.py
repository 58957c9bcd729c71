"""Baking a motion through a model into a deformation cache (what ``python -m dsnet bake`` runs).

:func:`prepare` turns a motion file into the poses the model steps (joint mapping, resampling to
the model's frame rate, up axis, frame range, betas); :func:`bake` steps them and streams the
frames into a cache writer. The stepping runs in the library's bake (``dsnet_bake_*``: features
and network in order, decoding and posing of a chunk of frames in parallel on the model's
threads; bit-identical to stepping a character) when the library has it, else frame by frame
with :meth:`dsnet.Character.step`.
"""

from __future__ import annotations

import ctypes
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional, Tuple

import numpy as np

from . import cache as _cache
from . import motion as _motion

__all__ = ["Prepared", "prepare", "bake", "Baker", "parse_frames"]


def parse_frames(text: Optional[str]) -> Tuple[int, Optional[int]]:
    """``"A:B"`` (either side may be empty; Python slice rules, non-negative) to ``(A, B)``."""
    if not text:
        return 0, None
    a, sep, b = text.partition(":")
    try:
        start = int(a) if a else 0
        stop = int(b) if b else None
    except ValueError:
        raise _motion.MotionError(f"--frames {text!r}: expected A:B with integers") from None
    if not sep or start < 0 or (stop is not None and stop <= start):
        raise _motion.MotionError(f"--frames {text!r}: expected A:B with 0 <= A < B")
    return start, stop


@dataclass
class Prepared:
    """A motion ready to step: ``poses`` [F, 3 J] and ``trans`` [F, 3] float32 at ``fps``."""

    poses: np.ndarray
    trans: np.ndarray
    fps: float
    betas: np.ndarray
    start_frame: int
    up: str
    motion: _motion.Motion


def prepare(model, motion: _motion.Motion, *, betas=None, fps: Optional[float] = None,
            frames: Tuple[int, Optional[int]] = (0, None), up: str = "y", hands: str = "index") -> Prepared:
    """The motion on ``model``'s skeleton (:func:`dsnet.motion.to_joints`), at ``fps`` (default:
    the model's frame rate, else the motion's) by :func:`dsnet.motion.resample`, in a world with
    up axis ``up`` (rotated about the character's rest pelvis), frames ``frames`` of the resampled
    motion, and the betas (given, else the file's; fitted to the body)."""
    m = _motion.to_joints(motion, model.num_joints, hands=hands)
    rate = fps or (model.frame_rate if model.frame_rate > 0 else m.fps)
    m = _motion.resample(m, float(rate))
    b = _motion.fit_betas(m.betas if betas is None else betas, model.num_betas,
                          "betas" if betas is not None else f"betas of {motion.source or 'the motion'}")
    ch = model.character(b)
    try:
        ch.step(np.zeros(3 * model.num_joints, np.float32), np.zeros(3, np.float32))
        pelvis = ch.rest_joints[0].astype(np.float64)
    finally:
        ch.close()
    m = _motion.to_up(m, up, pelvis=pelvis)
    start, stop = frames
    if start >= m.num_frames:
        raise _motion.MotionError(f"--frames starts at {start}, the motion has {m.num_frames} frames at {rate:g} fps")
    m = m.frames(start, stop)
    return Prepared(m.flat_poses().copy(), m.trans.copy(), float(rate), b, start, up, m)


class Baker:
    """The library's bake over one character (``dsnet_bake_*``): :meth:`run` steps a chunk of
    frames and returns their vertices and dynamic offsets (``offsets * gain``); the character's
    state afterwards equals having stepped those frames with :meth:`dsnet.Character.step`."""

    def __init__(self, model, betas, gain: float = 1.0, chunk: int = 256):
        lib = model._lib
        if not hasattr(lib, "dsnet_bake_new"):
            raise AttributeError("this libdsnet has no dsnet_bake_new")
        _declare(lib)
        self._lib, self.model, self.chunk = lib, model, int(chunk)
        b = np.ascontiguousarray(betas, np.float32)
        h = ctypes.c_void_p()
        from . import _library

        _library.check(lib, lib.dsnet_bake_new(model._handle, b.ctypes.data_as(ctypes.POINTER(ctypes.c_float)),
                                               b.size, ctypes.c_float(gain), self.chunk, ctypes.byref(h)))
        self._h = h
        V, J = model.num_vertices, model.num_joints
        self.vertices = np.zeros((self.chunk, V, 3), np.float32)
        self.offsets = np.zeros((self.chunk, V, 3), np.float32)
        self.joints = np.zeros((self.chunk, J, 3), np.float32)

    def run(self, poses, trans):
        """Steps ``len(poses)`` (<= chunk) frames; returns views ``(vertices, offsets, joints)``
        into buffers the next call overwrites."""
        from . import _library

        p = np.ascontiguousarray(poses, np.float32)
        t = np.ascontiguousarray(trans, np.float32)
        n = p.shape[0]
        f = ctypes.POINTER(ctypes.c_float)
        _library.check(self._lib, self._lib.dsnet_bake_run(
            self._h, p.ctypes.data_as(f), p.size, t.ctypes.data_as(f), t.size, n,
            self.vertices.ctypes.data_as(f), self.vertices.size, self.offsets.ctypes.data_as(f), self.offsets.size,
            self.joints.ctypes.data_as(f), self.joints.size))
        return self.vertices[:n], self.offsets[:n], self.joints[:n]

    def save_state(self) -> bytes:
        """The bake character's state blob (as :meth:`dsnet.Character.save_state`)."""
        from . import _library

        size = self._lib.dsnet_bake_state_size(self._h)
        buf = (ctypes.c_uint8 * size)()
        written = ctypes.c_size_t()
        _library.check(self._lib, self._lib.dsnet_bake_save_state(self._h, buf, size, ctypes.byref(written)))
        return bytes(buf[: written.value])

    def close(self):
        if getattr(self, "_h", None) is not None and self._h.value:
            self._lib.dsnet_bake_free(self._h)
            self._h = None

    def __del__(self):
        self.close()


def _declare(lib):
    f = ctypes.POINTER(ctypes.c_float)
    sz, vp = ctypes.c_size_t, ctypes.c_void_p
    lib.dsnet_bake_new.restype = ctypes.c_int
    lib.dsnet_bake_new.argtypes = [vp, f, sz, ctypes.c_float, sz, ctypes.POINTER(vp)]
    lib.dsnet_bake_run.restype = ctypes.c_int
    lib.dsnet_bake_run.argtypes = [vp, f, sz, f, sz, sz, f, sz, f, sz, f, sz]
    lib.dsnet_bake_state_size.restype = sz
    lib.dsnet_bake_state_size.argtypes = [vp]
    lib.dsnet_bake_save_state.restype = ctypes.c_int
    lib.dsnet_bake_save_state.argtypes = [vp, ctypes.POINTER(ctypes.c_uint8), sz, ctypes.POINTER(sz)]
    lib.dsnet_bake_free.restype = None
    lib.dsnet_bake_free.argtypes = [vp]


class _Stepper:
    """Frame by frame with :meth:`dsnet.Character.step` (libraries without ``dsnet_bake_*``)."""

    def __init__(self, model, betas, gain, chunk):
        self.ch, self.gain, self.chunk = model.character(betas), np.float32(gain), chunk
        V, J = model.num_vertices, model.num_joints
        self.vertices = np.zeros((chunk, V, 3), np.float32)
        self.offsets = np.zeros((chunk, V, 3), np.float32)
        self.joints = np.zeros((chunk, J, 3), np.float32)

    def run(self, poses, trans):
        for i, (p, t) in enumerate(zip(poses, trans)):
            v = self.ch.step(p, t)
            off = self.ch.dynamic_offsets
            if self.gain != 1:
                off = off * self.gain
                v = self.ch.pose_with_offsets(p, t, off)
            self.vertices[i], self.offsets[i], self.joints[i] = v, off, self.ch.joints
        n = len(poses)
        return self.vertices[:n], self.offsets[:n], self.joints[:n]

    def close(self):
        self.ch.close()


def _engine(model, betas, gain, chunk, engine):
    if engine in ("auto", "library"):
        try:
            return Baker(model, betas, gain, chunk), "library"
        except AttributeError:
            if engine == "library":
                raise
    return _Stepper(model, betas, gain, chunk), "step"


class _Progress:
    """A one-line progress bar on a terminal (frames, frames per second, time left); silent otherwise."""

    def __init__(self, total, stream=None):
        self.total, self.stream = total, stream or sys.stderr
        self.on = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.t0 = time.perf_counter()

    def update(self, done):
        if not self.on:
            return
        dt = max(time.perf_counter() - self.t0, 1e-9)
        rate = done / dt
        left = (self.total - done) / rate if rate > 0 else 0
        width = 30
        fill = int(width * done / max(self.total, 1))
        self.stream.write(f"\r[{'#' * fill}{'.' * (width - fill)}] {done}/{self.total} frames, "
                          f"{rate:,.0f} frames/s, {left:.1f} s left ")
        self.stream.flush()

    def end(self):
        if self.on:
            self.stream.write("\n")
            self.stream.flush()


@dataclass
class BakeResult:
    path: Path
    frames: int
    total: int
    seconds: float
    interrupted: bool
    engine: str
    max_offset: float
    """Largest dynamic-offset magnitude over the bake (metres)."""

    @property
    def fps(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else 0.0


def bake(model, prepared: Prepared, out, *, fmt: Optional[str] = None, gain: float = 1.0,
         offsets_only: bool = False, chunk: int = 256, engine: str = "auto",
         progress: bool = True, on_chunk: Optional[Callable[[int], None]] = None) -> BakeResult:
    """Steps ``prepared`` on ``model`` and streams the frames to ``out`` (format from ``fmt`` or the
    extension: pc2, mdd, obj, npz). ``offsets_only`` writes the dynamic offsets (rest pose)
    instead of the posed vertices. Ctrl-C stops after the current chunk's frames are written and
    leaves a valid, truncated cache (``interrupted`` in the result)."""
    n = prepared.poses.shape[0]
    out = Path(out)
    writer = _cache.writer_for(out, fmt, num_vertices=model.num_vertices, num_joints=model.num_joints,
                               num_frames=n, fps=prepared.fps, faces=model.faces,
                               start_frame=prepared.start_frame, offsets_only=offsets_only)
    stepper, used = _engine(model, prepared.betas, gain, chunk, engine)
    bar = _Progress(n) if progress else _Progress(n, stream=_NoTTY())
    done, interrupted, largest = 0, False, 0.0
    t0 = time.perf_counter()
    try:
        while done < n:
            k = min(chunk, n - done)
            v, o, j = stepper.run(prepared.poses[done:done + k], prepared.trans[done:done + k])
            largest = max(largest, float(np.sqrt(np.einsum("fvi,fvi->fv", o, o).max())) if o.size else 0.0)
            if isinstance(writer, _cache.NPZWriter):
                writer.write_many(None if offsets_only else v, o, j)
            else:
                writer.write_many(o if offsets_only else v)
            done += k
            writer.flush()
            bar.update(done)
            if on_chunk:
                on_chunk(done)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        seconds = time.perf_counter() - t0
        bar.end()
        writer.close()
        stepper.close()
    return BakeResult(out, done, n, seconds, interrupted, used, largest)


class _NoTTY:
    def isatty(self):
        return False
