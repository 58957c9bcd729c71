"""libdsnet Python package: converters and exporters for libdsnet's file formats, and a ctypes
binding to the runtime library.

The converters (``dsnet.convert``) and exporters (``dsnet.export``) are pure Python. The binding
(:class:`Model`, :class:`Character`) calls ``libdsnet`` through ctypes; the library is loaded when
the first model is made (from ``$DSNET_LIBRARY``, else the repository's ``target/release`` then
``target/debug``), so importing ``dsnet`` never needs it::

    import dsnet
    model = dsnet.Model()                       # the embedded demo body; or body="x.body.safetensors"
    model = dsnet.Model(dynamics="demo")        # ... with the embedded demo dynamics (or a file)
    ch = model.character(betas)                 # up to model.num_betas values, the rest zero
    verts = ch.step(pose, transl)               # pose: num_joints * 3 axis-angle values -> (V, 3)
    ch.joints, ch.rest_offsets, ch.skinning_transforms, ch.normals   # of the last step
    ch.dynamic_offsets                          # the dynamic part of ch.rest_offsets
    joints, weights = model.skinning_weights()  # (V, K) each, for GPU skinning; or _sparse()
    blob = ch.save_state(); ch.restore_state(blob)
    verts = model.step_batch([ch1, ch2], poses, transls)   # (B, V, 3); dsnet.BatchError if some fail
    net = dsnet.Network("raw.dsnet.safetensors"); ys = net.run(xs)   # raw-input files
    remap = dsnet.VertexRemap(model, engine_to_model); ch.vertices_remapped(remap)   # dsnet.engine

Every failure the library reports raises :class:`dsnet.Error`, whose ``status`` is the status name
(e.g. ``"WRONG_LENGTH"``) and whose ``message`` is the library's. Arrays in are any real (float or
integer) array-like of the right size (converted to contiguous float32, flattened); an array of
any other dtype (complex, bool, strings, objects, datetimes) raises TypeError naming the argument
instead of being cast. Arrays out are new numpy arrays.
A model may be shared by threads; a character is used by one thread at a time (calls on one
character from several threads are serialized by a lock).
"""

from __future__ import annotations

import ctypes
import os
import threading
from typing import List, Optional, Union

from ._library import Error
from . import engine
from .engine import CharacterEngineMixin as _CharacterEngineMixin, VertexRemap

__version__ = "0.1.0"

__all__ = ["Error", "BatchError", "Model", "Character", "Network", "library_version", "DEMO_DYNAMICS", "__version__"]
__all__ += ["VertexRemap", "engine"]  # engine meshes and output frames (dsnet.engine)

#: Names of the embedded demo dynamics models (``Model(dynamics=...)`` with ``body=None``).
DEMO_DYNAMICS = ("demo", "demo-z8", "demo-z100")

PathLike = Union[str, "os.PathLike[str]"]


def _np():
    import numpy

    return numpy


class BatchError(Error):
    """Raised by :meth:`Model.step_batch` when some characters were refused (a NaN pose, a
    character of another model) while **the others were stepped**. ``status`` is
    ``"BATCH_PARTIAL"``; the message lists the refused characters.

    Attributes:
        statuses: one status name per character, ``"OK"`` for the stepped ones.
        errors: ``{index: dsnet.Error}`` for the refused characters (their state is unchanged).
        vertices: ``(B, V, 3)`` float32, the stepped characters' vertices; the rows of refused
            characters are NaN.
        stepped: how many characters were stepped.
    """

    def __init__(self, message: str, code: int, statuses, errors, vertices, stepped: int):
        super().__init__("BATCH_PARTIAL", message, code)
        self.statuses = statuses
        self.errors = errors
        self.vertices = vertices
        self.stepped = stepped


def _real(values, what: str):
    """``values`` as a numpy array of a real dtype (float or integer), unconverted; TypeError
    naming ``what`` for complex, bool, string, object, datetime or structured arrays (numpy would
    cast some of them silently, e.g. complex to its real part) and for ragged lists."""
    from ._format import real_array

    return real_array(values, what)


def _f32(values, what: str):
    """``values`` as a contiguous, flat float32 array (``what`` names it in errors; a non-real
    dtype is a TypeError, see :func:`_real`). The caller keeps it alive while the library reads
    it."""
    np = _np()
    return np.ascontiguousarray(_real(values, what).astype(np.float32).reshape(-1))


def _ptr(a, ctype=ctypes.c_float):
    return a.ctypes.data_as(ctypes.POINTER(ctype))


def library_version() -> str:
    """The version of the loaded libdsnet (loads it if needed)."""
    from . import _library

    return _library.load().dsnet_version().decode()


def _bytes_like(x) -> bool:
    return isinstance(x, (bytes, bytearray, memoryview))


def _read_bytes(source) -> bytes:
    """The bytes of a bytes-like object or of the file a path names."""
    if _bytes_like(source):
        return bytes(source)
    with open(os.fspath(source), "rb") as f:
        return f.read()


