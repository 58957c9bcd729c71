"""Finding and loading ``libdsnet`` with ctypes, and the C API's function signatures.

Nothing here runs at import time: :func:`load` is called when the first :class:`dsnet.Model` is
made. The library is, in order:

1. the one bundled next to this file, in the package (what a wheel installs: ``pip install
   bindings/python`` builds it in), else
2. the file named by the environment variable ``DSNET_LIBRARY`` (an error if it is set but not a
   file), else
3. the repository's ``target/release``, then ``target/debug`` build, found relative to this file
   (``bindings/python/dsnet`` -> ``../../../target/...``), for development from the source tree.

When none exists, the error lists every place tried.
"""

from __future__ import annotations

import ctypes
import os
import sys
import threading
from ctypes import POINTER, c_char, c_char_p, c_double, c_float, c_int, c_int32, c_size_t, c_uint8, c_uint32, c_uint64, c_void_p
from pathlib import Path
from typing import List, Optional

__all__ = ["Error", "load", "library_path", "bundled_path", "candidate_paths", "STATUS_OK", "ModelParams"]

#: The environment variable naming the shared library file.
ENV_VAR = "DSNET_LIBRARY"

#: ``DSNET_STATUS_OK``.
STATUS_OK = 0

#: ``DSNET_STATUS_BATCH_PARTIAL``: a batch step stepped some characters and refused others.
STATUS_BATCH_PARTIAL = 11


class Error(Exception):
    """A failure reported by libdsnet (or by the binding before calling it).

    Attributes:
        status: the status name without the ``DSNET_STATUS_`` prefix, e.g. ``"WRONG_LENGTH"``
            (``"LIBRARY_NOT_FOUND"`` when the library cannot be loaded).
        code: the numeric ``dsnet_status`` value, or ``None`` for binding-side failures that have
            no status.
        message: the library's message naming the problem.
    """

    def __init__(self, status: str, message: str, code: Optional[int] = None):
        super().__init__(f"{status}: {message}")
        self.status = status
        self.code = code
        self.message = message


def _library_file_name() -> str:
    if sys.platform == "darwin":
        return "libdsnet.dylib"
    if sys.platform == "win32":
        return "dsnet.dll"
    return "libdsnet.so"


def bundled_path() -> Path:
    """Where a wheel puts the library: next to this file, inside the package."""
    return Path(__file__).resolve().parent / _library_file_name()


def candidate_paths() -> List[Path]:
    """The repository builds looked for after the bundled library and ``DSNET_LIBRARY``, in order."""
    repo = Path(__file__).resolve().parents[3]
    name = _library_file_name()
    return [repo / "target" / "release" / name, repo / "target" / "debug" / name]


def library_path() -> Path:
    """The library file :func:`load` would use (see the module's search order); raises
    :class:`Error` naming every place tried if there is none."""
    bundled = bundled_path()
    if bundled.is_file():
        return bundled
    tried = [f"{bundled} (next to the package)"]
    env = os.environ.get(ENV_VAR)
    if env:
        path = Path(env)
        if path.is_file():
            return path
        tried.append(f"{ENV_VAR}={env} (not a file)")
        raise Error("LIBRARY_NOT_FOUND", f"{ENV_VAR}={env} is not a file (tried: {'; '.join(tried)})")
    tried.append(f"{ENV_VAR} (not set)")
    for path in candidate_paths():
        if path.is_file():
            return path
        tried.append(f"{path} (repository build)")
    raise Error(
        "LIBRARY_NOT_FOUND",
        f"libdsnet not found (tried: {'; '.join(tried)}): install the wheel (pip install bindings/python, "
        f"which bundles it), set {ENV_VAR} to the path of the shared library, or build it in the repository "
        "with `cargo build --release --lib`",
    )


class ModelParams(ctypes.Structure):
    """``dsnet_model_params``."""

    _fields_ = [
        ("struct_size", c_size_t),
        ("isa", c_int),
        ("reserved0", c_int),
        ("pose_blend_shapes", c_int),
        ("dense_weights", c_int),
        ("decoder_compute", c_int),
        ("threads", c_uint32),
        ("max_steps_per_advance", c_uint32),
        ("startup_ramp_seconds", c_float),
        ("teleport_distance", c_float),
        ("transition_seconds", c_float),
        ("vertex_weights", POINTER(c_float)),
        ("vertex_weights_len", c_size_t),
        ("parallel_step", c_uint32),
        ("reserved1", c_uint32),
    ]


#: ``dsnet_isa`` values by name.
ISA = {"auto": 0, "scalar": 1, "avx2": 2, "avx512": 3, "neon": 4}

#: ``dsnet_weight_storage`` values by name (``"as_stored"``: the file's dtype).
WEIGHT_STORAGE = {"as_stored": 0, "f32": 1, "f16": 2, "bf16": 3, "int8": 4}

#: ``dsnet_decoder_compute`` values by name.
DECODER_COMPUTE = {"f32": 0, "bf16": 1}

_f32p = POINTER(c_float)
_handle = c_void_p
_status = c_int

