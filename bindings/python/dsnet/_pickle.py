"""Reading the official SMPL-family ``.pkl`` files without chumpy (and without scipy).

The official files were pickled by Python 2 with numpy arrays, ``scipy.sparse`` matrices and, in
the v1.0 files, ``chumpy.ch.Ch`` objects. :func:`load_pickle` reads them with a restricted
:class:`pickle.Unpickler` that

* resolves only a fixed set of globals (numpy's array reconstruction, a few builtins,
  ``copy_reg``/``_codecs`` helpers under their Python 2 and 3 names), so a pickle cannot run
  arbitrary code;
* turns any ``chumpy`` class into :class:`ChumpyStandIn`, which keeps the object's state (the
  array is its ``x``);
* turns ``scipy.sparse`` CSC/CSR/COO matrices (any module spelling, e.g. ``scipy.sparse.csc`` or
  ``scipy.sparse._csc``, matrix or array classes) into :class:`SparseStandIn`, which rebuilds the
  matrix from its ``data``/``indices``/``indptr`` (or ``row``/``col``) and shape itself;
* does not care whether strings were pickled as ``str`` or ``bytes``: keys are normalised to
  ``str`` (latin-1) everywhere.

:func:`as_array` then gives a plain numpy array (dense) for any value, and :func:`as_sparse`
the COO triplets of a sparse or dense matrix.
"""

from __future__ import annotations

import builtins
import codecs
import copyreg
import importlib
import io
import pickle
import pickletools
import warnings
from typing import Any, Dict, Tuple

import numpy as np

from ._format import DsnetError


def _key(k: Any) -> Any:
    """A dictionary key or attribute name as ``str`` whether it was pickled as str or bytes."""
    if isinstance(k, (bytes, bytearray)):
        return bytes(k).decode("latin1")
    return k


def _normalise_state(state: Any) -> Dict[str, Any]:
    """An object's pickled state as a dict with ``str`` keys.

    ``state`` may be a dict, or the ``(dict, slots_dict)`` pair Python uses for objects with
    ``__slots__``.
    """
    if isinstance(state, tuple) and len(state) == 2 and all(s is None or isinstance(s, dict) for s in state):
        merged: Dict[Any, Any] = {}
        for part in state:
            if part:
                merged.update(part)
        state = merged
    if not isinstance(state, dict):
        return {"__state__": state}
    return {_key(k): v for k, v in state.items()}


class ChumpyStandIn:
    """Replaces any chumpy object; ``array`` is the stored value (the state's ``x``)."""

    chumpy_class = "chumpy.ch.Ch"

    def __init__(self, *args, **kwargs):  # chumpy objects may be rebuilt with arguments
        self.state: Dict[str, Any] = {}

    def __setstate__(self, state):
        self.state = _normalise_state(state)

    @property
    def array(self) -> np.ndarray:
        """The numpy array chumpy kept in ``x``; refuses derived expressions without one."""
        if "x" not in self.state:
            raise DsnetError(f"a {self.chumpy_class} object has no stored value 'x' (a chumpy expression?)")
        return as_array(self.state["x"])


class SparseStandIn:
    """Replaces a ``scipy.sparse`` matrix; :meth:`coo` rebuilds its triplets without scipy."""

    sparse_format = "csc"
    scipy_class = "scipy.sparse.csc_matrix"

    def __init__(self, *args, **kwargs):
        self.state: Dict[str, Any] = {}

    def __setstate__(self, state):
        self.state = _normalise_state(state)

    def shape(self) -> Tuple[int, int]:
        """The matrix shape, from ``_shape`` (newer scipy) or ``shape`` (older)."""
        shape = self.state.get("_shape", self.state.get("shape"))
        if shape is None or len(shape) != 2:
            raise DsnetError(f"a {self.scipy_class} has no valid shape")
        return int(shape[0]), int(shape[1])

    def coo(self) -> Tuple[np.ndarray, np.ndarray, np.ndarray, Tuple[int, int]]:
        """Row indices, column indices, values and shape of every stored entry."""
        s = self.state
        shape = self.shape()
        try:
            if self.sparse_format in ("csc", "csr"):
                data = np.asarray(as_array(s["data"]), dtype=np.float64).ravel()
                indices = np.asarray(as_array(s["indices"]), dtype=np.int64).ravel()
                indptr = np.asarray(as_array(s["indptr"]), dtype=np.int64).ravel()
                major = shape[1] if self.sparse_format == "csc" else shape[0]
                if indptr.size != major + 1 or indptr[0] != 0 or np.any(np.diff(indptr) < 0) or indptr[-1] != data.size or indices.size != data.size:
                    raise DsnetError(f"a {self.scipy_class} has inconsistent indptr/indices/data")
                outer = np.repeat(np.arange(major, dtype=np.int64), np.diff(indptr))
                if self.sparse_format == "csc":
                    return indices, outer, data, shape
                return outer, indices, data, shape
            if self.sparse_format == "coo":
                data = np.asarray(as_array(s["data"]), dtype=np.float64).ravel()
                if "coords" in s:
                    row, col = (np.asarray(as_array(c), dtype=np.int64).ravel() for c in s["coords"])
                else:
                    row = np.asarray(as_array(s["row"]), dtype=np.int64).ravel()
                    col = np.asarray(as_array(s["col"]), dtype=np.int64).ravel()
                return row, col, data, shape
        except KeyError as e:
            raise DsnetError(f"a {self.scipy_class} lacks its {e.args[0]!r} array") from None
        raise DsnetError(f"unsupported sparse matrix class {self.scipy_class}")


