"""Motion files in: AMASS ``.npz`` (SMPL+H and SMPL-X releases) and Meshcapade ``.smpl`` (read
and write), joint mapping to a body's skeleton, betas, up axes and resampling to a frame rate.

numpy only; files are opened with ``allow_pickle=False`` (a pickled object array is refused, never
unpickled). Every problem with a file raises :class:`MotionError` naming the key or shape that is
wrong. Formats, frames, axes and the joint mapping are described in docs/MOTION.md.

A :class:`Motion` holds axis-angle poses ``[F, J, 3]`` and translations ``[F, 3]`` as float32 (the
precision the runtime takes), the frame rate, betas, gender, the joint layout (``"smpl"`` 24,
``"smplh"`` 52, ``"smplx"`` 55 joints) and the up axis of its world (``"z"`` for AMASS, ``"y"``
for ``.smpl`` and SMPL's own frame).
"""

from __future__ import annotations

import lzma
import math
import os
import struct
import warnings
import zipfile
import zlib
from dataclasses import dataclass, field, replace
from typing import Dict, Optional

import numpy as np

__all__ = [
    "Motion",
    "MotionError",
    "LAYOUTS",
    "load",
    "load_amass",
    "load_smpl",
    "save_smpl",
    "save_amass",
    "to_joints",
    "fit_betas",
    "to_up",
    "interpolate_pose",
    "interpolate_translation",
    "resample",
]

#: Joints of each layout, in file order: SMPL's 24; SMPL+H's 52 (22 body joints incl. the root,
#: 15 left-hand, 15 right-hand); SMPL-X's 55 (22 body, jaw, left eye, right eye, 15 left-hand,
#: 15 right-hand).
LAYOUTS = {"smpl": 24, "smplh": 52, "smplx": 55}
_BY_JOINTS = {v: k for k, v in LAYOUTS.items()}
#: Where each layout keeps its hands (first joint of the 15 left, 15 right) and SMPL's hand joints.
_LEFT_HAND = {"smplh": 22, "smplx": 25}
_RIGHT_HAND = {"smplh": 37, "smplx": 40}
#: How SMPL's hand joints (22 `left_hand`, 23 `right_hand`) are filled from a 52/55-joint motion:
#: ``"index"``: the left/right index-finger base (SMPL+H joints 22 and 37, SMPL-X 25 and 40);
#: ``"zero"``: no rotation.
HAND_MODES = ("index", "zero")

#: The largest |value| the runtime takes for a pose component (radians) and a translation (metres).
MAX_POSE_ANGLE = 1e4
MAX_TRANSLATION = 1e6
#: The frame rates a motion may have (frames per second): below 1 Hz or above 10 kHz a file's
#: rate is taken as broken (resampling such a motion would make absurd frame counts).
MIN_FRAME_RATE = 1.0
MAX_FRAME_RATE = 1e4
#: Largest uncompressed size of one array in a motion file, and of all its members together
#: (bytes): a 10-minute 120 Hz SMPL-X motion in f64 is ~95 MB. A member whose zip entry declares
#: more, or whose ``.npy`` header declares a shape and dtype of more bytes than its entry holds, is
#: refused before anything is allocated (the reader then holds at most the declared size).
MAX_ARRAY_BYTES = 1 << 31
MAX_FILE_BYTES = 1 << 31
#: Most members a motion file may have (AMASS and ``.smpl`` files have about ten).
MAX_MEMBERS = 256
#: Largest ``.npy`` header (bytes; numpy's own default limit).
MAX_NPY_HEADER = 10000


class MotionError(ValueError):
    """A motion file or motion that cannot be used; the message names the key or shape."""


@dataclass
class Motion:
    """A motion: per-frame axis-angle poses and root translations, and what they belong to."""

    poses: np.ndarray
    """``[F, J, 3]`` float32 axis-angle triples (radians), each joint relative to its parent, root first."""
    trans: np.ndarray
    """``[F, 3]`` float32 root translations (metres)."""
    fps: float
    """Frames per second."""
    betas: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    """Shape coefficients from the file (float32, any length)."""
    gender: str = "neutral"
    layout: str = "smpl"
    """``"smpl"``, ``"smplh"`` or ``"smplx"`` (the joint order of :attr:`poses`)."""
    up: str = "y"
    """The up axis of the motion's world: ``"y"`` (SMPL's frame) or ``"z"`` (AMASS)."""
    source: str = ""

    def __post_init__(self):
        where = f" in {self.source}" if self.source else ""
        self.poses = _real_array("poses", self.poses, where)
        self.trans = _real_array("trans", self.trans, where)
        self.betas = _real_array("betas", self.betas, where).reshape(-1)
        _check_motion(self)
        # the values are checked to lie within float32's range: the cast is exact or rounds
        self.poses = np.ascontiguousarray(self.poses, np.float32)
        self.trans = np.ascontiguousarray(self.trans, np.float32)
        self.betas = np.ascontiguousarray(self.betas, np.float32)

    @property
    def num_frames(self) -> int:
        return int(self.poses.shape[0])

    @property
    def num_joints(self) -> int:
        return int(self.poses.shape[1])

    @property
    def seconds(self) -> float:
        return self.num_frames / self.fps

    def flat_poses(self) -> np.ndarray:
        """``[F, 3 J]`` float32, the layout :meth:`dsnet.Character.step` takes."""
        return self.poses.reshape(self.num_frames, -1)

    def frames(self, start: int, stop: Optional[int]) -> "Motion":
        """Frames ``start:stop`` (Python slice rules, non-empty)."""
        return replace(self, poses=self.poses[start:stop], trans=self.trans[start:stop])