def _choice(table: dict, value, what: str) -> int:
    """The C enumerator ``table[value]``, or ValueError naming ``what`` and the choices."""
    key = value.lower() if isinstance(value, str) else value
    if key not in table:
        raise ValueError(f"{what} must be one of {sorted(table)}, not {value!r}")
    return table[key]


def _params(
    lib,
    isa: str = "auto",
    pose_blend_shapes: str = "as_stored",
    dense_weights: str = "as_stored",
    decoder_compute: str = "f32",
    threads: int = 0,
    playback=None,
    parallel_step: bool = False,
):
    from . import _library

    params = lib.dsnet_model_default_params()
    for name, value in (playback or {}).items():
        if value is None:
            continue
        if name == "max_steps_per_advance":
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < 2**32:
                raise ValueError(f"max_steps_per_advance must be an int, not {value!r}")
            params.max_steps_per_advance = value
        elif name == "vertex_weights":
            w = _f32(value, "vertex_weights")
            params.vertex_weights = _ptr(w)
            params.vertex_weights_len = w.size
            params._keep = w  # alive until the load call copied it
        else:
            setattr(params, name, float(value))
    params.isa = _choice(_library.ISA, isa, "isa")
    params.pose_blend_shapes = _choice(_library.WEIGHT_STORAGE, pose_blend_shapes, "pose_blend_shapes")
    params.dense_weights = _choice(_library.WEIGHT_STORAGE, dense_weights, "dense_weights")
    params.decoder_compute = _choice(_library.DECODER_COMPUTE, decoder_compute, "decoder_compute")
    if isinstance(threads, bool) or not isinstance(threads, int) or not 0 <= threads < 2**32:
        raise ValueError(f"threads must be an int from 0 to 2**32 - 1, not {threads!r}")
    params.threads = threads
    if not isinstance(parallel_step, bool):
        raise ValueError(f"parallel_step must be a bool, not {parallel_step!r}")
    params.parallel_step = int(parallel_step)
    return params


def _name_of(table: dict, code: int) -> str:
    for name, value in table.items():
        if value == code:
            return name
    return f"unknown({code})"


class _Closing:
    """Calls ``close()`` (which each subclass defines) when the object is collected or leaves a
    ``with`` block."""

    def __del__(self):
        try:
            self.close()
        except Exception:  # interpreter shutdown: the library may be gone
            pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def interpolate_pose(a, b, t):
    """Per-joint shortest-arc slerp of two poses (axis-angle, ``3 J`` values) at ``t`` in 0..1,
    the resampling :meth:`Character.advance` uses (``dsnet_pose_interpolate``); float32. The
    result keeps the inputs' axis-angle convention (principal when both are within pi, else
    the branch nearest their lerp)."""
    from . import _library

    lib = _library.load()
    pa = _f32(a, "a")
    pb = _f32(b, "b")
    out = _np().empty(pa.size, dtype=_np().float32)
    _library.check(lib, lib.dsnet_pose_interpolate(_ptr(pa), _ptr(pb), pa.size, float(t), _ptr(out), out.size))
    return out