def _sparse_class(module: str, name: str) -> type:
    fmt = name.split("_")[0]
    if fmt not in ("csc", "csr", "coo"):
        raise DsnetError(f"unsupported sparse matrix class {module}.{name} (only csc, csr, coo)")
    return type(f"{name}_standin", (SparseStandIn,), {"sparse_format": fmt, "scipy_class": f"{module}.{name}"})


def _chumpy_class(module: str, name: str) -> type:
    return type(f"{name}_standin", (ChumpyStandIn,), {"chumpy_class": f"{module}.{name}"})


def _numpy_global(name: str):
    """numpy's pickle helpers under their current module (numpy 1 ``core`` or numpy 2 ``_core``)."""
    for module in ("numpy._core.multiarray", "numpy.core.multiarray", "numpy._core.numeric", "numpy.core.numeric"):
        try:
            mod = importlib.import_module(module)
        except ImportError:
            continue
        if hasattr(mod, name):
            return getattr(mod, name)
    raise DsnetError(f"pickle needs numpy's {name}, which this numpy lacks")


_NUMPY_MODULES = {
    "numpy.core.multiarray",
    "numpy._core.multiarray",
    "numpy.core.numeric",
    "numpy._core.numeric",
    "numpy.core._multiarray_umath",
    "numpy._core._multiarray_umath",
}
_NUMPY_NAMES = {"_reconstruct", "scalar", "_frombuffer"}
_BUILTIN_NAMES = {"set", "frozenset", "object", "list", "dict", "tuple", "slice", "complex", "bytearray", "bytes", "int", "float", "str", "bool", "range"}


# Resource bounds of the restricted unpickler (a model pickle comes from other people): the
# largest element count a numpy reconstruction or a `bytes`/`bytearray`/`range` call may ask for,
# the deepest nesting of the loaded containers, and the deepest unpickler stack.
MAX_ELEMENTS = 1 << 28
MAX_NESTING = 64
MAX_STACK = 100_000


def _size_guarded(fn, what: str):
    """``fn`` (a builtin taking sizes) refusing integer sizes or ranges above :data:`MAX_ELEMENTS`."""

    def guarded(*args):
        for a in args:
            if isinstance(a, int) and not isinstance(a, bool) and abs(a) > MAX_ELEMENTS:
                raise DsnetError(f"pickle asks {what} for {a} elements (limit {MAX_ELEMENTS})")
            if isinstance(a, range) and len(a) > MAX_ELEMENTS:
                raise DsnetError(f"pickle asks {what} for a range of {len(a)} elements (limit {MAX_ELEMENTS})")
        return fn(*args)

    return guarded


def _reconstruct_guarded(reconstruct):
    """numpy's ``_reconstruct`` refusing shapes of more than :data:`MAX_ELEMENTS` elements."""

    def guarded(subtype, shape, dtype):
        n = 1
        for d in shape if isinstance(shape, tuple) else (shape,):
            if not isinstance(d, int) or d < 0:
                raise DsnetError(f"pickle asks numpy for an array of shape {shape!r}")
            n *= d
        if n > MAX_ELEMENTS:
            raise DsnetError(f"pickle asks numpy for an array of {n} elements (limit {MAX_ELEMENTS})")
        return reconstruct(subtype, shape, dtype)

    return guarded


def _prescan(data: bytes) -> None:
    """Walks the opcodes without running them: a truncated argument or a declared length beyond
    the data (``BINBYTES8`` claiming 2**62 bytes) fails here, before the unpickler would allocate
    it, and so does a stack deeper than :data:`MAX_STACK`."""
    depth, marks = 0, []
    try:
        with warnings.catch_warnings():  # genops decodes STRING escapes: a bad one warns
            warnings.simplefilter("ignore")
            ops = list(_opcodes(data))
        for op in ops:
            before = op.stack_before
            if pickletools.markobject in before:
                depth = marks.pop() if marks else 0
            else:
                depth -= len(before)
            if op.name == "MARK":
                marks.append(depth)
            else:
                depth += len(op.stack_after)
            if depth > MAX_STACK or len(marks) > MAX_STACK:
                raise DsnetError(f"pickle nests deeper than {MAX_STACK} stack entries")
    except DsnetError:
        raise
    except Exception as e:  # genops: ValueError on a truncated or unknown opcode
        raise DsnetError(f"not a readable model pickle ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else 'no detail'})") from None


