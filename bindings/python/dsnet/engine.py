"""Engine meshes and output frames (docs/C_API.md, "Engine meshes and output frames").

- :class:`VertexRemap`: an engine mesh's vertices (split at UV seams and hard edges) as copies
  of the model's; immutable, shareable between threads and characters.
- ``Character.vertices_remapped(remap)``, ``.normals_remapped(remap)``,
  ``.dynamic_offsets_remapped(remap)``: outputs in the engine's vertex order, ``(E, 3)``.
- ``Character.write_vertex_buffer(out, stride=..., ...)``: positions (and normals) straight into
  an interleaved engine vertex buffer (any byte offsets, f32 or f16, an output frame, optional
  remap); ``Character.vertex_buffer(...)`` makes a new one.
- Frames ``"smpl"`` (y up, right-handed, metres), ``"unity"`` (y up, left-handed, metres:
  x -> -x) and ``"unreal"`` (z up, left-handed, centimetres: X = 100 z, Y = -100 x, Z = 100 y):
  :func:`convert_points`, :func:`convert_directions`, :func:`convert_transforms`,
  :func:`flips_winding`, :func:`fix_winding`, :func:`faces_in_frame`, and the root transform
  helpers :func:`root_from_engine` / :func:`root_to_engine`.

The library is loaded on first use, as for :class:`dsnet.Model`.
"""

from __future__ import annotations

import ctypes
import threading
from ctypes import POINTER, c_float, c_int, c_size_t, c_uint8, c_uint32, c_void_p

from ._library import Error

__all__ = [
    "FRAMES",
    "VERTEX_FORMATS",
    "VertexRemap",
    "convert_points",
    "convert_directions",
    "convert_transforms",
    "flips_winding",
    "fix_winding",
    "faces_in_frame",
    "root_from_engine",
    "root_to_engine",
]

#: ``dsnet_output_frame`` values by name.
FRAMES = {"smpl": 0, "unity": 1, "unreal": 2}

#: ``dsnet_vertex_format`` values by name (``None``: the attribute is not written).
VERTEX_FORMATS = {None: 0, "none": 0, "f32": 1, "f16": 2}


class VertexLayout(ctypes.Structure):
    """``dsnet_vertex_layout``."""

    _fields_ = [
        ("struct_size", c_size_t),
        ("stride", c_size_t),
        ("position_offset", c_size_t),
        ("normal_offset", c_size_t),
        ("position_format", c_int),
        ("normal_format", c_int),
        ("frame", c_int),
        ("reserved0", c_int),
    ]


_f32p = POINTER(c_float)
_u32p = POINTER(c_uint32)
_status = c_int

_SIGNATURES = {
    "dsnet_vertex_layout_default": (VertexLayout, []),
    "dsnet_vertex_remap_new": (_status, [c_void_p, _u32p, c_size_t, POINTER(c_void_p)]),
    "dsnet_vertex_remap_free": (None, [c_void_p]),
    "dsnet_vertex_remap_num_vertices": (c_size_t, [c_void_p]),
    "dsnet_character_get_vertices_remapped": (_status, [c_void_p, c_void_p, _f32p, c_size_t]),
    "dsnet_character_get_normals_remapped": (_status, [c_void_p, c_void_p, _f32p, c_size_t]),
    "dsnet_character_get_dynamic_offsets_remapped": (_status, [c_void_p, c_void_p, _f32p, c_size_t]),
    "dsnet_character_write_vertex_buffer": (
        _status,
        [c_void_p, POINTER(VertexLayout), c_void_p, POINTER(c_uint8), c_size_t],
    ),
    "dsnet_output_frame_convert_points": (_status, [c_int, _f32p, c_size_t, _f32p, c_size_t]),
    "dsnet_output_frame_convert_directions": (_status, [c_int, _f32p, c_size_t, _f32p, c_size_t]),
    "dsnet_output_frame_convert_transforms": (_status, [c_int, _f32p, c_size_t, _f32p, c_size_t]),
    "dsnet_output_frame_flips_winding": (c_int, [c_int]),
    "dsnet_output_frame_fix_winding": (_status, [c_int, _u32p, c_size_t]),
    "dsnet_model_faces_in_frame": (_status, [c_void_p, c_int, _u32p, c_size_t]),
    "dsnet_root_from_engine": (_status, [c_int, _f32p, _f32p, _f32p, _f32p, _f32p]),
    "dsnet_root_from_engine_quaternion": (_status, [c_int, _f32p, _f32p, _f32p, _f32p, _f32p]),
    "dsnet_root_to_engine": (_status, [c_int, _f32p, _f32p, _f32p, _f32p, _f32p]),
}