def _real_array(name: str, a, where: str) -> np.ndarray:
    """``a`` as an array of real numbers (bool, integer or float; not yet cast to float32)."""
    try:
        a = np.asarray(a)
    except (ValueError, TypeError) as e:
        raise MotionError(f"{name}{where} is not an array of numbers: {e}") from None
    if a.dtype.kind not in "biuf":
        raise MotionError(f"{name}{where} has dtype {a.dtype}; expected real numbers")
    return a


def _check_motion(m: Motion) -> None:
    where = f" in {m.source}" if m.source else ""
    p, t = m.poses, m.trans
    if p.ndim != 3 or p.shape[2] != 3:
        raise MotionError(f"poses{where} has shape {p.shape}; expected [frames, joints, 3]")
    if p.shape[0] < 1:
        raise MotionError(f"poses{where} has no frames")
    if t.shape != (p.shape[0], 3):
        raise MotionError(f"trans{where} has shape {t.shape}; expected ({p.shape[0]}, 3) for {p.shape[0]} frames")
    if m.layout not in LAYOUTS:
        raise MotionError(f"layout {m.layout!r}{where}: expected one of {sorted(LAYOUTS)}")
    if p.shape[1] != LAYOUTS[m.layout]:
        raise MotionError(f"poses{where} has {p.shape[1]} joints; layout {m.layout!r} has {LAYOUTS[m.layout]}")
    if m.up not in ("y", "z"):
        raise MotionError(f"up axis {m.up!r}{where}: expected 'y' or 'z'")
    if not (isinstance(m.fps, (int, float, np.floating, np.integer)) and MIN_FRAME_RATE <= m.fps <= MAX_FRAME_RATE):
        raise MotionError(f"frame rate {m.fps!r}{where}: must be a number in [{MIN_FRAME_RATE:g}, {MAX_FRAME_RATE:g}]")
    for name, a, limit in (("poses", p, MAX_POSE_ANGLE), ("trans", t, MAX_TRANSLATION), ("betas", m.betas, 1e3)):
        # checked in f64 (exact for every float32/float64; longdouble beyond f64 becomes inf)
        with np.errstate(over="ignore", invalid="ignore"):
            a = a.astype(np.float64, copy=False)
        bad = ~np.isfinite(a)
        if bad.any():
            idx = tuple(int(i) for i in np.argwhere(bad)[0])
            raise MotionError(f"{name}{where} holds a non-finite value ({a[idx]}) at index {idx}")
        if a.size and np.abs(a).max() > limit:
            raise MotionError(f"{name}{where} holds |value| {np.abs(a).max():.3g} > {limit:g}")


# ---------------------------------------------------------------------------------------------
# reading


#: What reading a zip's bytes can raise on a broken file (a bad local header, a broken deflate,
#: bzip2 or lzma stream, a wrong CRC, a member shorter than declared).
_ZIP_ERRORS = (zipfile.BadZipFile, zipfile.LargeZipFile, zlib.error, lzma.LZMAError, EOFError, OSError)
#: ... and what opening a zip or one of its members can raise besides (an unknown compression
#: method, a password, a broken header field).
_READ_ERRORS = _ZIP_ERRORS + (ValueError, TypeError, OverflowError, NotImplementedError, RuntimeError, struct.error)


