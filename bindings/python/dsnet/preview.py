"""A picture of a bake: ``python -m dsnet preview MOTION|CACHE.npz -o preview.png``.

The top rows show 4-6 frames of the body, front view above, side view below, shaded, each
triangle coloured by the magnitude of its dynamic offset (the soft-tissue part alone; colour bar
in millimetres); the frames are evenly spaced over the motion, one of them the frame with the
largest offset. The bottom plot shows the largest and the mean offset magnitude per frame, with
the shown frames marked. Needs matplotlib (``pip install dsnet[preview]``); everything else is
numpy (a painter's-algorithm rasteriser through matplotlib's polygon collections).
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import numpy as np

__all__ = ["preview", "render", "FrameSet"]


class FrameSet:
    """What a picture shows: per shown frame the posed vertices and dynamic offsets, the frame
    times; per frame of the motion the largest and the mean offset magnitude (metres)."""

    def __init__(self, faces, fps, frames, vertices, offsets, max_offset, mean_offset, title=""):
        self.faces = np.asarray(faces, np.int64)
        self.fps = float(fps)
        self.frames = list(frames)
        self.vertices = [np.asarray(v, np.float32) for v in vertices]
        self.offsets = [np.asarray(o, np.float32) for o in offsets]
        self.max_offset = np.asarray(max_offset, np.float64)
        self.mean_offset = np.asarray(mean_offset, np.float64)
        self.title = title


def _spaced(n: int, count: int):
    """``count`` frames spread evenly inside ``0..n`` (all of them when there are fewer)."""
    if n <= count:
        return list(range(n))
    return sorted(set(int(x) for x in np.linspace(0, n - 1, count + 2)[1:-1].round()))


def _with_peak(frames, peak: int):
    """``frames`` with the one nearest ``peak`` replaced by ``peak``."""
    frames = list(frames)
    frames[int(np.argmin([abs(f - peak) for f in frames]))] = peak
    return sorted(set(frames))


def from_bake(model, prepared, count: int = 5, gain: float = 1.0, chunk: int = 256, title: str = "") -> FrameSet:
    """Bakes ``prepared`` (:func:`dsnet.bake.prepare`) in memory, keeping the offset statistics of
    every frame, the evenly spaced frames and the frame of the largest offset."""
    from .bake import _engine

    n = prepared.poses.shape[0]
    spaced = _spaced(n, count)
    keep, peak = {}, (-1.0, 0, None, None)
    mx, mean = np.zeros(n), np.zeros(n)
    stepper, _ = _engine(model, prepared.betas, gain, chunk, "auto")
    try:
        for s in range(0, n, chunk):
            k = min(chunk, n - s)
            v, o, _ = stepper.run(prepared.poses[s:s + k], prepared.trans[s:s + k])
            mag = np.sqrt(np.einsum("fvi,fvi->fv", o, o))
            mx[s:s + k], mean[s:s + k] = mag.max(1), mag.mean(1)
            for f in range(k):
                if s + f in spaced:
                    keep[s + f] = (v[f].copy(), o[f].copy())
            f = int(mag.max(1).argmax())
            if mx[s + f] > peak[0]:
                peak = (mx[s + f], s + f, v[f].copy(), o[f].copy())
    finally:
        stepper.close()
    keep[peak[1]] = (peak[2], peak[3])
    frames = _with_peak(spaced, peak[1])
    return FrameSet(model.faces, prepared.fps, frames, [keep[f][0] for f in frames], [keep[f][1] for f in frames],
                    mx, mean, title)


def from_npz(path, count: int = 5, title: str = "") -> FrameSet:
    """A baked ``.npz`` (``dsnet bake ... -o X.npz``): needs ``vertices``, ``dynamic_offsets``,
    ``faces`` and ``fps``."""
    from .cache import CacheError

    with np.load(path, allow_pickle=False) as z:
        missing = [k for k in ("vertices", "dynamic_offsets", "faces", "fps") if k not in z.files]
        if missing:
            raise CacheError(f"{path}: missing {missing} (preview needs a full .npz bake, not --offsets-only)")
        verts, offs = z["vertices"], z["dynamic_offsets"]
        faces, fps = z["faces"], float(z["fps"])
    if verts.shape[0] == 0:
        raise CacheError(f"{path}: no frames")
    mag = np.sqrt(np.einsum("fvi,fvi->fv", offs, offs))
    mx, mean = mag.max(1), mag.mean(1)
    frames = _with_peak(_spaced(len(mx), count), int(mx.argmax()))
    return FrameSet(faces, fps, frames, [verts[f] for f in frames], [offs[f] for f in frames], mx, mean, title)


def _colormap():
    from matplotlib.colors import LinearSegmentedColormap

    # Light grey (no offset, so the shading reads) through yellow and orange to dark red.
    return LinearSegmentedColormap.from_list("dsnet_offsets", ["#dfe3e8", "#f6d55c", "#ed8a2c", "#d1442a", "#7a0b18"])


def _draw_view(ax, verts, faces, face_mag, right, up, toward, norm, cmap, center):
    """Orthographic view: screen x along ``right``, y along ``up``, the camera on the ``toward``
    side; back faces culled, the rest painted far to near, Lambert-shaded."""
    from matplotlib.collections import PolyCollection

    v = verts - center
    tri = v[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    ln = np.linalg.norm(n, axis=1)
    n = n / np.where(ln > 0, ln, 1)[:, None]
    facing = n @ toward
    vis = facing > 0
    depth = (tri @ toward).mean(1)
    order = np.argsort(depth[vis])
    tri_v = tri[vis][order]
    xy = np.stack([tri_v @ right, tri_v @ up], axis=-1)
    light = np.array(toward) * 0.8 + np.array(up) * 0.45 + np.array(right) * 0.3
    light = light / np.linalg.norm(light)
    shade = np.clip(n[vis][order] @ light, 0, 1)
    base = cmap(norm(face_mag[vis][order]))[:, :3]
    rgb = base * (0.35 + 0.65 * shade)[:, None]
    pc = PolyCollection(xy, facecolors=rgb, edgecolors=rgb, linewidths=0.15, antialiaseds=False)
    ax.add_collection(pc)


def render(fs: FrameSet, out, dpi: int = 110) -> Path:
    """Draws ``fs`` into the PNG ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import Normalize
    from matplotlib.cm import ScalarMappable

    cols = len(fs.frames)
    cmap = _colormap()
    top = max(float(fs.max_offset.max()) * 1000, 1e-3)
    norm = Normalize(0.0, top)
    fig = plt.figure(figsize=(2.1 * cols + 1.2, 9.6))
    gs = fig.add_gridspec(3, cols + 1, height_ratios=[1.0, 1.0, 0.55], width_ratios=[1] * cols + [0.07],
                          hspace=0.12, wspace=0.05, left=0.04, right=0.93, top=0.90, bottom=0.07)
    ys = np.concatenate([v[:, 1] for v in fs.vertices])
    ylo, yhi = float(ys.min()) - 0.05, float(ys.max()) + 0.05
    half = 0.55 * max(yhi - ylo, 1.0) / 2
    for c, (f, v, o) in enumerate(zip(fs.frames, fs.vertices, fs.offsets)):
        mag = np.linalg.norm(o, axis=1) * 1000
        face_mag = mag[fs.faces].mean(1)
        center = np.array([np.median(v[:, 0]), 0.0, np.median(v[:, 2])])
        for r, (right, toward, label) in enumerate(((np.array([1.0, 0, 0]), np.array([0, 0, 1.0]), "front"),
                                                     (np.array([0, 0, -1.0]), np.array([1.0, 0, 0]), "side"))):
            ax = fig.add_subplot(gs[r, c])
            _draw_view(ax, v, fs.faces, face_mag, right, np.array([0, 1.0, 0]), toward, norm, cmap, center)
            ax.set_xlim(-half, half)
            ax.set_ylim(ylo, yhi)
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            for s in ax.spines.values():
                s.set_visible(False)
            if r == 0:
                ax.set_title(f"t = {f / fs.fps:.2f} s\nmax {mag.max():.1f} mm", fontsize=9)
            if c == 0:
                ax.set_ylabel(label, fontsize=10)
    cax = fig.add_subplot(gs[0:2, cols])
    cb = fig.colorbar(ScalarMappable(norm, cmap), cax=cax)
    cb.set_label("dynamic offset |d| (mm)")
    ax = fig.add_subplot(gs[2, :cols])
    t = np.arange(len(fs.max_offset)) / fs.fps
    ax.plot(t, fs.max_offset * 1000, color="#d1442a", lw=1.2, label="largest offset")
    ax.plot(t, fs.mean_offset * 1000, color="#3b6ea8", lw=1.2, label="mean offset")
    for f in fs.frames:
        ax.axvline(f / fs.fps, color="0.6", lw=0.8, ls="--")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("offset (mm)")
    ax.set_xlim(0, max(t[-1], 1e-3))
    ax.set_ylim(0, top * 1.08)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=8, frameon=False)
    if fs.title:
        fig.suptitle(fs.title, fontsize=11, y=0.985)
    out = Path(out)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out


def preview(source, out, args=None, model=None, count: Optional[int] = None) -> Path:
    """The picture of a motion file (baked in memory on the model of ``args``: ``--body``,
    ``--dynamics``, ...) or of a baked ``.npz``, written to ``out``."""
    src = Path(source)
    count = count or (getattr(args, "count", None) or 5)
    with np.load(src, allow_pickle=False) as z:
        is_cache = "dynamic_offsets" in z.files
    if is_cache:
        fs = from_npz(src, count, title=f"{src.name}: dynamic offsets")
    else:
        from . import bake as _bake
        from .__main__ import _model, _prepare

        if model is None:
            model = _model(args)
        if args is not None:
            prep = _prepare(args, model)
            gain = args.gain
        else:
            from . import motion as _motion

            prep, gain = _bake.prepare(model, _motion.load(src)), 1.0
        fs = from_bake(model, prep, count, gain=gain,
                       title=f"{src.name}: {prep.poses.shape[0]} frames at {prep.fps:g} fps, dynamic offsets")
    return render(fs, out)