class Model(_Closing):
    """A loaded body model and optional dynamics (immutable, shareable between threads and
    characters).

    Args:
        body: path of a ``*.body.safetensors`` file, or its bytes, or ``None`` for the embedded
            demo body.
        dynamics: ``None`` (plain SMPL), path of a ``*.dsnet.safetensors`` file made for the body
            (or its bytes), or ``"demo"`` / ``"demo-z100"``: the embedded demo dynamics (with the
            demo body, ``body=None``).
        isa: kernel level, ``"auto"`` (default: ``$DSNET_ISA``, else the best the CPU has),
            ``"scalar"``, ``"avx2"``, ``"avx512"`` or ``"neon"``.
        pose_blend_shapes: in-memory storage of the pose blend shapes, ``"as_stored"`` (default:
            the file's dtype), ``"f32"``, ``"f16"``, ``"bf16"`` (16-bit halves the bytes the
            memory-bound product reads; arithmetic stays f32) or ``"int8"`` (a quarter: symmetric
            int8 with one scale per output coordinate, dequantized in registers).
        dense_weights: in-memory storage of the dynamics' dense weight matrices, as above
            (``"int8"`` excepted: refused).
        decoder_compute: arithmetic of the decoder's Chebyshev convolutions, ``"f32"`` (default)
            or ``"bf16"`` (bf16 activations and weights, f32 accumulation; faster, less precise).
        threads: worker threads for :meth:`step_batch` (0 or 1: the calling thread; default 0).
        parallel_step: with ``threads`` > 1, a single character's frame uses the workers too (a
            hero character's latency; bit-identical results; default False).
        max_steps_per_advance: most model frames one :meth:`Character.advance` runs (default 4).
        startup_ramp_seconds: blend the dynamic offsets in over this many seconds after a start,
            reset or teleport (default 0: the exact model).
        teleport_distance: metres per model frame above which a translation jump is a teleport
            (default 0.5; 0 turns detection off).
        transition_seconds: duration of gain changes and dynamics on/off fades (default 0.1).
        vertex_weights: ``V`` weights in 0..1 multiplying every character's dynamic offsets.

    :attr:`params` reports the options the model was loaded with (``isa`` resolved to the level in
    use) and :attr:`pose_blend_shapes_storage` what the pose blend shapes are held as.
    """

    def __init__(
        self,
        body=None,
        dynamics=None,
        *,
        isa: str = "auto",
        pose_blend_shapes: str = "as_stored",
        dense_weights: str = "as_stored",
        decoder_compute: str = "f32",
        threads: int = 0,
        parallel_step: bool = False,
        max_steps_per_advance=None,
        startup_ramp_seconds=None,
        teleport_distance=None,
        transition_seconds=None,
        vertex_weights=None,
    ):
        from . import _library

        self._handle = None
        self._batch = None
        self._batch_lock = threading.Lock()
        lib = _library.load()
        self._lib = lib
        playback = {
            "max_steps_per_advance": max_steps_per_advance,
            "startup_ramp_seconds": startup_ramp_seconds,
            "teleport_distance": teleport_distance,
            "transition_seconds": transition_seconds,
            "vertex_weights": vertex_weights,
        }
        params = _params(
            lib, isa, pose_blend_shapes, dense_weights, decoder_compute, threads, playback, parallel_step
        )
        handle = ctypes.c_void_p()
        if isinstance(dynamics, str) and dynamics in DEMO_DYNAMICS:
            if body is not None:
                raise Error(
                    "INVALID_ARGUMENT",
                    f"the demo dynamics {dynamics!r} fit the embedded demo body only: pass body=None",
                    2,
                )
            status = lib.dsnet_model_load_demo(dynamics.encode(), params, ctypes.byref(handle))
        elif _bytes_like(body) or _bytes_like(dynamics):
            np = _np()
            b = None if body is None else np.frombuffer(_read_bytes(body), dtype=np.uint8)
            d = None if dynamics is None else np.frombuffer(_read_bytes(dynamics), dtype=np.uint8)
            status = lib.dsnet_model_load_with_dynamics_from_memory(
                None if b is None else _ptr(b, ctypes.c_uint8),
                0 if b is None else b.size,
                None if d is None else _ptr(d, ctypes.c_uint8),
                0 if d is None else d.size,
                params,
                ctypes.byref(handle),
            )
        else:
            path = None if body is None else os.fsencode(os.fspath(body))
            dyn = None if dynamics is None else os.fsencode(os.fspath(dynamics))
            status = lib.dsnet_model_load_with_dynamics(path, dyn, params, ctypes.byref(handle))
        _library.check(lib, status)
        self._handle = handle
        self.num_vertices: int = lib.dsnet_model_num_vertices(handle)
        """Number of vertices V."""
        self.num_joints: int = lib.dsnet_model_num_joints(handle)
        """Number of joints J (a pose has 3 J values)."""
        self.num_betas: int = lib.dsnet_model_num_betas(handle)
        """Number of shape coefficients a character takes (betas, then expression coefficients)."""
        self.num_faces: int = lib.dsnet_model_num_faces(handle)
        """Number of triangles F."""
        self.has_dynamics: bool = bool(lib.dsnet_model_has_dynamics(handle))
        """True when characters get dynamic offsets."""
        self.feature_width: int = lib.dsnet_model_feature_width(handle)
        """Width of the dynamics' input features per frame (0 without dynamics)."""
        self.latent_width: int = lib.dsnet_model_latent_width(handle)
        """Width of the dynamics' latent per frame (0 without dynamics)."""
        self.frame_rate: float = lib.dsnet_model_frame_rate(handle)
        """Frames per second the dynamics were trained at (0 without dynamics)."""

    @property
    def faces(self):
        """The triangles, ``(F, 3)`` int32 vertex indices, counter-clockwise."""
        from . import _library

        np = _np()
        out = np.empty((self.num_faces, 3), dtype=np.uint32)
        _library.check(self._lib, self._lib.dsnet_model_faces(self._handle, _ptr(out, ctypes.c_uint32), out.size))
        return out.astype(np.int32)

    @property
    def parents(self):
        """Each joint's parent, ``(J,)`` int32, -1 for the root."""
        from . import _library

        np = _np()
        out = np.empty(self.num_joints, dtype=np.int32)
        _library.check(self._lib, self._lib.dsnet_model_joint_parents(self._handle, _ptr(out, ctypes.c_int32), out.size))
        return out

    @property
    def joint_names(self) -> List[str]:
        """The joints' names."""
        return [self._lib.dsnet_model_joint_name(self._handle, j).decode() for j in range(self.num_joints)]

    @property
    def isa(self) -> str:
        """The kernel level the model runs at (``"scalar"``, ``"avx2"``, ...)."""
        return self._lib.dsnet_model_isa(self._handle).decode()

    @property
    def params(self) -> dict:
        """The options the model was loaded with: ``isa`` (the level in use, never ``"auto"``),
        ``pose_blend_shapes``, ``dense_weights``, ``decoder_compute`` (as requested), ``threads``
        and ``parallel_step``."""
        from . import _library

        p = self._lib.dsnet_model_default_params()
        _library.check(self._lib, self._lib.dsnet_model_get_params(self._handle, ctypes.byref(p)))
        return {
            "isa": _name_of(_library.ISA, p.isa),
            "pose_blend_shapes": _name_of(_library.WEIGHT_STORAGE, p.pose_blend_shapes),
            "dense_weights": _name_of(_library.WEIGHT_STORAGE, p.dense_weights),
            "decoder_compute": _name_of(_library.DECODER_COMPUTE, p.decoder_compute),
            "threads": p.threads,
            "parallel_step": bool(p.parallel_step),
        }

    @property
    def pose_blend_shapes_storage(self) -> str:
        """What the pose blend shapes are held as in memory: ``"f32"``, ``"f16"`` or ``"bf16"``."""
        from . import _library

        return _name_of(_library.WEIGHT_STORAGE, self._lib.dsnet_model_pose_blend_shapes_storage(self._handle))

    @property
    def max_influences(self) -> int:
        """The largest number of skinning influences (non-zero weights) of any vertex: the width
        at which :meth:`skinning_weights` keeps every weight."""
        return self._lib.dsnet_model_max_influences(self._handle)

    def skinning_weights(self, influences: Optional[int] = None):
        """The skinning weights as ``influences`` (joint, weight) pairs per vertex, for skinning
        on a GPU (docs/C_API.md, "GPU skinning"): ``(joints, weights)``, ``(V, K)`` uint32 and
        ``(V, K)`` float32 with ``K = influences`` (``None``: :attr:`max_influences`, every
        weight). A vertex with fewer weights is padded with (joint 0, weight 0); with ``K`` below
        :attr:`max_influences`, a vertex with more keeps its ``K`` largest weights (ties: the lower
        joint), renormalized to sum to 1, which only approximates the library's skinning.

        With every weight, ``sum_k weights[v, k] * (T[joints[v, k]] @ [rest[v], 1])[:3]``, where
        ``T = ch.skinning_transforms`` and ``rest = ch.shaped_template + ch.rest_offsets``, is
        ``ch.vertices[v]`` to f32 rounding."""
        from . import _library

        np = _np()
        k = self.max_influences if influences is None else influences
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 0:
            raise ValueError(f"influences must be None or an int >= 1, not {influences!r}")
        k = int(k)
        joints = np.empty((self.num_vertices, k), dtype=np.uint32)
        weights = np.empty((self.num_vertices, k), dtype=np.float32)
        status = self._lib.dsnet_model_get_skinning_weights(
            self._handle, k, _ptr(joints, ctypes.c_uint32), joints.size, _ptr(weights), weights.size
        )
        _library.check(self._lib, status)
        return joints, weights

    def skinning_weights_sparse(self):
        """The skinning weights in the sparse (CSR) form the library skins with: ``(indptr,
        joints, weights)``, ``(V + 1,)`` uint32 row starts, and ``(N,)`` uint32 joint indices and
        ``(N,)`` float32 weights; vertex ``v``'s weights are entries ``indptr[v]:indptr[v + 1]``
        (as ``scipy.sparse.csr_matrix((weights, joints, indptr), shape=(V, J))`` reads them)."""
        from . import _library

        np = _np()
        n = self._lib.dsnet_model_num_skinning_weights(self._handle)
        indptr = np.empty(self.num_vertices + 1, dtype=np.uint32)
        joints = np.empty(n, dtype=np.uint32)
        weights = np.empty(n, dtype=np.float32)
        status = self._lib.dsnet_model_get_skinning_weights_sparse(
            self._handle,
            _ptr(indptr, ctypes.c_uint32),
            indptr.size,
            _ptr(joints, ctypes.c_uint32),
            joints.size,
            _ptr(weights),
            weights.size,
        )
        _library.check(self._lib, status)
        return indptr, joints, weights

    def character(self, betas=None) -> "Character":
        """A new character of this model with shape coefficients ``betas`` (up to
        :attr:`num_betas` values, the rest zero; ``None``: all zero)."""
        return Character(self, betas)

    @property
    def threads(self) -> int:
        """Threads a :meth:`step_batch` runs on (the calling thread plus the workers, at least 1)."""
        return self._lib.dsnet_model_threads(self._handle)

    def advance_batch(self, characters, poses, transls=None, dt=None):
        """Advances many characters of this model by ``dt`` seconds of engine time each, like
        ``ch.advance`` on each (one shared frame clock), in one batched call. Arguments, result
        and errors as :meth:`step_batch`."""
        if dt is None:
            raise TypeError("advance_batch needs dt (seconds)")
        return self._batch_call(characters, poses, transls, float(dt))

    def baker(self, betas=None, gain: float = 1.0, chunk: int = 256):
        """A :class:`dsnet.bake.Baker`: a new character of these betas stepped through chunks of up
        to ``chunk`` frames by the library's bake (decoding and posing in parallel on
        :attr:`threads`; each frame bit-identical to :meth:`Character.step`), dynamic offsets
        times ``gain``. ``python -m dsnet bake`` uses it."""
        from .bake import Baker

        return Baker(self, [] if betas is None else betas, gain, chunk)

    def step_batch(self, characters, poses, transls=None):
        """Steps many characters of this model by one frame each, like ``ch.step`` on each, in
        one batched call (the weights are read once per batch, and the work is split over
        :attr:`threads`; results agree with single steps to f32 rounding and do not depend on
        the thread count).

        Args:
            characters: a sequence of B characters of this model, each at most once.
            poses: B x ``num_joints * 3`` axis-angle values (any shape with that many).
            transls: B x 3 translations (``None``: zero).

        Returns:
            The posed vertices, ``(B, V, 3)`` float32.

        Raises:
            BatchError: some characters were refused (their ``errors`` say why; their state is
                unchanged) and **the others were stepped**; ``e.vertices`` holds their vertices.
            Error: the call itself is bad (wrong lengths, a closed or repeated character):
                nothing was stepped.
        """
        return self._batch_call(characters, poses, transls, None)

    def _batch_call(self, characters, poses, transls, dt):
        from . import _library

        np = _np()
        chars = list(characters)
        n = len(chars)
        for i, c in enumerate(chars):
            if not isinstance(c, Character):
                raise TypeError(f"characters[{i}] is a {type(c).__name__}, not a dsnet.Character")
        p = _f32(poses, "poses")
        t = np.zeros(3 * n, dtype=np.float32) if transls is None else _f32(transls, "transls")
        out = np.empty((n, self.num_vertices, 3), dtype=np.float32)
        statuses = (ctypes.c_int * max(n, 1))()
        stepped = ctypes.c_size_t(0)
        lib = self._lib
        # Lock every character once (in a fixed order, so concurrent batches cannot deadlock);
        # a repeated character is reported by the library.
        unique = sorted({id(c): c for c in chars}.values(), key=id)
        with self._batch_lock:
            if self._handle is None:
                raise Error("INVALID_ARGUMENT", "model is closed")
            for c in unique:
                c._lock.acquire()
            try:
                for i, c in enumerate(chars):
                    if c._handle is None:
                        raise Error("INVALID_ARGUMENT", f"characters[{i}] is closed", 2)
                handles = (ctypes.c_void_p * max(n, 1))(*[c._handle.value for c in chars])
                if self._batch is None:
                    batch = ctypes.c_void_p()
                    _library.check(lib, lib.dsnet_batch_new(self._handle, n, ctypes.byref(batch)))
                    self._batch = batch
                common = (
                    self._batch,
                    ctypes.cast(handles, ctypes.POINTER(ctypes.c_void_p)),
                    n,
                    _ptr(p),
                    p.size,
                    _ptr(t),
                    t.size,
                )
                call = lib.dsnet_batch_step if dt is None else lib.dsnet_batch_advance
                timing = () if dt is None else (dt,)
                status = call(
                    *common,
                    *timing,
                    statuses,
                    n,
                    _ptr(out),
                    out.size,
                    ctypes.byref(stepped),
                )
                if status == _library.STATUS_BATCH_PARTIAL:
                    message = lib.dsnet_last_error().decode("utf-8", "replace")
                    names, errors = [], {}
                    for i in range(n):
                        code = statuses[i]
                        names.append(_library.status_name(lib, code))
                        if code != _library.STATUS_OK:
                            text = (lib.dsnet_batch_error(self._batch, i) or b"").decode("utf-8", "replace")
                            errors[i] = Error(names[i], text, code)
                            out[i] = np.nan
                    raise BatchError(message, status, names, errors, out, stepped.value)
                _library.check(lib, status)
            finally:
                for c in unique:
                    c._lock.release()
        return out

    def close(self) -> None:
        """Releases the model now (characters made from it stay valid)."""
        with self._batch_lock:
            batch, self._batch = self._batch, None
        if batch is not None and batch.value is not None:
            self._lib.dsnet_batch_free(batch)
        handle, self._handle = self._handle, None
        if handle is not None and handle.value is not None:
            self._lib.dsnet_model_free(handle)

    def __repr__(self) -> str:
        return (
            f"dsnet.Model(num_vertices={self.num_vertices}, num_joints={self.num_joints}, "
            f"num_betas={self.num_betas}, has_dynamics={self.has_dynamics})"
        )