class _Npz:
    """An ``.npz`` read without numpy's loader: members are listed and their declared sizes bounded
    (:data:`MAX_MEMBERS`, :data:`MAX_ARRAY_BYTES`, :data:`MAX_FILE_BYTES`) before any is read;
    each ``.npy`` header is parsed and its shape and dtype checked against the member's size
    before the array is allocated; object (pickled) arrays are refused; every error names the
    key."""

    def __init__(self, path):
        self.path = os.fspath(path)
        try:
            self._zip = zipfile.ZipFile(self.path)
        except FileNotFoundError as e:
            raise MotionError(f"{self.path}: cannot read: {e}") from None
        except zipfile.BadZipFile as e:
            raise MotionError(f"{self.path}: not an .npz (zip) file: {e}") from None
        except _READ_ERRORS as e:
            raise MotionError(f"{self.path}: not an .npz (zip) file or cannot read: {type(e).__name__}: {e}") from None
        try:
            self._members = self._list()
        except MotionError:
            self._zip.close()
            raise
        self.keys = set(self._members)

    def _list(self) -> Dict[str, zipfile.ZipInfo]:
        infos = self._zip.infolist()
        if len(infos) > MAX_MEMBERS:
            raise MotionError(f"{self.path}: {len(infos)} members (more than {MAX_MEMBERS})")
        members, total = {}, 0
        for info in infos:
            if info.file_size > MAX_ARRAY_BYTES:
                raise MotionError(
                    f"{self.path}: member {info.filename!r} declares {info.file_size} bytes "
                    f"(more than {MAX_ARRAY_BYTES})"
                )
            total += info.file_size
            key = info.filename[:-4] if info.filename.endswith(".npy") else info.filename
            if key in members:
                raise MotionError(f"{self.path}: key {key!r} appears twice (members {members[key].filename!r} "
                                  f"and {info.filename!r})")
            members[key] = info
        if total > MAX_FILE_BYTES:
            raise MotionError(f"{self.path}: the members declare {total} bytes in all (more than {MAX_FILE_BYTES})")
        return members

    def close(self):
        self._zip.close()

    def __contains__(self, key):
        return key in self.keys

    def get(self, key: str, required: bool = True):
        if key not in self.keys:
            if required:
                raise MotionError(f"{self.path}: missing key {key!r} (has {sorted(self.keys)})")
            return None
        info = self._members[key]
        try:
            with self._zip.open(info) as fp:
                return self._array(key, info, fp)
        except MotionError:
            raise
        except _READ_ERRORS as e:
            raise MotionError(f"{self.path}: key {key!r} cannot be read: {type(e).__name__}: {e}") from None

    def _array(self, key, info, fp) -> np.ndarray:
        fmt = np.lib.format
        magic = fp.read(len(fmt.MAGIC_PREFIX) + 2)
        if len(magic) < len(fmt.MAGIC_PREFIX) + 2 or not magic.startswith(fmt.MAGIC_PREFIX):
            raise MotionError(f"{self.path}: key {key!r} is not a .npy array (starts {magic[:8]!r})")
        version = (magic[-2], magic[-1])
        if version not in ((1, 0), (2, 0)):
            raise MotionError(f"{self.path}: key {key!r} has .npy format version {version}; expected (1, 0) or (2, 0)")
        read_header = fmt.read_array_header_1_0 if version == (1, 0) else fmt.read_array_header_2_0
        try:
            shape, fortran, dtype = read_header(fp, max_header_size=MAX_NPY_HEADER)
        except _ZIP_ERRORS:
            raise
        except Exception as e:  # noqa: BLE001 - numpy's parser of a <= 10 kB header raises what its tokenizer,
            # ast and dtype constructors raise (tokenize.TokenError, SyntaxError, ...): all name a broken header
            raise MotionError(f"{self.path}: key {key!r} has a broken .npy header: {type(e).__name__}: {e}") from None
        if dtype.hasobject:
            raise MotionError(
                f"{self.path}: key {key!r} is a pickled object array; refused (files are read without pickle)"
            )
        if any(d < 0 for d in shape):
            raise MotionError(f"{self.path}: key {key!r} declares shape {shape} (a negative dimension)")
        count = math.prod(shape)
        if count > MAX_ARRAY_BYTES:  # (zero-size dtypes: no bytes, but a huge array object)
            raise MotionError(f"{self.path}: key {key!r} declares shape {shape}: {count} elements "
                              f"(more than {MAX_ARRAY_BYTES})")
        nbytes = count * dtype.itemsize
        held = info.file_size - fp.tell()
        if nbytes > held:
            raise MotionError(
                f"{self.path}: key {key!r} declares shape {shape} of {dtype} ({nbytes} bytes) but its member "
                f"holds {held} bytes of data"
            )
        if nbytes == 0:
            a = np.empty(shape, dtype, order="F" if fortran else "C")
        else:
            buf = bytearray(nbytes)
            view, got = memoryview(buf), 0
            while got < nbytes:
                n = fp.readinto(view[got:])
                if not n:
                    raise MotionError(f"{self.path}: key {key!r} is cut short ({got} of {nbytes} bytes)")
                got += n
            a = np.frombuffer(buf, dtype, count).reshape(shape, order="F" if fortran else "C")
        while fp.read(1 << 16):  # the rest of the member (bounded by its declared size): checks the CRC
            pass
        return a

    def number(self, key: str, required: bool = True):
        a = self.get(key, required)
        if a is None:
            return None
        if a.size != 1 or a.dtype.kind not in "iuf":
            raise MotionError(f"{self.path}: key {key!r} must be one number, got dtype {a.dtype} shape {a.shape}")
        return a.reshape(()).item()

    def real(self, key: str, shape_desc: str, required: bool = True):
        a = self.get(key, required)
        if a is None:
            return None
        if a.dtype.kind not in "iuf":
            raise MotionError(f"{self.path}: key {key!r} has dtype {a.dtype}; expected real numbers ({shape_desc})")
        with np.errstate(over="ignore", invalid="ignore"):  # longdouble beyond f64 becomes inf: refused below
            a = a.astype(np.float64, copy=False)
        bad = ~np.isfinite(a)
        if bad.any():
            idx = tuple(int(i) for i in np.argwhere(bad)[0])
            raise MotionError(f"{self.path}: key {key!r} holds a non-finite value ({a[idx]}) at index {idx}")
        return a

    def text(self, key: str, default: str) -> str:
        a = self.get(key, required=False)
        if a is None:
            return default
        if a.dtype.kind in "US" and a.size == 1:
            # decoded from the raw bytes: numpy's own conversion of a UCS-4 value beyond U+10FFFF
            # raises SystemError; such code points become U+FFFD
            raw = np.ascontiguousarray(a).tobytes()
            if a.dtype.kind == "S":
                return raw.rstrip(b"\0").decode("utf-8", "replace")
            return raw.decode("utf-32-be" if a.dtype.byteorder == ">" else "utf-32-le", "replace").rstrip("\0")
        if a.dtype.kind in "iu" and a.size == 1:
            return {0: "neutral", 1: "male", 2: "female"}.get(int(a.reshape(())), "neutral")
        raise MotionError(f"{self.path}: key {key!r} must be a string, got dtype {a.dtype} shape {a.shape}")


