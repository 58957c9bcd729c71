"""Shared helpers for writing and reading libdsnet's safetensors files (docs/FORMAT.md).

Everything the body converter (:mod:`dsnet.convert`) and the dynamics exporters
(:mod:`dsnet.export`) have in common lives here: the one-line error type, a deterministic
safetensors writer (sorted metadata, fixed tensor order, so regenerating a file gives the same
bytes), a small reader that also understands BF16 (which numpy lacks), conversion of weights to
F16/BF16 storage, CSR construction that keeps every non-zero, and the FNV-1a body fingerprints.

Nothing here needs the compiled library.
"""

from __future__ import annotations

import argparse
import json
import os
import struct
import sys
import tempfile
from dataclasses import dataclass
from typing import Dict, Iterable, List, Mapping, Optional, Tuple, Union

import numpy as np

BODY_FORMAT = "dsnet-body"
DYNAMICS_FORMAT = "dsnet-dynamics"
FORMAT_VERSION = "1"

#: Storage names accepted on the command line for weight tensors, and their safetensors dtypes.
WEIGHT_STORAGES = {"f32": "F32", "f16": "F16", "bf16": "BF16"}

#: Readers refuse headers larger than this (FORMAT.md); the writer never produces one.
MAX_HEADER_BYTES = 16 * 1024 * 1024

_DTYPE_TO_NUMPY = {
    "F64": np.dtype("<f8"),
    "F32": np.dtype("<f4"),
    "F16": np.dtype("<f2"),
    "BF16": np.dtype("<u2"),  # raw bits; decoded by SafetensorsFile.array
    "I64": np.dtype("<i8"),
    "I32": np.dtype("<i4"),
    "I16": np.dtype("<i2"),
    "I8": np.dtype("i1"),
    "U64": np.dtype("<u8"),
    "U32": np.dtype("<u4"),
    "U16": np.dtype("<u2"),
    "U8": np.dtype("u1"),
    "BOOL": np.dtype("?"),
}


class DsnetError(Exception):
    """A problem with an input file or an option, described in one line.

    The command-line tools print ``str(error)`` as their only line on stderr and exit non-zero.
    """


# --------------------------------------------------------------------------------------------
# Tensors and the deterministic writer
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Tensor:
    """One tensor ready to be written: safetensors dtype name, shape and little-endian bytes."""

    dtype: str
    shape: Tuple[int, ...]
    data: bytes

    @property
    def itemsize(self) -> int:
        """Bytes per element (used to keep wider types first, so every tensor stays aligned)."""
        return _DTYPE_TO_NUMPY[self.dtype].itemsize


#: numpy dtype kinds that count as real numbers where the runtime or a file wants floats: floating
#: point (``f``) and integers (``i``, ``u``). Everything else is refused with a TypeError rather
#: than cast: complex (numpy would drop the imaginary part with only a ComplexWarning), bool (a
#: mask is not a pose), strings (numpy would parse ``"1.5"``), objects (``None``, ``Decimal``),
#: datetimes, and structured or void arrays.
REAL_KINDS = "fiu"


def real_array(values, what: str) -> np.ndarray:
    """``values`` as a numpy array of a real dtype (float or integer), not yet converted.

    Raises TypeError naming ``what`` when ``values`` is not an array-like of numbers (ragged
    lists) or its dtype is not real (see :data:`REAL_KINDS`)."""
    try:
        a = np.asarray(values)
    except (TypeError, ValueError) as e:
        raise TypeError(f"{what}: expected an array-like of real numbers ({e})") from None
    if a.dtype.kind not in REAL_KINDS:
        raise TypeError(
            f"{what}: expected real numbers (a float or integer array-like), got an array of dtype "
            f"{a.dtype} ({_KIND_NAMES.get(a.dtype.kind, 'not a real number type')})"
        )
    return a


_KIND_NAMES = {
    "c": "complex values are not cast to real: pass .real explicitly if that is meant",
    "b": "booleans are not numbers here: convert with .astype(float) if that is meant",
    "U": "strings are not parsed",
    "S": "bytes are not parsed",
    "O": "an object array: some element is not a real number",
    "M": "datetimes are not numbers",
    "m": "timedeltas are not numbers",
    "V": "a structured or void array",
}