class _Handle(_Closing):
    """A library object (character or network) used by one thread at a time: calls on it are
    serialized by ``self._lock``, and every call first checks that it is still open. Subclasses
    set ``_handle``, ``_lib`` and ``_lock`` in ``__init__`` and name themselves below."""

    #: What the object is called in errors (``"character is closed"``).
    _kind = "object"
    #: The C function that frees the handle.
    _free = ""
    #: The ``code`` of the error a call on a closed object raises (as each class has done so far:
    #: ``None`` for a character, INVALID_ARGUMENT's 2 for a network).
    _closed_code: Optional[int] = 2

    def _call(self, name: str, *args) -> None:
        """Calls the C function ``name(handle, *args)`` under the lock and raises its failure."""
        from . import _library

        with self._lock:
            if self._handle is None:
                raise Error("INVALID_ARGUMENT", f"{self._kind} is closed", self._closed_code)
            _library.check(self._lib, getattr(self._lib, name)(self._handle, *args))

    def _get(self, name: str, shape, *args):
        """A new float32 array of ``shape`` filled by ``name(handle, *args, out, out_len)``: the
        out-buffer calls (getters, steps, stage calls)."""
        out = _np().empty(shape, dtype=_np().float32)
        self._call(name, *args, _ptr(out), out.size)
        return out

    def _clone(self, name: str):
        """The handle of a copy made by ``name(handle, &copy)``."""
        handle = ctypes.c_void_p()
        self._call(name, ctypes.byref(handle))
        return handle

    def close(self) -> None:
        """Releases the object now; later calls on it raise ``INVALID_ARGUMENT``."""
        with self._lock:
            handle, self._handle = self._handle, None
        if handle is not None and handle.value is not None:
            getattr(self._lib, self._free)(handle)