_bind_lock = threading.Lock()
_bound = set()


def _lib(lib=None):
    """The library (loaded on first use) with this module's signatures set."""
    from . import _library

    lib = lib or _library.load()
    with _bind_lock:
        if id(lib) not in _bound:
            missing = [n for n in _SIGNATURES if not hasattr(lib, n)]
            if missing:
                raise Error("LIBRARY_NOT_FOUND", f"the loaded libdsnet lacks {', '.join(missing)}")
            for name, (restype, argtypes) in _SIGNATURES.items():
                f = getattr(lib, name)
                f.restype, f.argtypes = restype, argtypes
            _bound.add(id(lib))
    return lib


def _check(lib, code: int) -> None:
    from . import _library

    _library.check(lib, code)


def _np():
    import numpy

    return numpy


def _f32(values, what: str):
    from ._format import real_array

    np = _np()
    return np.ascontiguousarray(real_array(values, what).astype(np.float32).reshape(-1))


def _ptr(a, ctype=c_float):
    return a.ctypes.data_as(POINTER(ctype))


def _frame(frame) -> int:
    key = frame.lower() if isinstance(frame, str) else frame
    if key not in FRAMES:
        raise ValueError(f"frame must be one of {sorted(FRAMES)}, not {frame!r}")
    return FRAMES[key]


def _format(value, what: str) -> int:
    key = value.lower() if isinstance(value, str) else value
    if key not in VERTEX_FORMATS:
        raise ValueError(f"{what} must be one of 'f32', 'f16' or None, not {value!r}")
    return VERTEX_FORMATS[key]


class VertexRemap:
    """The map engine vertex -> model vertex of an engine mesh of ``model``: ``indices[e]`` is the
    model vertex engine vertex ``e`` copies (each ``< model.num_vertices``, at least one).
    Immutable: share it between threads and characters. ``close()`` releases it (also on
    collection or leaving a ``with`` block)."""

    def __init__(self, model, indices):
        np = _np()
        from ._format import real_array

        a = real_array(indices, "indices")
        if a.dtype.kind == "f" and not np.all(np.mod(a, 1) == 0):
            raise TypeError("indices: expected integer vertex indices")
        if a.size and (a.min() < 0 or a.max() > np.iinfo(np.uint32).max):
            raise Error("INVALID_ARGUMENT", f"indices: values must lie in 0..{model.num_vertices}", 2)
        idx = np.ascontiguousarray(a.astype(np.uint32).reshape(-1))
        self._lib = _lib(model._lib)
        self._handle = None
        handle = c_void_p()
        _check(self._lib, self._lib.dsnet_vertex_remap_new(model._handle, _ptr(idx, c_uint32), idx.size, ctypes.byref(handle)))
        self._handle = handle
        self.num_vertices = int(idx.size)
        self.num_model_vertices = model.num_vertices
        self.indices = idx.astype(np.int64)
        self.indices.setflags(write=False)

    def _require(self):
        if self._handle is None:
            raise Error("INVALID_ARGUMENT", "vertex remap is closed", 2)
        return self._handle

    def close(self) -> None:
        handle, self._handle = self._handle, None
        if handle is not None and handle.value is not None:
            self._lib.dsnet_vertex_remap_free(handle)

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __len__(self) -> int:
        return self.num_vertices

    def __repr__(self) -> str:
        return f"dsnet.VertexRemap(num_vertices={self.num_vertices}, num_model_vertices={self.num_model_vertices})"


