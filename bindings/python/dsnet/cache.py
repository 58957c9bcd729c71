"""Deformation caches out, streamed frame by frame (never the whole sequence in memory), and a
reader for each: PC2, MDD, OBJ (one file or a numbered sequence) and NumPy ``.npz``.

- **PC2** (little-endian): ``"POINTCACHE2\\0"``, int32 version 1, int32 vertex count, float32
  start frame, float32 sampling (frames between samples), int32 frame count, then
  frames x vertices x 3 float32. Read by Blender's Mesh Cache modifier, 3ds Max and Maya.
- **MDD** (big-endian): int32 frames, int32 vertices, frames float32 times (seconds), then
  frames x vertices x 3 float32.
- **OBJ**: ``v``, ``vn`` and ``f a//a b//b c//c`` (1-based) per frame; a sequence is
  ``stem_000001.obj`` ... (frame numbers from the start frame).
- **NPZ**: ``vertices`` [F, V, 3] (unless offsets only), ``dynamic_offsets`` [F, V, 3], ``joints``
  [F, J, 3], ``faces`` [T, 3] int32, ``fps``, ``start_frame`` (float32 arrays).

Every writer is a context manager; leaving it (normally, by an exception, or by Ctrl-C) leaves a
valid file holding the frames written so far.
"""

from __future__ import annotations

import os
import struct
import zipfile
from pathlib import Path
from typing import Optional

import numpy as np

__all__ = [
    "CacheError", "FORMATS", "writer_for", "PC2Writer", "MDDWriter", "OBJWriter", "NPZWriter",
    "read_pc2", "read_mdd", "read_obj", "read_npz", "obj_sequence_paths",
]

#: Output formats by file extension.
FORMATS = ("pc2", "mdd", "obj", "npz")

PC2_MAGIC = b"POINTCACHE2\0"
PC2_HEADER = struct.Struct("<12siiffi")


class CacheError(ValueError):
    """A cache file that does not follow its format (the message says what is wrong)."""


class _Writer:
    frames = 0

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _check(self, a: np.ndarray, what: str, rows: int) -> np.ndarray:
        a = np.ascontiguousarray(a, dtype=np.float32)
        if a.shape != (rows, 3):
            raise CacheError(f"{what} has shape {a.shape}; expected ({rows}, 3)")
        return a


class PC2Writer(_Writer):
    """Streams ``[V, 3]`` frames to a PC2 file; the header's frame count is kept current (written
    at every :meth:`flush` and at :meth:`close`)."""

    def __init__(self, path, num_vertices: int, start_frame: float = 0.0, sampling: float = 1.0):
        self.path, self.num_vertices = Path(path), int(num_vertices)
        self._f = open(self.path, "wb")
        self._start, self._sampling = float(start_frame), float(sampling)
        self._f.write(PC2_HEADER.pack(PC2_MAGIC, 1, self.num_vertices, self._start, self._sampling, 0))

    def write(self, vertices) -> None:
        """Appends one frame ``[V, 3]``."""
        self._f.write(self._check(vertices, "PC2 frame", self.num_vertices).tobytes())
        self.frames += 1

    def write_many(self, frames) -> None:
        """Appends ``[n, V, 3]`` frames."""
        a = np.ascontiguousarray(frames, dtype=np.float32)
        if a.ndim != 3 or a.shape[1:] != (self.num_vertices, 3):
            raise CacheError(f"PC2 frames have shape {a.shape}; expected (n, {self.num_vertices}, 3)")
        self._f.write(a.tobytes())
        self.frames += a.shape[0]

    def flush(self) -> None:
        # An interrupted write may have left part of a frame: cut the file to whole frames.
        end = PC2_HEADER.size + self.frames * self.num_vertices * 12
        self._f.flush()
        self._f.truncate(end)
        self._f.seek(0)
        self._f.write(PC2_HEADER.pack(PC2_MAGIC, 1, self.num_vertices, self._start, self._sampling, self.frames))
        self._f.seek(end)
        self._f.flush()

    def close(self) -> None:
        if not self._f.closed:
            self.flush()
            self._f.close()