def _opcodes(data: bytes):
    """The opcodes of ``data`` (their arguments are read and dropped)."""
    for op, _arg, _pos in pickletools.genops(data):
        yield op


def _check_graph(obj: Any) -> None:
    """Refuses containers nested deeper than :data:`MAX_NESTING` or containing themselves (memo
    tricks), without recursion."""
    seen_on_path = set()
    stack = [(obj, 0, False)]
    while stack:
        o, depth, leaving = stack.pop()
        if leaving:
            seen_on_path.discard(id(o))
            continue
        if isinstance(o, (ChumpyStandIn, SparseStandIn)):
            children = list(o.state.values())
        elif isinstance(o, dict):
            children = list(o.keys()) + list(o.values())
        elif isinstance(o, (list, tuple, set, frozenset)):
            children = list(o)
        else:
            continue
        if id(o) in seen_on_path:
            raise DsnetError("pickle holds a container that contains itself")
        if depth > MAX_NESTING:
            raise DsnetError(f"pickle nests containers deeper than {MAX_NESTING} levels")
        seen_on_path.add(id(o))
        stack.append((o, depth, True))
        stack.extend((c, depth + 1, False) for c in children)


class _OfficialUnpickler(pickle.Unpickler):
    """Restricted unpickler for official SMPL-family files (see the module docstring)."""

    def find_class(self, module: str, name: str):
        module, name = _key(module), _key(name)
        if module == "chumpy" or module.startswith("chumpy."):
            return _chumpy_class(module, name)
        if module.startswith("scipy.sparse"):
            return _sparse_class(module, name)
        if module == "numpy" and name in ("ndarray", "dtype"):
            return getattr(np, name)
        if module in ("numpy", "numpy.core.multiarray", "numpy._core.multiarray") and name == "dtype":
            return np.dtype
        if module in _NUMPY_MODULES and name in _NUMPY_NAMES:
            if name == "_reconstruct":
                return _reconstruct_guarded(_numpy_global(name))
            return _numpy_global(name)
        if module in ("numpy.dtypes",) and name.endswith("DType"):
            return getattr(importlib.import_module(module), name)
        if module in ("__builtin__", "builtins") and name in _BUILTIN_NAMES:
            if name in ("bytes", "bytearray", "range"):
                return _size_guarded(getattr(builtins, name), f"{module}.{name}")
            return getattr(builtins, name)
        if module in ("copy_reg", "copyreg") and name in ("_reconstructor", "__newobj__"):
            return getattr(copyreg, name)
        if module == "_codecs" and name == "encode":
            return codecs.encode
        if module == "collections" and name == "OrderedDict":
            import collections

            return collections.OrderedDict
        raise DsnetError(f"pickle refers to {module}.{name}, which an SMPL model file does not contain")


def load_pickle(data: bytes, label: str = "file") -> Dict[str, Any]:
    """The top-level dict of an official ``.pkl`` model file, with ``str`` keys.

    Raises :class:`DsnetError` if the bytes are not such a pickle.
    """
    try:
        _prescan(data)
        obj = _OfficialUnpickler(io.BytesIO(data), encoding="latin1").load()
        _check_graph(obj)
    except DsnetError as e:
        raise DsnetError(f"{label}: {e}") from None
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError, AttributeError, IndexError, KeyError, OverflowError, UnicodeDecodeError, MemoryError, ImportError, RecursionError) as e:
        raise DsnetError(f"{label}: not a readable model pickle ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else 'no detail'})") from None
    if not isinstance(obj, dict):
        raise DsnetError(f"{label}: the pickle holds a {type(obj).__name__}, not a dict of model arrays")
    return {_key(k): v for k, v in obj.items()}


def is_sparse(value: Any) -> bool:
    """True for a sparse matrix (our stand-in, or a real scipy matrix if one was passed in)."""
    return isinstance(value, SparseStandIn) or (hasattr(value, "tocoo") and hasattr(value, "nnz"))


def as_sparse(value: Any) -> Tuple[np.ndarray, np.ndarray, np.ndarray, Tuple[int, int]]:
    """COO triplets ``(rows, cols, values, shape)`` of a sparse matrix."""
    if isinstance(value, SparseStandIn):
        return value.coo()
    m = value.tocoo()
    return np.asarray(m.row), np.asarray(m.col), np.asarray(m.data), tuple(m.shape)


def as_array(value: Any) -> np.ndarray:
    """A dense numpy array of a pickled value (array, chumpy stand-in, sparse stand-in, list)."""
    if isinstance(value, ChumpyStandIn):
        return value.array
    if is_sparse(value):
        rows, cols, vals, shape = as_sparse(value)
        out = np.zeros(shape, dtype=np.float64)
        np.add.at(out, (rows, cols), vals)
        return out
    return np.asarray(value)