class Character(_Handle, _CharacterEngineMixin):
    """One character's streaming state: its shape and the outputs of its last step.

    Made by :meth:`Model.character`. Every call validates its inputs before changing anything: a
    call that raises leaves the character as it was.
    """

    _kind = "character"
    _free = "dsnet_character_free"
    _closed_code = None

    def __init__(self, model: Model, betas=None, *, _handle=None):
        from . import _library

        self._lock = threading.Lock()
        self._handle = None
        self._lib = model._lib
        self._model = model
        self._v = model.num_vertices
        self._j = model.num_joints
        if _handle is None:
            b = _f32([] if betas is None else betas, "betas")
            _handle = ctypes.c_void_p()
            _library.check(self._lib, self._lib.dsnet_character_new(model._handle, _ptr(b), b.size, ctypes.byref(_handle)))
        self._handle = _handle

    @property
    def model(self) -> Model:
        """The model this character poses."""
        return self._model

    def set_betas(self, betas) -> None:
        """Sets new shape coefficients (up to ``num_betas`` values, the rest zero)."""
        b = _f32(betas, "betas")
        self._call("dsnet_character_set_betas", _ptr(b), b.size)

    def step(self, pose, transl=(0.0, 0.0, 0.0)):
        """Poses the character for one frame: ``pose`` holds ``num_joints * 3`` axis-angle values
        (root first, radians), ``transl`` 3 values (metres). Returns the posed vertices ``(V, 3)``
        float32."""
        p = _f32(pose, "pose")
        t = _f32(transl, "transl")
        if t.size != 3:  # the C API reads exactly 3 values
            raise Error("WRONG_LENGTH", f"transl: expected 3 values, got {t.size}", 3)
        return self._get("dsnet_character_step", (self._v, 3), _ptr(p), p.size, _ptr(t))

    def advance(self, pose, transl=(0.0, 0.0, 0.0), dt=None):
        """Advances the character by ``dt`` seconds of engine time to ``pose`` and ``transl``
        (any frame rate): the model runs at its own rate as often as the accumulated time allows,
        fed interpolated poses; returns the body at ``pose`` with the dynamic offsets
        interpolated between the last two model frames, ``(V, 3)`` float32. The first call after
        creation, :meth:`reset` or a teleport starts the clock. ``dt`` must be finite and > 0."""
        if dt is None:
            raise TypeError("advance needs dt (seconds)")
        p = _f32(pose, "pose")
        t = _f32(transl, "transl")
        if t.size != 3:
            raise Error("WRONG_LENGTH", f"transl: expected 3 values, got {t.size}", 3)
        return self._get("dsnet_character_advance", (self._v, 3), _ptr(p), p.size, _ptr(t), float(dt))

    def teleport(self, pose, transl=(0.0, 0.0, 0.0)):
        """Restarts the dynamics at ``pose``/``transl`` as a new character's (no velocity spike)
        and runs its first model frame; returns the posed vertices ``(V, 3)``."""
        p = _f32(pose, "pose")
        t = _f32(transl, "transl")
        if t.size != 3:
            raise Error("WRONG_LENGTH", f"transl: expected 3 values, got {t.size}", 3)
        self._call("dsnet_character_teleport", _ptr(p), p.size, _ptr(t))
        return self.vertices

    @property
    def gain(self) -> float:
        """The dynamics gain (0 = plain SMPL, 1 = the model, up to 10); setting it moves there
        over the model's transition time."""
        with self._lock:
            return float(self._lib.dsnet_character_gain(self._handle))

    @gain.setter
    def gain(self, value) -> None:
        self._call("dsnet_character_set_gain", float(value))

    def set_vertex_weights(self, weights) -> None:
        """Per-vertex weights ``(V,)`` in 0..1 for the dynamic offsets; ``None``: the model's."""
        if weights is None:
            self._call("dsnet_character_set_vertex_weights", None, 0)
        else:
            w = _f32(weights, "weights")
            self._call("dsnet_character_set_vertex_weights", _ptr(w), w.size)

    @property
    def decode_interval(self) -> int:
        """Level of detail: the decoder runs every ``decode_interval``-th model frame (1..64)."""
        with self._lock:
            return int(self._lib.dsnet_character_decode_interval(self._handle))

    @decode_interval.setter
    def decode_interval(self, value) -> None:
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < 2**32:
            raise ValueError(f"decode_interval must be an int from 1 to 64, not {value!r}")
        self._call("dsnet_character_set_decode_interval", value)

    def set_dynamics_enabled(self, enabled: bool) -> None:
        """Fades the dynamic offsets out (then skips the decoder) or back in."""
        self._call("dsnet_character_set_dynamics_enabled", 1 if enabled else 0)

    @property
    def time_since_model_frame(self) -> float:
        """Seconds accumulated by :meth:`advance` since the last model frame."""
        with self._lock:
            return float(self._lib.dsnet_character_time_since_model_frame(self._handle))

    @property
    def vertices(self):
        """Posed vertices of the last step, ``(V, 3)`` float32 (translation included)."""
        return self._get("dsnet_character_get_vertices", (self._v, 3))

    @property
    def joints(self):
        """Posed joints of the last step, ``(J, 3)`` float32 (translation included)."""
        return self._get("dsnet_character_get_joints", (self._j, 3))

    @property
    def rest_joints(self):
        """Rest-pose joints of the current betas, ``(J, 3)`` float32."""
        return self._get("dsnet_character_get_rest_joints", (self._j, 3))

    @property
    def rest_offsets(self):
        """Rest-pose offsets of the last step, ``(V, 3)`` float32: the pose correctives (plus, with
        dynamics, the dynamic offsets)."""
        return self._get("dsnet_character_get_rest_offsets", (self._v, 3))

    @property
    def shaped_template(self):
        """The shaped template of the current betas, ``(V, 3)`` float32 (rest pose, no offsets)."""
        return self._get("dsnet_character_get_shaped_template", (self._v, 3))

    @property
    def skinning_transforms(self):
        """Per-joint skinning transforms of the last step, ``(J, 4, 4)`` float32: mapping rest-pose
        points (shaped template plus rest offsets) to posed points, translation included."""
        return self._get("dsnet_character_get_skinning_transforms", (self._j, 4, 4))

    @property
    def normals(self):
        """Area-weighted unit vertex normals of the last step, ``(V, 3)`` float32."""
        return self._get("dsnet_character_get_normals", (self._v, 3))

    @property
    def dynamic_offsets(self):
        """Dynamic offsets of the last step, ``(V, 3)`` float32 (rest pose; zero without dynamics
        and in start-up frames). ``rest_offsets`` = pose correctives + these."""
        return self._get("dsnet_character_get_dynamic_offsets", (self._v, 3))

    @property
    def latent(self):
        """The latent of the last dynamics step, ``(latent_width,)`` float32 (empty without
        dynamics)."""
        return self._get("dsnet_character_get_latent", (self._model.latent_width,))

    def save_state(self) -> bytes:
        """The whole streaming state as a versioned blob (betas, frame counter, history, recurrent
        state, last outputs), for :meth:`restore_state` on any character of the same model."""
        np = _np()
        with self._lock:
            if self._handle is None:
                raise Error("INVALID_ARGUMENT", "character is closed", 2)
            size = self._lib.dsnet_character_state_size(self._handle)
        out = np.empty(size, dtype=np.uint8)
        self._call("dsnet_character_save_state", _ptr(out, ctypes.c_uint8), out.size, None)
        return out.tobytes()

    def restore_state(self, blob) -> None:
        """Restores a blob of :meth:`save_state` (of a character of the same model); a blob of
        another model, an unknown version, or garbled bytes raise and change nothing."""
        np = _np()
        b = np.frombuffer(bytes(blob), dtype=np.uint8)
        self._call("dsnet_character_restore_state", _ptr(b, ctypes.c_uint8), b.size)

    def features(self):
        """Stage call, no state change: the input features of the newest frame,
        ``(feature_width,)`` float32. Raises during start-up and without dynamics."""
        return self._get("dsnet_character_features", (self._model.feature_width,))

    def network_step(self, features):
        """Stage call that advances the recurrent state: the network on ``features``
        (``feature_width`` values); returns the latent ``(latent_width,)`` float32."""
        x = _f32(features, "features")
        return self._get("dsnet_character_network_step", (self._model.latent_width,), _ptr(x), x.size)

    def decode(self, latent):
        """Stage call, no state change: the decoder on ``latent``; returns the dynamic offsets
        ``(V, 3)`` float32."""
        z = _f32(latent, "latent")
        return self._get("dsnet_character_decode", (self._v, 3), _ptr(z), z.size)

    def pose_with_offsets(self, pose, transl, offsets):
        """Stage call: the body alone with given dynamic offsets ``(V, 3)``; sets the outputs but
        not the history, recurrent state or frame count. Returns the vertices ``(V, 3)``."""
        p = _f32(pose, "pose")
        t = _f32(transl, "transl")
        o = _f32(offsets, "offsets")
        if t.size != 3:
            raise Error("WRONG_LENGTH", f"transl: expected 3 values, got {t.size}", 3)
        return self._get("dsnet_character_pose_with_offsets", (self._v, 3), _ptr(p), p.size, _ptr(t), _ptr(o), o.size)

    @property
    def frame_index(self) -> int:
        """Number of steps since the character was made or last reset."""
        with self._lock:
            return int(self._lib.dsnet_character_frame_index(self._handle)) if self._handle is not None else 0

    def reset(self) -> None:
        """Forgets the streaming history (the next step is frame 0); keeps betas and outputs."""
        self._call("dsnet_character_reset")

    def copy(self) -> "Character":
        """An independent copy of this character (shape, outputs and streaming state)."""
        return Character(self._model, _handle=self._clone("dsnet_character_clone"))

    __copy__ = copy

    def __repr__(self) -> str:
        return f"dsnet.Character(num_vertices={self._v}, frame_index={self.frame_index})"