def read_pc2(path, mmap: bool = True):
    """A PC2 file: ``(frames [F, V, 3] float32, start_frame, sampling)``; checks the magic, the
    version, the counts and the file size."""
    path = Path(path)
    size = path.stat().st_size
    with open(path, "rb") as f:
        head = f.read(PC2_HEADER.size)
    if len(head) < PC2_HEADER.size:
        raise CacheError(f"{path}: {size} bytes, shorter than the {PC2_HEADER.size}-byte PC2 header")
    magic, version, nv, start, sampling, nf = PC2_HEADER.unpack(head)
    if magic != PC2_MAGIC:
        raise CacheError(f"{path}: magic {magic!r}, expected {PC2_MAGIC!r}")
    if version != 1:
        raise CacheError(f"{path}: PC2 version {version}, expected 1")
    if nv < 0 or nf < 0:
        raise CacheError(f"{path}: negative counts (vertices {nv}, frames {nf})")
    expected = PC2_HEADER.size + nf * nv * 12
    if size != expected:
        raise CacheError(f"{path}: {size} bytes; the header's {nf} frames x {nv} vertices need {expected}")
    if nf == 0 or nv == 0:
        return np.zeros((nf, nv, 3), np.float32), start, sampling
    if mmap:
        data = np.memmap(path, dtype="<f4", mode="r", offset=PC2_HEADER.size, shape=(nf, nv, 3))
    else:
        data = np.fromfile(path, dtype="<f4", offset=PC2_HEADER.size).reshape(nf, nv, 3)
    return data, start, sampling


class MDDWriter(_Writer):
    """Streams ``[V, 3]`` frames to an MDD file of ``num_frames`` frames at ``fps`` (times
    ``(start_frame + i) / fps``). MDD keeps the frame times before the data, so the count is
    fixed up front; closing early rewrites the file to the frames written (the data moves
    forward in place)."""

    def __init__(self, path, num_vertices: int, num_frames: int, fps: float, start_frame: float = 0.0):
        self.path, self.num_vertices, self.num_frames = Path(path), int(num_vertices), int(num_frames)
        self._fps, self._start = float(fps), float(start_frame)
        self._f = open(self.path, "w+b")
        self._f.write(struct.pack(">ii", self.num_frames, self.num_vertices))
        self._f.write(self._times(self.num_frames).tobytes())

    def _times(self, n):
        return ((self._start + np.arange(n)) / self._fps).astype(">f4")

    def write(self, vertices) -> None:
        if self.frames >= self.num_frames:
            raise CacheError(f"MDD: more than the {self.num_frames} frames announced")
        self._f.write(self._check(vertices, "MDD frame", self.num_vertices).astype(">f4").tobytes())
        self.frames += 1

    def write_many(self, frames) -> None:
        a = np.ascontiguousarray(frames, dtype=np.float32)
        if a.ndim != 3 or a.shape[1:] != (self.num_vertices, 3) or self.frames + a.shape[0] > self.num_frames:
            raise CacheError(f"MDD frames of shape {a.shape} do not fit ({self.num_frames} frames of {self.num_vertices} vertices)")
        self._f.write(a.astype(">f4").tobytes())
        self.frames += a.shape[0]

    def flush(self) -> None:
        self._f.flush()

    def close(self) -> None:
        if self._f.closed:
            return
        if self.frames < self.num_frames:  # truncated: new header, times, data moved forward
            frame_bytes = 12 * self.num_vertices
            old, new = 8 + 4 * self.num_frames, 8 + 4 * self.frames
            f = self._f
            for i in range(self.frames):
                f.seek(old + i * frame_bytes)
                block = f.read(frame_bytes)
                f.seek(new + i * frame_bytes)
                f.write(block)
            f.truncate(new + self.frames * frame_bytes)
            f.seek(0)
            f.write(struct.pack(">ii", self.frames, self.num_vertices))
            f.write(self._times(self.frames).tobytes())
            self.num_frames = self.frames
        self._f.close()


def read_mdd(path):
    """An MDD file: ``(frames [F, V, 3] float32, times [F] float32)``; checks counts and size."""
    path = Path(path)
    raw = np.fromfile(path, dtype=np.uint8)
    if raw.size < 8:
        raise CacheError(f"{path}: {raw.size} bytes, shorter than the 8-byte MDD header")
    nf, nv = struct.unpack(">ii", raw[:8].tobytes())
    if nf < 0 or nv < 0:
        raise CacheError(f"{path}: negative counts (frames {nf}, vertices {nv})")
    expected = 8 + 4 * nf + 12 * nf * nv
    if raw.size != expected:
        raise CacheError(f"{path}: {raw.size} bytes; {nf} frames x {nv} vertices need {expected}")
    times = raw[8:8 + 4 * nf].view(">f4").astype(np.float32)
    data = raw[8 + 4 * nf:].view(">f4").astype(np.float32).reshape(nf, nv, 3)
    return data, times