# name: (restype, argtypes). The C API as declared in include/dsnet.h.
_SIGNATURES = {
    "dsnet_last_error": (c_char_p, []),
    "dsnet_last_error_copy": (c_size_t, [POINTER(c_char), c_size_t]),
    "dsnet_status_str": (c_char_p, [c_int]),
    "dsnet_status_name": (c_char_p, [c_int]),
    "dsnet_version": (c_char_p, []),
    "dsnet_version_number": (c_uint32, []),
    "dsnet_model_default_params": (ModelParams, []),
    "dsnet_model_load": (_status, [c_char_p, POINTER(ModelParams), POINTER(_handle)]),
    "dsnet_model_load_from_memory": (_status, [POINTER(c_uint8), c_size_t, POINTER(ModelParams), POINTER(_handle)]),
    "dsnet_model_load_with_dynamics": (_status, [c_char_p, c_char_p, POINTER(ModelParams), POINTER(_handle)]),
    "dsnet_model_load_with_dynamics_from_memory": (
        _status,
        [POINTER(c_uint8), c_size_t, POINTER(c_uint8), c_size_t, POINTER(ModelParams), POINTER(_handle)],
    ),
    "dsnet_model_load_demo": (_status, [c_char_p, POINTER(ModelParams), POINTER(_handle)]),
    "dsnet_model_has_dynamics": (c_int, [_handle]),
    "dsnet_model_feature_width": (c_size_t, [_handle]),
    "dsnet_model_latent_width": (c_size_t, [_handle]),
    "dsnet_model_frame_rate": (c_double, [_handle]),
    "dsnet_model_free": (None, [_handle]),
    "dsnet_model_num_vertices": (c_size_t, [_handle]),
    "dsnet_model_num_joints": (c_size_t, [_handle]),
    "dsnet_model_num_betas": (c_size_t, [_handle]),
    "dsnet_model_num_faces": (c_size_t, [_handle]),
    "dsnet_model_faces": (_status, [_handle, POINTER(c_uint32), c_size_t]),
    "dsnet_model_joint_parents": (_status, [_handle, POINTER(c_int32), c_size_t]),
    "dsnet_model_joint_name": (c_char_p, [_handle, c_size_t]),
    "dsnet_model_isa": (c_char_p, [_handle]),
    "dsnet_model_pose_blend_shapes_storage": (c_int, [_handle]),
    "dsnet_model_get_params": (_status, [_handle, POINTER(ModelParams)]),
    "dsnet_model_max_influences": (c_size_t, [_handle]),
    "dsnet_model_num_skinning_weights": (c_size_t, [_handle]),
    "dsnet_model_get_skinning_weights": (
        _status,
        [_handle, c_size_t, POINTER(c_uint32), c_size_t, _f32p, c_size_t],
    ),
    "dsnet_model_get_skinning_weights_sparse": (
        _status,
        [_handle, POINTER(c_uint32), c_size_t, POINTER(c_uint32), c_size_t, _f32p, c_size_t],
    ),
    "dsnet_character_new": (_status, [_handle, _f32p, c_size_t, POINTER(_handle)]),
    "dsnet_character_clone": (_status, [_handle, POINTER(_handle)]),
    "dsnet_character_free": (None, [_handle]),
    "dsnet_character_set_betas": (_status, [_handle, _f32p, c_size_t]),
    "dsnet_character_step": (_status, [_handle, _f32p, c_size_t, _f32p, _f32p, c_size_t]),
    "dsnet_character_get_vertices": (_status, [_handle, _f32p, c_size_t]),
    "dsnet_character_get_joints": (_status, [_handle, _f32p, c_size_t]),
    "dsnet_character_get_rest_joints": (_status, [_handle, _f32p, c_size_t]),
    "dsnet_character_get_rest_offsets": (_status, [_handle, _f32p, c_size_t]),
    "dsnet_character_get_shaped_template": (_status, [_handle, _f32p, c_size_t]),
    "dsnet_character_get_skinning_transforms": (_status, [_handle, _f32p, c_size_t]),
    "dsnet_character_get_normals": (_status, [_handle, _f32p, c_size_t]),
    "dsnet_character_get_dynamic_offsets": (_status, [_handle, _f32p, c_size_t]),
    "dsnet_character_get_latent": (_status, [_handle, _f32p, c_size_t]),
    "dsnet_character_state_size": (c_size_t, [_handle]),
    "dsnet_character_save_state": (_status, [_handle, POINTER(c_uint8), c_size_t, POINTER(c_size_t)]),
    "dsnet_character_restore_state": (_status, [_handle, POINTER(c_uint8), c_size_t]),
    "dsnet_character_features": (_status, [_handle, _f32p, c_size_t]),
    "dsnet_character_network_step": (_status, [_handle, _f32p, c_size_t, _f32p, c_size_t]),
    "dsnet_character_decode": (_status, [_handle, _f32p, c_size_t, _f32p, c_size_t]),
    "dsnet_character_pose_with_offsets": (
        _status,
        [_handle, _f32p, c_size_t, _f32p, _f32p, c_size_t, _f32p, c_size_t],
    ),
    "dsnet_character_reset": (_status, [_handle]),
    "dsnet_character_advance": (_status, [_handle, _f32p, c_size_t, _f32p, c_double, _f32p, c_size_t]),
    "dsnet_character_teleport": (_status, [_handle, _f32p, c_size_t, _f32p]),
    "dsnet_character_set_gain": (_status, [_handle, c_float]),
    "dsnet_character_gain": (c_float, [_handle]),
    "dsnet_character_set_vertex_weights": (_status, [_handle, _f32p, c_size_t]),
    "dsnet_character_set_decode_interval": (_status, [_handle, c_uint32]),
    "dsnet_character_decode_interval": (c_uint32, [_handle]),
    "dsnet_character_set_dynamics_enabled": (_status, [_handle, c_int]),
    "dsnet_character_time_since_model_frame": (c_double, [_handle]),
    "dsnet_pose_interpolate": (_status, [_f32p, _f32p, c_size_t, c_double, _f32p, c_size_t]),
    "dsnet_character_frame_index": (c_uint64, [_handle]),
    "dsnet_model_threads": (c_size_t, [_handle]),
    "dsnet_batch_new": (_status, [_handle, c_size_t, POINTER(_handle)]),
    "dsnet_batch_free": (None, [_handle]),
    "dsnet_batch_step": (
        _status,
        [_handle, POINTER(_handle), c_size_t, _f32p, c_size_t, _f32p, c_size_t, POINTER(c_int), c_size_t, _f32p, c_size_t, POINTER(c_size_t)],
    ),
    "dsnet_batch_advance": (
        _status,
        [_handle, POINTER(_handle), c_size_t, _f32p, c_size_t, _f32p, c_size_t, c_double, POINTER(c_int), c_size_t, _f32p, c_size_t, POINTER(c_size_t)],
    ),
    "dsnet_batch_error": (c_char_p, [_handle, c_size_t]),
    "dsnet_batch_capacity": (c_size_t, [_handle]),
    "dsnet_network_load": (_status, [c_char_p, POINTER(ModelParams), POINTER(_handle)]),
    "dsnet_network_load_from_memory": (_status, [POINTER(c_uint8), c_size_t, POINTER(ModelParams), POINTER(_handle)]),
    "dsnet_network_clone": (_status, [_handle, POINTER(_handle)]),
    "dsnet_network_free": (None, [_handle]),
    "dsnet_network_input_width": (c_size_t, [_handle]),
    "dsnet_network_output_width": (c_size_t, [_handle]),
    "dsnet_network_is_raw": (c_int, [_handle]),
    "dsnet_network_latent_width": (c_size_t, [_handle]),
    "dsnet_network_step": (_status, [_handle, _f32p, c_size_t, _f32p, c_size_t]),
    "dsnet_network_run": (_status, [_handle, _f32p, c_size_t, c_size_t, _f32p, c_size_t]),
    "dsnet_network_get_latent": (_status, [_handle, _f32p, c_size_t]),
    "dsnet_network_reset": (_status, [_handle]),
}