def _frame_count(path, key, a, n):
    if a.shape[0] != n:
        raise MotionError(f"{path}: key {key!r} has {a.shape[0]} frames, 'poses' has {n}")


def _fps(f: _Npz, *keys) -> float:
    for k in keys:
        if k in f:
            v = f.number(k)
            if not (MIN_FRAME_RATE <= v <= MAX_FRAME_RATE):
                raise MotionError(
                    f"{f.path}: key {k!r} is {v}; a frame rate must lie in [{MIN_FRAME_RATE:g}, {MAX_FRAME_RATE:g}]"
                )
            return float(v)
    raise MotionError(f"{f.path}: missing key {keys[0]!r} (the frame rate; has {sorted(f.keys)})")


def load_amass(path) -> Motion:
    """An AMASS ``.npz``: the SMPL+H release (``poses`` [N, 156], ``trans``, ``betas``,
    ``mocap_framerate``, ``gender``; ``dmpls`` ignored) or the SMPL-X release (``poses`` [N, 165]
    or ``root_orient``/``pose_body``/``pose_hand``/``pose_jaw``/``pose_eye``; ``mocap_frame_rate``).
    A ``poses`` of width 72 (SMPL, 24 joints) is accepted too. The world is z-up."""
    f = _Npz(path)
    try:
        return _amass(f)
    finally:
        f.close()