class Network(_Handle):
    """A dynamics file run on given input vectors, one frame at a time, with its recurrent state
    carried: for raw-input files (``{"kind": "raw"}``), e.g. a trained sequence network checked on
    its own. Used by one thread at a time (calls are serialized by a lock).

    Args:
        source: path of a ``*.dsnet.safetensors`` file, or its bytes.
        isa: kernel level, as for :class:`Model`.
        dense_weights: storage of the dense weight matrices, as for :class:`Model`.
    """

    _kind = "network"
    _free = "dsnet_network_free"

    def __init__(self, source, *, isa: str = "auto", dense_weights: str = "as_stored", _handle=None, _lib=None):
        from . import _library

        self._lock = threading.Lock()
        self._handle = None
        lib = _lib or _library.load()
        self._lib = lib
        if _handle is None:
            params = _params(lib, isa, dense_weights=dense_weights)
            _handle = ctypes.c_void_p()
            if _bytes_like(source):
                np = _np()
                b = np.frombuffer(bytes(source), dtype=np.uint8)
                status = lib.dsnet_network_load_from_memory(_ptr(b, ctypes.c_uint8), b.size, params, ctypes.byref(_handle))
            else:
                status = lib.dsnet_network_load(os.fsencode(os.fspath(source)), params, ctypes.byref(_handle))
            _library.check(lib, status)
        self._handle = _handle
        self.input_width: int = lib.dsnet_network_input_width(_handle)
        """Width of one frame's input."""
        self.output_width: int = lib.dsnet_network_output_width(_handle)
        """Width of one frame's output (after the decoder and denormalization, if any)."""
        self.is_raw: bool = bool(lib.dsnet_network_is_raw(_handle))
        """True for raw-input files."""
        self.latent_width: int = lib.dsnet_network_latent_width(_handle)
        """Width of the latent (the network's output before the decoder)."""

    def step(self, x):
        """One frame: ``x`` holds ``input_width`` values; returns ``(output_width,)`` float32.
        Advances the recurrent state."""
        a = _f32(x, "input")
        return self._get("dsnet_network_step", (self.output_width,), _ptr(a), a.size)

    def run(self, xs):
        """Several frames: ``xs`` is ``(frames, input_width)``; returns ``(frames, output_width)``
        float32. Continues from the current state: call :meth:`reset` first for a new sequence.
        Every frame is checked before the first runs."""
        a = _real(xs, "inputs")
        frames = a.shape[0] if a.ndim >= 2 else (a.size // self.input_width if self.input_width else 0)
        a = _f32(a, "inputs")
        return self._get("dsnet_network_run", (frames, self.output_width), _ptr(a), a.size, frames)

    @property
    def latent(self):
        """The latent of the last frame (the network's output before the decoder), float32."""
        return self._get("dsnet_network_get_latent", (self.latent_width,))

    def reset(self) -> None:
        """Clears the recurrent state: the next step starts a new sequence."""
        self._call("dsnet_network_reset")

    def copy(self) -> "Network":
        """An independent copy, recurrent state included."""
        return Network(None, _handle=self._clone("dsnet_network_clone"), _lib=self._lib)

    __copy__ = copy

    def __repr__(self) -> str:
        return f"dsnet.Network(input_width={self.input_width}, output_width={self.output_width}, is_raw={self.is_raw})"