def f32_tensor(array, name: str = "tensor") -> Tensor:
    """An F32 tensor from any real array (float64 inputs are rounded to float32), checked finite;
    a non-real dtype (complex, bool, strings, objects) is a TypeError."""
    a = np.ascontiguousarray(real_array(array, name).astype(np.float64))
    if not np.all(np.isfinite(a)):
        raise DsnetError(f"{name}: contains non-finite values")
    b = a.astype("<f4")
    if not np.all(np.isfinite(b)):
        raise DsnetError(f"{name}: values exceed the float32 range")
    return Tensor("F32", tuple(b.shape), b.tobytes())


def i32_tensor(array, name: str = "tensor") -> Tensor:
    """An I32 tensor from an integer array, checked to fit in int32."""
    a = np.asarray(array)
    if a.size and (a.min() < -(2**31) or a.max() >= 2**31):
        raise DsnetError(f"{name}: index values do not fit in int32")
    b = np.ascontiguousarray(a.astype("<i4"))
    return Tensor("I32", tuple(b.shape), b.tobytes())


def f32_to_bf16_bits(array) -> np.ndarray:
    """The bfloat16 bit patterns (uint16) of ``array`` rounded from float32 to nearest-even."""
    bits = np.ascontiguousarray(np.asarray(array, dtype=np.float32)).view(np.uint32)
    # Round to nearest, ties to even, on the 16 dropped bits (inputs are finite, checked before).
    rounding = np.uint32(0x7FFF) + ((bits >> np.uint32(16)) & np.uint32(1))
    return ((bits + rounding) >> np.uint32(16)).astype(np.uint16)


def bf16_bits_to_f32(bits) -> np.ndarray:
    """Float32 values of bfloat16 bit patterns (exact)."""
    b = np.asarray(bits, dtype=np.uint16).astype(np.uint32) << np.uint32(16)
    return b.view(np.float32)


def weight_tensor(array, storage: str = "f32", name: str = "tensor") -> Tensor:
    """A weight tensor stored as ``storage`` (``f32``, ``f16`` or ``bf16``, see WEIGHT_STORAGES).

    The values are first rounded to float32, then to the storage type (f16: numpy's
    round-to-nearest-even; bf16: round-to-nearest-even of the float32 bits). A value that
    overflows the storage type is refused rather than stored as infinity.
    """
    if storage not in WEIGHT_STORAGES:
        raise DsnetError(f"unknown weight storage {storage!r} (expected one of f32, f16, bf16)")
    f32 = f32_tensor(array, name)
    a = np.frombuffer(f32.data, dtype="<f4").reshape(f32.shape)
    if storage == "f32":
        return f32
    if storage == "f16":
        with np.errstate(over="ignore"):
            h = a.astype("<f2")
        if not np.all(np.isfinite(h)):
            raise DsnetError(f"{name}: values exceed the float16 range (largest {np.abs(a).max():g})")
        return Tensor("F16", f32.shape, np.ascontiguousarray(h).tobytes())
    bits = f32_to_bf16_bits(a)
    if not np.all(np.isfinite(bf16_bits_to_f32(bits))):
        raise DsnetError(f"{name}: values exceed the bfloat16 range")
    return Tensor("BF16", f32.shape, np.ascontiguousarray(bits.astype("<u2")).tobytes())