_lock = threading.Lock()
_lib: Optional[ctypes.CDLL] = None


def _expected_version() -> str:
    from . import __version__

    return __version__


def load() -> ctypes.CDLL:
    """The loaded library with its function signatures set (loaded once, on first use)."""
    global _lib
    with _lock:
        if _lib is not None:
            return _lib
        path = library_path()
        try:
            lib = ctypes.CDLL(str(path))
        except OSError as e:
            raise Error("LIBRARY_NOT_FOUND", f"cannot load {path}: {e}") from None
        missing = [name for name in _SIGNATURES if not hasattr(lib, name)]
        if missing:
            raise Error("LIBRARY_NOT_FOUND", f"{path} lacks {', '.join(missing)}: not a matching libdsnet")
        for name, (restype, argtypes) in _SIGNATURES.items():
            f = getattr(lib, name)
            f.restype = restype
            f.argtypes = argtypes
        # 0.x: the minor version is the ABI; from 1.0 on, the major.
        found = lib.dsnet_version().decode()
        expected = _expected_version()
        if _abi(found) != _abi(expected):
            raise Error("LIBRARY_NOT_FOUND", f"{path} is libdsnet {found}; this binding is {expected}")
        _lib = lib
        return lib


def _abi(version: str) -> tuple:
    parts = version.split(".")
    return (parts[0], parts[1]) if parts[0] == "0" else (parts[0],)


def status_name(lib: ctypes.CDLL, code: int) -> str:
    """``WRONG_LENGTH`` for ``DSNET_STATUS_WRONG_LENGTH``."""
    name = lib.dsnet_status_name(code).decode()
    return name[len("DSNET_STATUS_") :] if name.startswith("DSNET_STATUS_") else name


def check(lib: ctypes.CDLL, code: int) -> None:
    """Raises :class:`Error` for a failed status, with the library's message (read on the calling
    thread, where the library keeps it)."""
    if code != STATUS_OK:
        message = lib.dsnet_last_error().decode("utf-8", "replace")
        raise Error(status_name(lib, code), message, code)