def _amass(f: _Npz) -> Motion:
    p = f.path
    if "poses" in f:
        poses = f.real("poses", "[frames, 156 | 165 | 72]")
        if poses.ndim != 2 or poses.shape[1] not in (156, 165, 72):
            raise MotionError(
                f"{p}: key 'poses' has shape {poses.shape}; expected [frames, 156] (SMPL+H, 52 joints), "
                f"[frames, 165] (SMPL-X, 55 joints) or [frames, 72] (SMPL, 24 joints)"
            )
    elif "root_orient" in f or "pose_body" in f:
        parts = [("root_orient", 3), ("pose_body", 63), ("pose_jaw", 3), ("pose_eye", 6), ("pose_hand", 90)]
        arrays = {}
        for k, w in parts:
            a = f.real(k, f"[frames, {w}]", required=k in ("root_orient", "pose_body"))
            if a is None:
                continue
            if a.ndim != 2 or a.shape[1] != w:
                raise MotionError(f"{p}: key {k!r} has shape {a.shape}; expected [frames, {w}]")
            arrays[k] = a
        n = arrays["root_orient"].shape[0]
        for k, a in arrays.items():
            _frame_count(p, k, a, n)
        z = lambda w: np.zeros((n, w))  # noqa: E731
        poses = np.concatenate(
            [arrays["root_orient"], arrays["pose_body"], arrays.get("pose_jaw", z(3)),
             arrays.get("pose_eye", z(6)), arrays.get("pose_hand", z(90))], axis=1)
    else:
        raise MotionError(f"{p}: missing key 'poses' (or 'root_orient' + 'pose_body'); has {sorted(f.keys)}")
    n = poses.shape[0]
    if n < 1:
        raise MotionError(f"{p}: key 'poses' has no frames")
    trans = f.real("trans", "[frames, 3]")
    if trans.shape != (n, 3):
        raise MotionError(f"{p}: key 'trans' has shape {trans.shape}; expected ({n}, 3)")
    fps = _fps(f, "mocap_framerate", "mocap_frame_rate")
    betas = f.real("betas", "[num_betas]", required=False)
    if betas is None:
        betas = np.zeros(0)
    if betas.ndim == 2 and betas.shape[0] >= 1:  # some exports keep per-frame betas: the first row
        betas = betas[0]
    if betas.ndim != 1:
        raise MotionError(f"{p}: key 'betas' has shape {betas.shape}; expected [num_betas]")
    nb = f.number("num_betas", required=False)
    if nb is not None:
        if not (float(nb).is_integer() and 0 <= nb <= betas.size):
            raise MotionError(f"{p}: key 'num_betas' is {nb}; 'betas' has {betas.size} values")
        betas = betas[: int(nb)]
    layout = _BY_JOINTS[poses.shape[1] // 3]
    return _made(p, poses.reshape(n, -1, 3), trans, fps, betas, f.text("gender", "neutral"), layout, "z")


def _made(path, poses, trans, fps, betas, gender, layout, up) -> Motion:
    try:
        return Motion(poses=poses, trans=trans, fps=fps, betas=betas, gender=str(gender).lower(),
                      layout=layout, up=up, source=str(path))
    except MotionError:
        raise
    except (ValueError, TypeError, OverflowError) as e:
        raise MotionError(f"{path}: {e}") from None


_SMPL_VERSIONS = {0: "smpl", 1: "smplh", 2: "smplx"}
_GENDERS = {0: "neutral", 1: "male", 2: "female"}


def load_smpl(path) -> Motion:
    """A Meshcapade ``.smpl`` file (an npz: ``codecVersion``, ``smplVersion`` 0 SMPL / 1 SMPL+H /
    2 SMPL-X, ``gender``, ``shapeParameters``, ``frameCount``, ``frameRate``, ``bodyTranslation``
    [F, 3], ``bodyPose`` [F, 22 or 24, 3], ``headPose`` [F, 3, 3], ``leftHandPose`` /
    ``rightHandPose`` [F, 15, 3]). Read with numpy (no smplcodec). The world is y-up."""
    f = _Npz(path)
    try:
        return _smpl(f)
    finally:
        f.close()


def _smpl(f: _Npz) -> Motion:
    p = f.path
    version = f.number("smplVersion")
    if version not in _SMPL_VERSIONS:
        raise MotionError(f"{p}: key 'smplVersion' is {version}; expected 0 (SMPL), 1 (SMPL+H) or 2 (SMPL-X)")
    layout = _SMPL_VERSIONS[int(version)]
    codec = f.number("codecVersion", required=False)
    if codec is not None and codec != 1:
        raise MotionError(f"{p}: key 'codecVersion' is {codec}; this reader knows version 1")
    body = f.real("bodyPose", "[frames, 22 | 24, 3]")
    if body.ndim != 3 or body.shape[1] not in (22, 24) or body.shape[2] != 3:
        raise MotionError(f"{p}: key 'bodyPose' has shape {body.shape}; expected [frames, 22 or 24, 3]")
    n = body.shape[0]
    if n < 1:
        raise MotionError(f"{p}: key 'bodyPose' has no frames")
    count = f.number("frameCount", required=False)
    if count is not None and count != n:
        raise MotionError(f"{p}: key 'frameCount' is {count} but 'bodyPose' has {n} frames")
    trans = f.real("bodyTranslation", "[frames, 3]", required=False)
    trans = np.zeros((n, 3)) if trans is None else trans
    if trans.shape != (n, 3):
        raise MotionError(f"{p}: key 'bodyTranslation' has shape {trans.shape}; expected ({n}, 3)")
    fps = _fps(f, "frameRate")

    def part(key, joints):
        a = f.real(key, f"[frames, {joints}, 3]", required=False)
        if a is None:
            return np.zeros((n, joints, 3))
        if a.shape != (n, joints, 3):
            raise MotionError(f"{p}: key {key!r} has shape {a.shape}; expected ({n}, {joints}, 3)")
        return a

    if layout == "smpl":
        poses = body if body.shape[1] == 24 else np.concatenate([body, np.zeros((n, 2, 3))], axis=1)
    else:
        hands = [part("leftHandPose", 15), part("rightHandPose", 15)]
        head = [part("headPose", 3)] if layout == "smplx" else []
        poses = np.concatenate([body[:, :22]] + head + hands, axis=1)
    betas = f.real("shapeParameters", "[num_betas]", required=False)
    betas = np.zeros(0) if betas is None else betas
    if betas.ndim != 1:
        raise MotionError(f"{p}: key 'shapeParameters' has shape {betas.shape}; expected [num_betas]")
    return _made(p, poses, trans, fps, betas, f.text("gender", "neutral"), layout, "y")


def load(path) -> Motion:
    """A motion file by its content: a ``.smpl`` (has ``smplVersion``) or an AMASS ``.npz``."""
    f = _Npz(path)
    try:
        return _smpl(f) if "smplVersion" in f else _amass(f)
    finally:
        f.close()


# ---------------------------------------------------------------------------------------------
# writing


def save_smpl(path, motion: Motion) -> None:
    """Writes ``motion`` as a Meshcapade ``.smpl`` file (codec version 1), y-up: a z-up motion is
    converted first (:func:`to_up`, about the world origin)."""
    m = to_up(motion, "y")
    n = m.num_frames
    layout = m.layout
    out = {
        "codecVersion": np.array(1, np.int32),
        "smplVersion": np.array({"smpl": 0, "smplh": 1, "smplx": 2}[layout], np.int32),
        "gender": np.array({"neutral": 0, "male": 1, "female": 2}.get(m.gender, 0), np.int32),
        "shapeParameters": m.betas.astype(np.float32),
        "frameCount": np.array(n, np.int32),
        "frameRate": np.array(m.fps, np.float64),
        "bodyTranslation": m.trans,
    }
    if layout == "smpl":
        out["bodyPose"] = m.poses
    else:
        out["bodyPose"] = m.poses[:, :22]
        if layout == "smplx":
            out["headPose"] = m.poses[:, 22:25]
        lh = _LEFT_HAND[layout]
        out["leftHandPose"] = m.poses[:, lh:lh + 15]
        out["rightHandPose"] = m.poses[:, lh + 15:lh + 30]
    _savez(path, out)


def save_amass(path, motion: Motion) -> None:
    """Writes ``motion`` as an AMASS-style ``.npz`` (``poses``, ``trans``, ``betas``, ``gender``,
    the frame rate as ``mocap_framerate``; SMPL-X files also ``mocap_frame_rate``), z-up like
    AMASS: a y-up motion is converted first (:func:`to_up`)."""
    m = to_up(motion, "z")
    out = {
        "poses": m.flat_poses().astype(np.float64),
        "trans": m.trans.astype(np.float64),
        "betas": m.betas.astype(np.float64),
        "gender": np.array(m.gender),
        "mocap_framerate": np.array(m.fps, np.float64),
    }
    if m.layout == "smplx":
        out["mocap_frame_rate"] = out.pop("mocap_framerate")
        out["num_betas"] = np.array(m.betas.size, np.int64)
    _savez(path, out)


def _savez(path, arrays: Dict[str, np.ndarray]) -> None:
    # np.savez appends ".npz" to names without it; write through a file object to keep ".smpl".
    with open(path, "wb") as fh:
        np.savez_compressed(fh, **arrays)


# ---------------------------------------------------------------------------------------------
# joints, betas, axes


def to_joints(motion: Motion, num_joints: int, hands: str = "index") -> Motion:
    """The motion on a skeleton of ``num_joints`` (24 SMPL, 52 SMPL+H, 55 SMPL-X). Shared joints are
    copied; joints the motion lacks are zero; for SMPL's hand joints 22/23 from a 52/55-joint
    motion, ``hands="index"`` takes the index-finger base joints (SMPL+H 22 and 37, SMPL-X 25 and
    40), ``hands="zero"`` leaves them unrotated."""
    if hands not in HAND_MODES:
        raise MotionError(f"hands {hands!r}: expected one of {HAND_MODES}")
    if num_joints == motion.num_joints:
        return motion
    if num_joints not in _BY_JOINTS:
        raise MotionError(
            f"the body has {num_joints} joints and the motion {motion.num_joints} ({motion.layout}); "
            f"joint mapping knows 24 (SMPL), 52 (SMPL+H) and 55 (SMPL-X)"
        )
    target = _BY_JOINTS[num_joints]
    src, n = motion.poses, motion.num_frames
    out = np.zeros((n, num_joints, 3), np.float32)
    out[:, :22] = src[:, :22]
    if target == "smpl":
        if motion.layout != "smpl" and hands == "index":
            out[:, 22] = src[:, _LEFT_HAND[motion.layout]]
            out[:, 23] = src[:, _RIGHT_HAND[motion.layout]]
    else:
        if motion.layout != "smpl":
            a, b = _LEFT_HAND[motion.layout], _LEFT_HAND[target]
            out[:, b:b + 30] = src[:, a:a + 30]
        if target == "smplx" and motion.layout == "smplx":
            out[:, 22:25] = src[:, 22:25]
    return replace(motion, poses=out, layout=target)


def fit_betas(betas, num_betas: int, what: str = "betas") -> np.ndarray:
    """``betas`` made ``num_betas`` long: more are truncated with a warning, fewer zero-padded."""
    b = np.asarray(betas, np.float32).reshape(-1)
    if b.size > num_betas:
        warnings.warn(f"{what}: {b.size} values, the body takes {num_betas}; the rest are dropped", stacklevel=2)
        return b[:num_betas].copy()
    return np.concatenate([b, np.zeros(num_betas - b.size, np.float32)])


def _aa_to_quat(r: np.ndarray) -> np.ndarray:
    """Axis-angle ``[..., 3]`` (f64) to quaternions ``[..., 4]`` (w, x, y, z), as the runtime does (src/body/rotation.rs)."""
    x, y, z = r[..., 0], r[..., 1], r[..., 2]
    theta = np.sqrt(x * x + y * y + z * z)
    q = np.zeros(r.shape[:-1] + (4,))
    nz = theta != 0
    q[..., 0] = 1.0
    th = theta[nz]
    s = np.sin(th / 2)
    q[nz, 0] = np.cos(th / 2)
    for k in range(3):
        q[nz, k + 1] = s * r[nz][..., k] / th
    return q


def _quat_to_aa(q: np.ndarray) -> np.ndarray:
    q = np.where((q[..., 0] < 0)[..., None], -q, q)
    x, y, z = q[..., 1], q[..., 2], q[..., 3]
    s = np.sqrt(x * x + y * y + z * z)
    out = np.zeros(q.shape[:-1] + (3,))
    nz = s != 0
    f = 2 * np.arctan2(s[nz], q[nz, 0]) / s[nz]
    out[nz] = f[:, None] * q[nz, 1:]
    return out


def _quat_mul(a, b):
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], -1)