def serialize_safetensors(tensors: Mapping[str, Tensor], metadata: Mapping[str, str]) -> bytes:
    """The bytes of a safetensors file, deterministically.

    Metadata keys are sorted, the header JSON is compact and padded with spaces to a multiple
    of 8 bytes, and tensor data is laid out by element size (widest first, so every tensor is
    aligned to its element size) and otherwise in the order of ``tensors``.
    """
    for key, value in metadata.items():
        if not isinstance(key, str) or not isinstance(value, str):
            raise TypeError(f"metadata {key!r}: keys and values must be strings")
    names = list(tensors)
    if "__metadata__" in names:
        raise ValueError("a tensor cannot be named __metadata__")
    order = sorted(range(len(names)), key=lambda i: (-tensors[names[i]].itemsize, i))
    header: Dict[str, object] = {"__metadata__": {k: metadata[k] for k in sorted(metadata)}}
    offset = 0
    chunks: List[bytes] = []
    for i in order:
        name = names[i]
        t = tensors[name]
        expected = int(np.prod(t.shape, dtype=np.int64)) * t.itemsize
        if len(t.data) != expected:
            raise ValueError(f"tensor {name}: {len(t.data)} bytes for shape {t.shape}")
        header[name] = {
            "dtype": t.dtype,
            "shape": [int(s) for s in t.shape],
            "data_offsets": [offset, offset + len(t.data)],
        }
        chunks.append(t.data)
        offset += len(t.data)
    text = json.dumps(header, separators=(",", ":"), ensure_ascii=True).encode("ascii")
    text += b" " * (-len(text) % 8)
    return struct.pack("<Q", len(text)) + text + b"".join(chunks)