class CharacterEngineMixin:
    """The engine-mesh methods of :class:`dsnet.Character` (which supplies ``_call``, ``_lib``
    and ``_v``)."""

    def _remapped(self, name: str, remap: VertexRemap):
        np = _np()
        _lib(self._lib)  # this module's signatures
        handle = remap._require()
        out = np.empty((remap.num_vertices, 3), dtype=np.float32)
        self._call(name, handle, _ptr(out), out.size)
        return out

    def vertices_remapped(self, remap: VertexRemap):
        """Posed vertices of the last step in the engine's vertex order, ``(E, 3)`` float32."""
        return self._remapped("dsnet_character_get_vertices_remapped", remap)

    def normals_remapped(self, remap: VertexRemap):
        """The model mesh's normals of the last step in the engine's vertex order, ``(E, 3)``
        (the copies of a vertex share its normal: smooth across seams)."""
        return self._remapped("dsnet_character_get_normals_remapped", remap)

    def dynamic_offsets_remapped(self, remap: VertexRemap):
        """Dynamic offsets of the last step in the engine's vertex order, ``(E, 3)`` float32."""
        return self._remapped("dsnet_character_get_dynamic_offsets_remapped", remap)

    def write_vertex_buffer(
        self,
        out,
        *,
        stride: int,
        position_offset: int = 0,
        position_format="f32",
        normal_offset: int = 0,
        normal_format=None,
        frame="smpl",
        remap: VertexRemap = None,
    ):
        """Writes the last step's positions (and normals, if ``normal_format`` is ``"f32"`` or
        ``"f16"``) into ``out``, a writable C-contiguous buffer (numpy array, bytearray) of at
        least ``E * stride`` bytes, vertex ``e`` at byte ``e * stride``, each attribute at its
        byte offset, in ``frame``; bytes the layout does not name are left alone. Returns ``out``."""
        np = _np()
        lib = _lib(self._lib)
        layout = lib.dsnet_vertex_layout_default()
        layout.stride = stride
        layout.position_offset = position_offset
        layout.position_format = _format(position_format, "position_format")
        layout.normal_offset = normal_offset
        layout.normal_format = _format(normal_format, "normal_format")
        layout.frame = _frame(frame)
        view = np.frombuffer(out, dtype=np.uint8) if not isinstance(out, np.ndarray) else out.reshape(-1).view(np.uint8)
        if not view.flags.c_contiguous or not view.flags.writeable:
            raise TypeError("out: expected a writable C-contiguous buffer")
        r = remap._require() if remap is not None else None
        self._call("dsnet_character_write_vertex_buffer", ctypes.byref(layout), r, _ptr(view, c_uint8), view.size)
        return out

    def vertex_buffer(self, *, stride: int, remap: VertexRemap = None, **layout):
        """A new ``(E, stride)`` uint8 array (zeros where the layout writes nothing) filled by
        :meth:`write_vertex_buffer` with the same keyword arguments."""
        np = _np()
        e = remap.num_vertices if remap is not None else self._v
        out = np.zeros((e, stride), dtype=np.uint8)
        return self.write_vertex_buffer(out, stride=stride, remap=remap, **layout)