def to_up(motion: Motion, up: str, pelvis=(0.0, 0.0, 0.0)) -> Motion:
    """The motion in a world with up axis ``up`` (``"y"`` or ``"z"``): the whole world is rotated
    by -90 deg (z-up -> y-up) or +90 deg (y-up -> z-up) about x, so a z-up world's +z becomes +y
    and its +y becomes -z. The root rotation is pre-multiplied; the translation is rotated about
    the rest pelvis joint ``pelvis`` (metres; SMPL poses the root about it), so that every posed
    vertex is rotated exactly: ``trans' = R (pelvis + trans) - pelvis``."""
    if up not in ("y", "z"):
        raise MotionError(f"up axis {up!r}: expected 'y' or 'z'")
    if up == motion.up:
        return motion
    angle = -math.pi / 2 if up == "y" else math.pi / 2
    # The rotation about x by `angle`, written out exactly (no 6e-17 terms).
    R = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]]) if up == "y" else np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
    qr = np.array([math.cos(angle / 2), math.sin(angle / 2), 0.0, 0.0])
    poses = motion.poses.astype(np.float64)
    root = _quat_to_aa(_quat_mul(np.broadcast_to(qr, (motion.num_frames, 4)), _aa_to_quat(poses[:, 0])))
    poses[:, 0] = root
    j0 = np.asarray(pelvis, np.float64)
    trans = (j0 + motion.trans.astype(np.float64)) @ R.T - j0
    return replace(motion, poses=poses.astype(np.float32), trans=trans.astype(np.float32), up=up)