def write_file_atomically(path: Union[str, os.PathLike], data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename (no half-written files)."""
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    try:
        fd, tmp = tempfile.mkstemp(prefix=".dsnet-", dir=directory)
    except OSError as e:
        raise DsnetError(f"cannot write {path}: {e.strerror or e}") from None
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp's 0600 would surprise users
        os.replace(tmp, path)
    except OSError as e:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise DsnetError(f"cannot write {path}: {e.strerror or e}") from None


def write_safetensors(
    path: Union[str, os.PathLike], tensors: Mapping[str, Tensor], metadata: Mapping[str, str]
) -> None:
    """Serialize (see :func:`serialize_safetensors`) and write atomically to ``path``."""
    write_file_atomically(path, serialize_safetensors(tensors, metadata))


# --------------------------------------------------------------------------------------------
# Reader (inputs such as state_dicts, graph files, body files; also used by the tests)
# --------------------------------------------------------------------------------------------


class SafetensorsFile:
    """A checked, in-memory safetensors file: metadata plus tensors as numpy arrays.

    Unlike ``safetensors.numpy`` it also reads BF16 (decoded to float32 by :meth:`array`;
    the bits by :meth:`raw`). Every problem is raised as :class:`DsnetError`.
    """

    def __init__(self, data: bytes, label: str = "file"):
        self.label = label
        if len(data) < 8:
            raise DsnetError(f"{label}: not a safetensors file (only {len(data)} bytes)")
        (n,) = struct.unpack("<Q", data[:8])
        if n > MAX_HEADER_BYTES or 8 + n > len(data):
            raise DsnetError(f"{label}: not a safetensors file (header length {n} is impossible)")
        try:
            header = json.loads(data[8 : 8 + n].decode("utf-8"))
        except (UnicodeDecodeError, ValueError):
            raise DsnetError(f"{label}: not a safetensors file (header is not JSON)") from None
        if not isinstance(header, dict):
            raise DsnetError(f"{label}: not a safetensors file (header is not a JSON object)")
        meta = header.pop("__metadata__", None) or {}
        if not isinstance(meta, dict) or not all(isinstance(v, str) for v in meta.values()):
            raise DsnetError(f"{label}: __metadata__ must map strings to strings")
        self.metadata: Dict[str, str] = dict(meta)
        self.dtypes: Dict[str, str] = {}
        self._raw: Dict[str, np.ndarray] = {}
        body = memoryview(data)[8 + n :]
        for name, info in header.items():
            try:
                dtype = info["dtype"]
                shape = tuple(int(s) for s in info["shape"])
                start, end = (int(x) for x in info["data_offsets"])
                np_dtype = _DTYPE_TO_NUMPY[dtype]
            except (KeyError, TypeError, ValueError):
                raise DsnetError(f"{label}: tensor {name} has a malformed header entry") from None
            count = int(np.prod(shape, dtype=np.int64))
            if any(s < 0 for s in shape) or not 0 <= start <= end <= len(body):
                raise DsnetError(f"{label}: tensor {name} lies outside the file")
            if end - start != count * np_dtype.itemsize:
                raise DsnetError(f"{label}: tensor {name} has {end - start} bytes for shape {shape}")
            arr = np.frombuffer(body[start:end], dtype=np_dtype).reshape(shape)
            self.dtypes[name] = dtype
            self._raw[name] = arr

    @classmethod
    def open(cls, path: Union[str, os.PathLike]) -> "SafetensorsFile":
        """Read and check the file at ``path``."""
        path = os.fspath(path)
        try:
            with open(path, "rb") as f:
                data = f.read()
        except OSError as e:
            raise DsnetError(f"cannot read {path}: {e.strerror or e}") from None
        return cls(data, os.path.basename(path))

    def __contains__(self, name: str) -> bool:
        return name in self._raw

    def names(self) -> List[str]:
        """Tensor names, in header order."""
        return list(self._raw)

    def raw(self, name: str) -> np.ndarray:
        """The tensor as stored (BF16 as uint16 bits)."""
        self._require(name)
        return self._raw[name]

    def array(self, name: str) -> np.ndarray:
        """The tensor as a numpy array; BF16 decoded to float32."""
        self._require(name)
        a = self._raw[name]
        if self.dtypes[name] == "BF16":
            return bf16_bits_to_f32(a)
        return a

    def _require(self, name: str) -> None:
        if name not in self._raw:
            raise DsnetError(f"{self.label}: missing tensor {name}")


# --------------------------------------------------------------------------------------------
# Sparse matrices
# --------------------------------------------------------------------------------------------


@dataclass
class Csr:
    """A CSR matrix as three arrays (int64 indptr/indices, float64 values) and its shape."""

    indptr: np.ndarray
    indices: np.ndarray
    values: np.ndarray
    shape: Tuple[int, int]

    def to_dense(self) -> np.ndarray:
        """The dense float64 matrix (duplicates summed)."""
        out = np.zeros(self.shape, dtype=np.float64)
        rows = np.repeat(np.arange(self.shape[0]), np.diff(self.indptr))
        np.add.at(out, (rows, self.indices), self.values)
        return out

    def tensors(self, prefix: str, index_name: str = "indices", value_name: str = "values") -> Dict[str, Tensor]:
        """``{prefix}.indptr`` (I32), ``{prefix}.{index_name}`` (I32), ``{prefix}.{value_name}`` (F32)."""
        return {
            f"{prefix}.indptr": i32_tensor(self.indptr, f"{prefix}.indptr"),
            f"{prefix}.{index_name}": i32_tensor(self.indices, f"{prefix}.{index_name}"),
            f"{prefix}.{value_name}": f32_tensor(self.values, f"{prefix}.{value_name}"),
        }


def csr_from_dense(dense, name: str = "matrix") -> Csr:
    """CSR of a dense 2-D array, keeping every non-zero (no threshold), columns ascending."""
    a = np.asarray(dense, dtype=np.float64)
    if a.ndim != 2:
        raise DsnetError(f"{name}: expected a matrix, got shape {a.shape}")
    rows, cols = np.nonzero(a)
    indptr = np.zeros(a.shape[0] + 1, dtype=np.int64)
    np.add.at(indptr, rows + 1, 1)
    return Csr(np.cumsum(indptr), cols.astype(np.int64), a[rows, cols], (a.shape[0], a.shape[1]))


def csr_from_coo(rows, cols, values, shape: Tuple[int, int], name: str = "matrix") -> Csr:
    """CSR from coordinate triplets: sorted by (row, column), duplicates summed, explicit zeros kept
    out, indices checked against ``shape``."""
    r = np.asarray(rows, dtype=np.int64).ravel()
    c = np.asarray(cols, dtype=np.int64).ravel()
    v = np.asarray(values, dtype=np.float64).ravel()
    if not (r.size == c.size == v.size):
        raise DsnetError(f"{name}: row, column and value counts differ ({r.size}, {c.size}, {v.size})")
    n_rows, n_cols = int(shape[0]), int(shape[1])
    if r.size and (r.min() < 0 or r.max() >= n_rows or c.min() < 0 or c.max() >= n_cols):
        raise DsnetError(f"{name}: an index lies outside the {n_rows}x{n_cols} matrix")
    if not np.all(np.isfinite(v)):
        raise DsnetError(f"{name}: contains non-finite values")
    key = r * n_cols + c
    order = np.argsort(key, kind="stable")
    key, v = key[order], v[order]
    uniq, start = np.unique(key, return_index=True)
    summed = np.add.reduceat(v, start) if v.size else v
    keep = summed != 0.0
    uniq, summed = uniq[keep], summed[keep]
    r_u, c_u = uniq // n_cols, uniq % n_cols
    indptr = np.zeros(n_rows + 1, dtype=np.int64)
    np.add.at(indptr, r_u + 1, 1)
    return Csr(np.cumsum(indptr), c_u, summed, (n_rows, n_cols))


# --------------------------------------------------------------------------------------------
# Fingerprints (FORMAT.md section 1, "Fingerprint")
# --------------------------------------------------------------------------------------------

_FNV_OFFSET = 0xCBF29CE484222325
_FNV_PRIME = 0x100000001B3
_MASK64 = 0xFFFFFFFFFFFFFFFF


def fnv1a64(data: bytes) -> int:
    """64-bit FNV-1a of ``data``."""
    h = _FNV_OFFSET
    for byte in data:
        h = ((h ^ byte) * _FNV_PRIME) & _MASK64
    return h


def _hex(h: int) -> str:
    return f"{h:016x}"


def unique_edges(edges) -> np.ndarray:
    """Undirected edges as ``(min, max)`` rows, deduplicated, sorted ascending; self-loops dropped."""
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    lo, hi = np.minimum(e[:, 0], e[:, 1]), np.maximum(e[:, 0], e[:, 1])
    pairs = np.stack([lo, hi], axis=1)[lo != hi]
    if pairs.size == 0:
        return pairs.reshape(0, 2)
    return np.unique(pairs, axis=0)


def triangle_edges(triangles) -> np.ndarray:
    """The unique undirected edges of a triangle mesh (see :func:`unique_edges`)."""
    t = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    return unique_edges(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]))


def topology_fingerprint_of_edges(edges) -> str:
    """FNV-1a over the unique undirected edges, each hashed as two little-endian u32."""
    e = unique_edges(edges)
    return _hex(fnv1a64(np.ascontiguousarray(e.astype("<u4")).tobytes()))


def topology_fingerprint(triangles) -> str:
    """The body's ``topology`` fingerprint from its triangles (FORMAT.md)."""
    return topology_fingerprint_of_edges(triangle_edges(triangles))


def rest_shape_fingerprint(template) -> str:
    """The body's ``rest_shape`` fingerprint: FNV-1a over the template's f32 little-endian bytes."""
    t = np.ascontiguousarray(np.asarray(template).astype("<f4"))
    return _hex(fnv1a64(t.tobytes()))


# --------------------------------------------------------------------------------------------
# Small utilities shared by the command-line tools
# --------------------------------------------------------------------------------------------


def json_metadata(value) -> str:
    """A structured metadata value as compact, key-sorted JSON (deterministic)."""
    return json.dumps(value, separators=(",", ":"), sort_keys=True)


def run_cli(main_body, argv: Optional[Iterable[str]] = None, prog: str = "dsnet") -> int:
    """Run ``main_body(argv)``; a :class:`DsnetError` becomes one stderr line and exit status 1.

    Any other exception is reported the same way (one line naming its type), never as a
    traceback, because the tools promise exactly one line on failure.
    """
    try:
        main_body(argv)
        return 0
    except DsnetError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    except MemoryError:
        print("error: out of memory", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # noqa: BLE001 - the contract is one line, whatever went wrong
        print(f"error: internal error in {prog}: {type(e).__name__}: {e}".splitlines()[0], file=sys.stderr)
        return 1


class ArgumentParser(argparse.ArgumentParser):
    """argparse with one-line errors: a usage problem raises :class:`DsnetError` (see run_cli)
    instead of printing the usage block."""

    def error(self, message):  # noqa: D401 - argparse API
        raise DsnetError(f"{self.prog}: {message}")