def obj_sequence_paths(path, count: int, start: int = 0):
    """The file names of an OBJ sequence: ``stem_000001.obj`` style, numbered from ``start``."""
    p = Path(path)
    return [p.with_name(f"{p.stem}_{start + i:06d}{p.suffix or '.obj'}") for i in range(count)]


def _obj_text(vertices, normals, faces) -> bytes:
    lines = ["# libdsnet bake\n"]
    lines.append("".join(f"v {x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in vertices.tolist()))
    if normals is not None:
        lines.append("".join(f"vn {x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in normals.tolist()))
        lines.append("".join(f"f {a}//{a} {b}//{b} {c}//{c}\n" for a, b, c in (faces + 1).tolist()))
    else:
        lines.append("".join(f"f {a} {b} {c}\n" for a, b, c in (faces + 1).tolist()))
    return "".join(lines).encode()


def vertex_normals(vertices, faces) -> np.ndarray:
    """Area-weighted unit vertex normals (the runtime's rule) of ``[V, 3]`` vertices."""
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    out = np.zeros_like(v)
    for k in range(3):
        np.add.at(out, f[:, k], n)
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    return (out / np.where(norm > 0, norm, 1)).astype(np.float32)


class OBJWriter(_Writer):
    """Writes each frame as an OBJ with faces (and vertex normals unless ``normals=False``):
    ``sequence=True`` numbers the files (:func:`obj_sequence_paths`), else one frame to ``path``."""

    def __init__(self, path, faces, sequence: bool = True, normals: bool = True, start_frame: int = 0):
        self.path, self.faces = Path(path), np.asarray(faces, np.int64)
        self.sequence, self.normals, self.start = sequence, normals, int(start_frame)
        self.num_vertices = int(self.faces.max()) + 1 if self.faces.size else 0
        self.paths = []

    def write(self, vertices, normals=None) -> None:
        if not self.sequence and self.frames >= 1:
            raise CacheError("a single-file OBJ holds one frame: use sequence=True")
        v = np.asarray(vertices, np.float32)
        if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] < self.num_vertices:
            raise CacheError(f"OBJ frame has shape {v.shape}; expected (V >= {self.num_vertices}, 3)")
        n = None
        if self.normals:
            n = vertex_normals(v, self.faces) if normals is None else self._check(normals, "OBJ normals", v.shape[0])
        path = obj_sequence_paths(self.path, 1, self.start + self.frames)[0] if self.sequence else self.path
        path.write_bytes(_obj_text(v, n, self.faces))
        self.paths.append(path)
        self.frames += 1

    def write_many(self, frames) -> None:
        for v in frames:
            self.write(v)

    def flush(self) -> None:
        pass

    def close(self) -> None:
        pass


def read_obj(path):
    """An OBJ file: ``(vertices [V, 3], normals [V, 3] or None, faces [T, 3] int32, 0-based)``
    (triangles; ``a``, ``a/b``, ``a//c`` and ``a/b/c`` face items)."""
    v, vn, f = [], [], []
    for no, line in enumerate(Path(path).read_text().splitlines(), 1):
        parts = line.split()
        if not parts or parts[0].startswith("#"):
            continue
        try:
            if parts[0] == "v":
                v.append([float(x) for x in parts[1:4]])
            elif parts[0] == "vn":
                vn.append([float(x) for x in parts[1:4]])
            elif parts[0] == "f":
                if len(parts) != 4:
                    raise CacheError(f"{path}:{no}: a face of {len(parts) - 1} vertices (triangles only)")
                f.append([int(p.split("/")[0]) - 1 for p in parts[1:]])
        except ValueError as e:
            raise CacheError(f"{path}:{no}: {e}") from None
    return (np.array(v, np.float32).reshape(-1, 3), np.array(vn, np.float32).reshape(-1, 3) if vn else None,
            np.array(f, np.int32).reshape(-1, 3))


class NPZWriter(_Writer):
    """Streams frames to an uncompressed ``.npz``: each array goes to a temporary raw file next to
    ``path`` while baking, and :meth:`close` writes the archive (``.npy`` headers with the final
    frame count, data copied in 1 MB blocks) and removes the temporaries."""

    def __init__(self, path, num_vertices: int, num_joints: int, faces, fps: float, start_frame: int = 0,
                 vertices: bool = True):
        self.path, self.num_vertices, self.num_joints = Path(path), int(num_vertices), int(num_joints)
        self._meta = {"faces": np.asarray(faces, np.int32), "fps": np.array(fps, np.float32),
                      "start_frame": np.array(start_frame, np.int64)}
        names = (["vertices"] if vertices else []) + ["dynamic_offsets", "joints"]
        self._rows = {"vertices": self.num_vertices, "dynamic_offsets": self.num_vertices, "joints": self.num_joints}
        self._tmp = {n: open(self.path.with_name(f".{self.path.name}.{n}.part"), "w+b") for n in names}

    def write(self, vertices=None, dynamic_offsets=None, joints=None) -> None:
        self.write_many(*(None if a is None else np.asarray(a)[None] for a in (vertices, dynamic_offsets, joints)))

    def write_many(self, vertices=None, dynamic_offsets=None, joints=None) -> None:
        given = {"vertices": vertices, "dynamic_offsets": dynamic_offsets, "joints": joints}
        count = None
        for name, f in self._tmp.items():
            a = given[name]
            if a is None:
                raise CacheError(f"NPZ: {name} missing")
            a = np.ascontiguousarray(a, np.float32)
            if a.ndim != 3 or a.shape[1:] != (self._rows[name], 3) or (count is not None and a.shape[0] != count):
                raise CacheError(f"NPZ {name} has shape {a.shape}; expected (n, {self._rows[name]}, 3)")
            count = a.shape[0]
        for name, f in self._tmp.items():
            f.write(np.ascontiguousarray(given[name], np.float32).tobytes())
        self.frames += count or 0

    def flush(self) -> None:
        for f in self._tmp.values():
            f.flush()

    def close(self) -> None:
        if self._tmp is None:
            return
        with zipfile.ZipFile(self.path, "w", zipfile.ZIP_STORED, allowZip64=True) as z:
            for name, f in self._tmp.items():
                f.flush()
                f.truncate(self.frames * self._rows[name] * 12)  # whole frames only (an interrupted write)
                with z.open(f"{name}.npy", "w", force_zip64=True) as out:
                    np.lib.format.write_array_header_1_0(
                        out, {"descr": "<f4", "fortran_order": False, "shape": (self.frames, self._rows[name], 3)})
                    f.seek(0)
                    while True:
                        block = f.read(1 << 20)
                        if not block:
                            break
                        out.write(block)
            for name, a in self._meta.items():
                with z.open(f"{name}.npy", "w") as out:
                    np.lib.format.write_array(out, a, allow_pickle=False)
        for f in self._tmp.values():
            f.close()
            os.unlink(f.name)
        self._tmp = None


def read_npz(path) -> dict:
    """A baked ``.npz`` as a dict of arrays (``allow_pickle=False``)."""
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def writer_for(path, fmt: Optional[str], *, num_vertices: int, num_joints: int, num_frames: int, fps: float,
               faces, start_frame: int = 0, offsets_only: bool = False, obj_sequence: Optional[bool] = None):
    """The writer for ``path`` (format from ``fmt`` or the extension)."""
    fmt = (fmt or Path(path).suffix.lstrip(".")).lower()
    if fmt == "pc2":
        return PC2Writer(path, num_vertices, start_frame=start_frame)
    if fmt == "mdd":
        return MDDWriter(path, num_vertices, num_frames, fps, start_frame=start_frame)
    if fmt == "obj":
        seq = num_frames > 1 if obj_sequence is None else obj_sequence
        return OBJWriter(path, faces, sequence=seq, start_frame=start_frame)
    if fmt == "npz":
        return NPZWriter(path, num_vertices, num_joints, faces, fps, start_frame, vertices=not offsets_only)
    raise CacheError(f"output {path}: unknown format {fmt!r}; expected one of {FORMATS}")