# ---------------------------------------------------------------------------------------------
# interpolation and resampling (exactly the runtime's rule: docs/C_API.md "The game loop", src/body/rotation.rs)


def _check_t(t: float) -> float:
    t = float(t)
    if not (0.0 <= t <= 1.0):
        raise MotionError(f"interpolation parameter t = {t}: must lie in [0, 1]")
    return t


def interpolate_pose(a, b, t) -> np.ndarray:
    """Per-joint slerp of axis-angle poses ``a`` and ``b`` (float32, ``[..., 3 J]`` or ``[..., J, 3]``)
    at ``t`` in [0, 1] (a scalar, or one value per leading row), in f64, rounded to float32: the
    rule of the runtime's ``dsnet_pose_interpolate`` (shortest arc; nlerp above a dot of 0.9995;
    t = 0 / 1 give ``a`` / ``b`` exactly; principal axis-angles when both inputs are within pi,
    else the branch nearest the inputs' lerp, so a pose written continuously past pi stays so)."""
    a = np.asarray(a, np.float32)
    b = np.asarray(b, np.float32)
    if a.shape != b.shape or a.shape[-1] % 3 and a.shape[-1] != 3:
        raise MotionError(f"interpolate_pose: shapes {a.shape} and {b.shape} must be equal, 3 values a joint")
    t = np.asarray(t, np.float64)
    if t.size and (np.any(~(t >= 0)) or np.any(~(t <= 1))):
        raise MotionError(f"interpolate_pose: t must lie in [0, 1], got {t}")
    shape = a.shape
    lead = shape[:-1] if shape[-1] != 3 else shape[:-2]
    A = a.astype(np.float64).reshape(lead + (-1, 3))
    B = b.astype(np.float64).reshape(lead + (-1, 3))
    T = np.broadcast_to(t.reshape(t.shape + (1,) * (A.ndim - 1 - t.ndim)), A.shape[:-1])
    qa, qb = _aa_to_quat(A), _aa_to_quat(B)
    dot = lambda p, q: p[..., 0] * q[..., 0] + p[..., 1] * q[..., 1] + p[..., 2] * q[..., 2] + p[..., 3] * q[..., 3]  # noqa: E731
    qb = np.where((dot(qa, qb) < 0)[..., None], -qb, qb)
    d = np.minimum(dot(qa, qb), 1.0)
    near = d > 0.9995
    Tq = T[..., None]
    lin = (1 - Tq) * qa + Tq * qb
    lin = lin / np.sqrt(dot(lin, lin))[..., None]
    w0 = np.arccos(np.where(near, 0.5, d))
    sw = np.sin(w0)[..., None]
    sl = (np.sin((1 - T) * w0)[..., None] * qa + np.sin(T * w0)[..., None] * qb) / sw
    q = np.where(near[..., None], lin, sl)
    principal = (np.sqrt(np.sum(A * A, -1)) <= math.pi + 1e-6) & (np.sqrt(np.sum(B * B, -1)) <= math.pi + 1e-6)
    out = _nearest_branch(q, (1 - Tq) * A + Tq * B, principal).astype(np.float32).reshape(shape)
    # t == 0 / 1: exact copies
    Tf = np.broadcast_to(t.reshape(t.shape + (1,) * (a.ndim - t.ndim)), shape)
    out = np.where(Tf == 0, a, out)
    out = np.where(Tf == 1, b, out)
    return out