def _convert(name: str, values, width: int, frame, shape):
    np = _np()
    lib = _lib()
    a = _f32(values, "values")
    if a.size % width:
        raise Error("WRONG_LENGTH", f"values: {a.size} values, not whole rows of {width}", 3)
    out = np.empty(a.size, dtype=np.float32)
    _check(lib, getattr(lib, name)(_frame(frame), _ptr(a), a.size, _ptr(out), out.size))
    return out.reshape(shape(a.size // width))


def convert_points(points, frame):
    """Points ``(N, 3)`` (SMPL frame, metres) in ``frame``'s axes and units, ``(N, 3)`` float32."""
    return _convert("dsnet_output_frame_convert_points", points, 3, frame, lambda n: (n, 3))


def convert_directions(directions, frame):
    """Directions (normals) ``(N, 3)`` in ``frame``'s axes (mirrored, not scaled)."""
    return _convert("dsnet_output_frame_convert_directions", directions, 3, frame, lambda n: (n, 3))


def convert_transforms(transforms, frame):
    """Row-major 4x4 transforms ``(N, 4, 4)`` (skinning transforms) as ``C T C^-1`` in ``frame``."""
    return _convert("dsnet_output_frame_convert_transforms", transforms, 16, frame, lambda n: (n, 4, 4))


def flips_winding(frame) -> bool:
    """True when ``frame`` has the other handedness than SMPL (the triangles' winding reverses)."""
    return _lib().dsnet_output_frame_flips_winding(_frame(frame)) == 1


def fix_winding(faces, frame):
    """Triangles ``(F, 3)`` (counter-clockwise in SMPL's frame) in ``frame``'s winding, a new
    ``(F, 3)`` int32 array: ``(a, b, c) -> (a, c, b)`` when the frame flips handedness."""
    np = _np()
    lib = _lib()
    f = np.ascontiguousarray(np.asarray(faces).astype(np.uint32).reshape(-1))
    _check(lib, lib.dsnet_output_frame_fix_winding(_frame(frame), _ptr(f, c_uint32), f.size))
    return f.reshape(-1, 3).astype(np.int32)


def faces_in_frame(model, frame):
    """The model's faces in ``frame``'s winding, ``(F, 3)`` int32."""
    np = _np()
    lib = _lib(model._lib)
    out = np.empty((model.num_faces, 3), dtype=np.uint32)
    _check(lib, lib.dsnet_model_faces_in_frame(model._handle, _frame(frame), _ptr(out, c_uint32), out.size))
    return out.astype(np.int32)


def _vec(values, n: int, what: str):
    a = _f32(values, what)
    if a.size != n:
        raise Error("WRONG_LENGTH", f"{what}: expected {n} values, got {a.size}", 3)
    return a


def root_from_engine(frame, rotation, position, rest_root):
    """An engine root transform as SMPL's root pose triple and translation, for ``Character.step``.

    ``rotation`` is the pelvis's world orientation relative to the rest pose in ``frame``'s axes:
    a ``(3, 3)`` matrix acting on column vectors, or a quaternion ``(x, y, z, w)``; ``position``
    the pelvis's world position in ``frame``'s units; ``rest_root`` the character's rest root
    joint (``ch.rest_joints[0]``). Returns ``(root_pose, transl)``, ``(3,)`` float32 each: put
    ``root_pose`` in ``pose[0:3]``."""
    np = _np()
    lib = _lib()
    from ._format import real_array

    shape = real_array(rotation, "rotation").shape
    if shape not in ((3, 3), (9,), (4,)):
        raise Error("WRONG_LENGTH", f"rotation: expected a (3, 3) matrix or a quaternion (x, y, z, w), got shape {shape}", 3)
    r = _f32(rotation, "rotation")
    p = _vec(position, 3, "position")
    j = _vec(rest_root, 3, "rest_root")
    root, transl = np.empty(3, np.float32), np.empty(3, np.float32)
    if r.size == 9:
        call = lib.dsnet_root_from_engine
    elif r.size == 4:
        call = lib.dsnet_root_from_engine_quaternion
    else:
        raise Error("WRONG_LENGTH", f"rotation: expected a 3x3 matrix (9 values) or a quaternion (4), got {r.size}", 3)
    _check(lib, call(_frame(frame), _ptr(r), _ptr(p), _ptr(j), _ptr(root), _ptr(transl)))
    return root, transl


def root_to_engine(frame, root_pose, transl, rest_root):
    """The inverse of :func:`root_from_engine`: ``(rotation (3, 3), position (3,))`` in ``frame``
    of SMPL's root pose triple and translation for a character of rest root joint ``rest_root``."""
    np = _np()
    lib = _lib()
    a = _vec(root_pose, 3, "root_pose")
    t = _vec(transl, 3, "transl")
    j = _vec(rest_root, 3, "rest_root")
    rot, pos = np.empty(9, np.float32), np.empty(3, np.float32)
    _check(lib, lib.dsnet_root_to_engine(_frame(frame), _ptr(a), _ptr(t), _ptr(j), _ptr(rot), _ptr(pos)))
    return rot.reshape(3, 3), pos