def _nearest_branch(q: np.ndarray, near: np.ndarray, principal: np.ndarray) -> np.ndarray:
    """The axis-angle vectors ``[..., 3]`` of quaternions ``q``: the principal ones where
    ``principal`` (both inputs were within pi, 1e-6 of slack), elsewhere the ones nearest ``near``:
    of ``(theta + 2 pi n) k`` (principal angle theta, unit axis k) the integer n bringing it
    closest, 0 on a tie (within 1e-9 of a turn); the identity is 0 or ``2 pi n`` along ``near``.
    The runtime's rule (src/body/rotation.rs ``interpolate_pose``): a sequence written past pi
    stays on its branch."""
    q = np.where((q[..., 0] < 0)[..., None], -q, q)
    v = q[..., 1:]
    s = np.sqrt(v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1] + v[..., 2] * v[..., 2])
    theta = 2 * np.arctan2(s, q[..., 0])
    nn = np.sqrt(np.sum(near * near, -1))
    safe_s = np.where(s == 0, 1.0, s)
    axis = np.where((s == 0)[..., None], near / np.where(nn == 0, 1.0, nn)[..., None], v / safe_s[..., None])
    theta = np.where(s == 0, 0.0, theta)
    turns = (np.sum(near * axis, -1) - theta) / (2 * math.pi)
    n = np.where(principal | (np.abs(turns) <= 0.5 + 1e-9), 0.0, np.sign(turns) * np.floor(np.abs(turns) + 0.5))
    principal = np.where((s == 0)[..., None], 0.0 * v, (theta / safe_s)[..., None] * v)
    wound = axis * (theta + 2 * math.pi * n)[..., None]
    return np.where((n == 0)[..., None], principal, wound)


def _library_interpolate(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> Optional[np.ndarray]:
    """Rows ``a[k]``, ``b[k]`` interpolated at ``t[k]`` by the runtime itself
    (``dsnet_pose_interpolate``: bit-identical to what ``Character.advance`` feeds its model
    frames; numpy's and the library's ``sin``/``acos`` may differ in the last bit), or None when
    the library is not available (then :func:`interpolate_pose`, within 1 ulp)."""
    import dsnet
    from . import _library

    try:
        _library.load()
    except dsnet.Error:  # not built and DSNET_LIBRARY not set: numpy does it
        return None
    out = np.empty_like(np.asarray(a, np.float32))
    for k in range(len(out)):
        out[k] = dsnet.interpolate_pose(a[k].reshape(-1), b[k].reshape(-1), float(t[k])).reshape(out[k].shape)
    return out


def interpolate_translation(a, b, t) -> np.ndarray:
    """``a + t (b - a)`` in f64, rounded to float32 (t = 0 / 1: exact copies)."""
    a = np.asarray(a, np.float32)
    b = np.asarray(b, np.float32)
    t = np.asarray(t, np.float64)
    T = np.broadcast_to(t.reshape(t.shape + (1,) * (a.ndim - t.ndim)), a.shape)
    A, B = a.astype(np.float64), b.astype(np.float64)
    out = (A + T * (B - A)).astype(np.float32)
    out = np.where(T == 0, a, out)
    return np.where(T == 1, b, out)


def _sample_positions(n_src: int, src_fps: float, dst_fps: float):
    """For each output frame, the source frame index ``i`` and the fraction ``t`` towards ``i + 1``:
    output frame k is at time k / dst_fps, up to the last source frame. Integer rates use exact
    integer arithmetic (so 120 -> 60 Hz is exact decimation: t = 0 for every frame)."""
    if float(src_fps).is_integer() and float(dst_fps).is_integer():
        s, d = int(src_fps), int(dst_fps)
        count = (n_src - 1) * d // s + 1
        num = np.arange(count, dtype=np.int64) * s
        return num // d, (num % d).astype(np.float64) / d
    duration = (n_src - 1) / src_fps
    count = int(math.floor(duration * dst_fps + 1e-9)) + 1
    u = np.arange(count, dtype=np.float64) * (src_fps / dst_fps)
    i = np.minimum(np.floor(u).astype(np.int64), n_src - 1)
    return i, np.clip(u - i, 0.0, 1.0)


def resample(motion: Motion, fps: float) -> Motion:
    """The motion at ``fps`` frames per second: per-joint slerp of the poses and lerp of the
    translations between the two nearest source frames (:func:`interpolate_pose`). Output frame k
    is at k / fps seconds, up to the last source frame; 120 -> 60 Hz keeps every second frame
    exactly."""
    if not (MIN_FRAME_RATE <= fps <= MAX_FRAME_RATE):
        raise MotionError(f"frame rate {fps}: must lie in [{MIN_FRAME_RATE:g}, {MAX_FRAME_RATE:g}]")
    if fps == motion.fps:
        return motion
    i, t = _sample_positions(motion.num_frames, motion.fps, fps)
    j = np.minimum(i + 1, motion.num_frames - 1)
    poses = _library_interpolate(motion.poses[i], motion.poses[j], t)
    if poses is None:
        poses = interpolate_pose(motion.poses[i], motion.poses[j], t)
    trans = interpolate_translation(motion.trans[i], motion.trans[j], t)
    return replace(motion, poses=poses, trans=trans, fps=float(fps))
