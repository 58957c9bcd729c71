"""Convert official SMPL, SMPL+H and SMPL-X model files to libdsnet body files.

Command line::

    python -m dsnet.convert smpl IN.(npz|pkl) -o OUT.body.safetensors
        [--family smpl|smplh|smplx|custom] [--dtype f32|f16|bf16|int8] [--betas N] [--expression N]

``IN`` is an official ``.npz`` or ``.pkl`` file (the v1.0 ``.pkl`` files whose arrays are chumpy
objects included; chumpy is not needed, nor is scipy). The output follows docs/FORMAT.md,
section 1. On failure the tool exits non-zero with exactly one line on stderr naming the problem.

Python API: :func:`read_official` (the raw arrays of a file), :func:`build_body` (a validated
:class:`BodyFile` from them) and :func:`convert` (file to file).
"""

from __future__ import annotations

import os
import zipfile
from dataclasses import dataclass
from typing import Any, Dict, List, Mapping, Optional, Sequence

import numpy as np

from . import _pickle
from ._format import (
    BODY_FORMAT,
    FORMAT_VERSION,
    WEIGHT_STORAGES,
    ArgumentParser,
    Csr,
    DsnetError,
    Tensor,
    csr_from_coo,
    csr_from_dense,
    f32_tensor,
    i32_tensor,
    json_metadata,
    run_cli,
    serialize_safetensors,
    weight_tensor,
    write_file_atomically,
)

# --------------------------------------------------------------------------------------------
# Families
# --------------------------------------------------------------------------------------------

#: The converter's ``--dtype`` values: the weight storages, and ``int8`` (the pose blend shapes as
#: symmetric int8 with one f32 scale per output coordinate, ``pose_dirs.scales``; the shape
#: directions stay f32), docs/FORMAT.md section 1.
BODY_STORAGES = (*WEIGHT_STORAGES, "int8")

#: The tensor of the int8 pose blend shapes' per-column scales.
POSE_DIRS_SCALES = "pose_dirs.scales"


def int8_per_column(array, name: str = "pose_dirs"):
    """``(q, scales)``: ``array`` ([rows, cols], rounded to float32 first) as symmetric int8 with
    one float32 scale per column, exactly as the Rust loader's ``WeightStorage::Int8`` quantizes
    (``scale = max |w| / 127`` in float32, 1.0 for a zero column; ``q = round(w / scale)``, ties
    away from zero, clamped to -127..127). So a converted file holds the bits ``Int8`` gives at load.
    """
    a = np.frombuffer(f32_tensor(array, name).data, dtype="<f4").reshape(np.shape(array))
    if a.ndim != 2:
        raise DsnetError(f"{name}: int8 needs a 2-D array, got shape {list(a.shape)}")
    m = np.abs(a).max(axis=0) if a.shape[0] else np.zeros(a.shape[1], np.float32)
    s = (m / np.float32(127.0)).astype(np.float32)
    s = np.where((s > 0) & (s >= np.finfo(np.float32).tiny), s, np.float32(1.0)).astype(np.float32)
    r = (a / s).astype(np.float32).astype(np.float64)  # the float32 quotient, then exact rounding
    q = np.clip(np.sign(r) * np.floor(np.abs(r) + 0.5), -127, 127).astype(np.int8)
    return q, s


#: SMPL's 24 joints.
SMPL_JOINT_NAMES: List[str] = [
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar",
    "right_collar", "head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_wrist", "right_wrist", "left_hand", "right_hand",
]  # fmt: skip

_BODY_22 = SMPL_JOINT_NAMES[:22]
_FINGERS = [f"{finger}{k}" for finger in ("index", "middle", "pinky", "ring", "thumb") for k in (1, 2, 3)]
_LEFT_HAND = [f"left_{n}" for n in _FINGERS]
_RIGHT_HAND = [f"right_{n}" for n in _FINGERS]

#: SMPL+H's 52 joints, as the smplx package names them (body, left hand, right hand).
SMPLH_JOINT_NAMES: List[str] = _BODY_22 + _LEFT_HAND + _RIGHT_HAND

#: SMPL-X's 55 joints, as the smplx package names them (body, jaw and eyes, hands).
SMPLX_JOINT_NAMES: List[str] = _BODY_22 + ["jaw", "left_eye_smplhf", "right_eye_smplhf"] + _LEFT_HAND + _RIGHT_HAND

FAMILY_JOINT_NAMES: Dict[str, List[str]] = {
    "smpl": SMPL_JOINT_NAMES,
    "smplh": SMPLH_JOINT_NAMES,
    "smplx": SMPLX_JOINT_NAMES,
}

#: Vertex counts of the official meshes (a sanity check on the joint-count detection).
FAMILY_VERTICES: Dict[str, int] = {"smpl": 6890, "smplh": 6890, "smplx": 10475}

FAMILIES = ("smpl", "smplh", "smplx", "custom")

#: smplx's split of an SMPL-X ``shapedirs``: with more than this many columns the first 300 are
#: shape and the rest expression, otherwise the first 10 are shape (as the smplx package does).
SMPLX_SHAPE_SPACE_DIM = 300
SMPLX_SMALL_SHAPE_DIM = 10

#: Largest tolerated deviation of a vertex's skinning-weight sum from 1 (as the Rust loader).
WEIGHT_SUM_TOLERANCE = 1e-4

#: Official ``kintree_table`` root-parent sentinels (uint32 -1, stored in int64 or uint32).
_PARENT_SENTINELS = (-1, 2**32 - 1, 2**64 - 1)


def detect_family(num_joints: int, num_vertices: int) -> str:
    """The family of a body with this many joints and vertices.

    The joint count decides (24 SMPL, 52 SMPL+H, 55 SMPL-X, else custom). The vertex count is a
    sanity check: a count that is official for a *different* family is contradictory and refused;
    other counts (synthetic test bodies) are accepted.
    """
    by_joints = {len(v): k for k, v in FAMILY_JOINT_NAMES.items()}
    family = by_joints.get(num_joints, "custom")
    if family != "custom" and num_vertices != FAMILY_VERTICES[family]:
        others = sorted({f for f, n in FAMILY_VERTICES.items() if n == num_vertices and f != family})
        if others:
            raise DsnetError(
                f"{num_joints} joints say {family} but {num_vertices} vertices say {others[0]}; "
                "pass --family to choose"
            )
    return family


# --------------------------------------------------------------------------------------------
# Reading the official files
# --------------------------------------------------------------------------------------------


def read_official(path: str) -> Dict[str, Any]:
    """The arrays of an official ``.npz`` or ``.pkl`` model file, by their official names.

    The kind is recognised from the content (a zip archive is an ``.npz``, anything else is tried
    as a pickle). Values are numpy arrays, or for pickles possibly chumpy/sparse stand-ins (see
    :mod:`dsnet._pickle`); use :func:`dsnet._pickle.as_array`.
    """
    label = os.path.basename(path)
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as e:
        raise DsnetError(f"cannot read {path}: {e.strerror or e}") from None
    if data[:4] == b"PK\x03\x04" or data[:4] == b"PK\x05\x06":
        return _read_npz(path, label)
    if data[:1] not in (b"\x80", b"(", b"}", b"]"):  # protocol 2+ header, or protocol 0/1 openers
        raise DsnetError(f"{label}: not an official model file (neither .npz nor .pkl)")
    return _pickle.load_pickle(data, label)


class _LazyNpz(dict):
    """The arrays of an ``.npz``, read on first access (files carry extra arrays we skip)."""

    def __init__(self, npz, label):
        super().__init__()
        self._npz = npz
        self._label = label
        for name in npz.files:
            dict.__setitem__(self, name, None)

    def __getitem__(self, name):
        value = dict.__getitem__(self, name)
        if value is None:
            try:
                value = self._npz[name]
            except ValueError as e:
                raise DsnetError(f"{self._label}: array {name!r} cannot be read ({str(e).splitlines()[0]})") from None
            except (OSError, zipfile.BadZipFile, EOFError) as e:
                raise DsnetError(f"{self._label}: array {name!r} is damaged ({e})") from None
            dict.__setitem__(self, name, value)
        return value

    def get(self, name, default=None):
        return self[name] if name in self else default


def _read_npz(path: str, label: str) -> Dict[str, Any]:
    try:
        npz = np.load(path, allow_pickle=False)
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as e:
        raise DsnetError(f"{label}: not a readable .npz ({e})") from None
    if not hasattr(npz, "files"):
        raise DsnetError(f"{label}: a single .npy array, not an .npz model file")
    return _LazyNpz(npz, label)


# --------------------------------------------------------------------------------------------
# Validated body
# --------------------------------------------------------------------------------------------


@dataclass
class BodyFile:
    """A body model as docs/FORMAT.md section 1 stores it, in float64 before storage rounding."""

    family: str
    joint_names: List[str]
    parents: List[int]
    template: np.ndarray  # [V, 3]
    shape_dirs: np.ndarray  # [B + E, 3V]
    num_betas: int
    num_expression: int
    pose_dirs: np.ndarray  # [P, 3V]
    joint_regressor: Csr  # [J, V]
    skinning: Csr  # [V, J]
    triangles: np.ndarray  # [F, 3] int
    storage: str = "f32"
    source: Optional[str] = None

    @property
    def num_vertices(self) -> int:
        """V."""
        return int(self.template.shape[0])

    @property
    def num_joints(self) -> int:
        """J."""
        return len(self.parents)

    def tensors(self) -> Dict[str, Tensor]:
        """The file's tensors, in file order."""
        out: Dict[str, Tensor] = {"template": f32_tensor(self.template, "template")}
        if self.storage == "int8":
            q, scales = int8_per_column(self.pose_dirs)
            out["shape_dirs"] = f32_tensor(self.shape_dirs, "shape_dirs")
            out["pose_dirs"] = Tensor("I8", tuple(q.shape), np.ascontiguousarray(q).tobytes())
            out[POSE_DIRS_SCALES] = Tensor("F32", (int(scales.size),), scales.astype("<f4").tobytes())
        else:
            out["shape_dirs"] = weight_tensor(self.shape_dirs, self.storage, "shape_dirs")
            out["pose_dirs"] = weight_tensor(self.pose_dirs, self.storage, "pose_dirs")
        out.update(self.joint_regressor.tensors("joint_regressor"))
        out.update(self.skinning.tensors("skinning", index_name="joints", value_name="weights"))
        out["triangles"] = i32_tensor(self.triangles, "triangles")
        return out

    def metadata(self) -> Dict[str, str]:
        """The file's ``__metadata__`` (all strings)."""
        meta = {
            "format": BODY_FORMAT,
            "format_version": FORMAT_VERSION,
            "family": self.family,
            "joint_names": json_metadata(self.joint_names),
            "parents": json_metadata([int(p) for p in self.parents]),
            "num_betas": str(self.num_betas),
            "num_expression": str(self.num_expression),
        }
        if self.source:
            meta["source"] = self.source
        return meta

    def to_bytes(self) -> bytes:
        """The serialized ``.body.safetensors`` file."""
        return serialize_safetensors(self.tensors(), self.metadata())


def _get(raw: Mapping[str, Any], name: str, label: str) -> Any:
    if name not in raw:
        raise DsnetError(f"{label}: missing array {name!r}")
    return raw[name]


def _dense(raw: Mapping[str, Any], name: str, label: str, ndim: Sequence[int]) -> np.ndarray:
    """A required dense array, real-valued and finite, with one of the allowed ranks."""
    try:
        a = _pickle.as_array(_get(raw, name, label))
    except DsnetError as e:
        raise DsnetError(f"{label}: {name}: {e}") from None
    if a.dtype.kind not in "biuf":
        raise DsnetError(f"{label}: {name} is not numeric (dtype {a.dtype})")
    if a.ndim not in ndim:
        raise DsnetError(f"{label}: {name} has shape {list(a.shape)}, expected {' or '.join(f'{n}-D' for n in ndim)}")
    a = a.astype(np.float64) if a.dtype.kind == "f" else a
    if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
        raise DsnetError(f"{label}: {name} contains non-finite values")
    return a


def _parents(kintree: np.ndarray, num_joints: int, label: str) -> List[int]:
    """Parents from ``kintree_table`` row 0 (root sentinel read as -1), mapped through row 1's
    joint ids, and checked to be a tree rooted at joint 0 with parent < child."""
    if kintree.ndim != 2 or kintree.shape[0] != 2 or kintree.shape[1] != num_joints:
        raise DsnetError(f"{label}: kintree_table has shape {list(kintree.shape)}, expected [2, {num_joints}]")
    if kintree.dtype.kind not in "iu":
        if not np.all(np.isfinite(kintree)) or not np.all(kintree == np.round(kintree)):
            raise DsnetError(f"{label}: kintree_table holds non-integer values")
    # uint32/uint64 sentinels stay recognisable: tolist() gives exact Python ints.
    table = kintree.tolist() if kintree.dtype.kind in "iu" else np.round(kintree).astype(np.int64).tolist()
    ids = table[1]
    column_of = {joint_id: col for col, joint_id in enumerate(ids)}
    if len(column_of) != num_joints:
        raise DsnetError(f"{label}: kintree_table row 1 repeats a joint id")
    parents: List[int] = []
    for j, p in enumerate(table[0]):
        if j == 0:
            if p not in _PARENT_SENTINELS:
                raise DsnetError(f"{label}: kintree_table: joint 0 must be the root (parent {p})")
            parents.append(-1)
            continue
        if p not in column_of:
            raise DsnetError(f"{label}: kintree_table: joint {j} has unknown parent id {p}")
        parent = column_of[p]
        if not 0 <= parent < j:
            raise DsnetError(f"{label}: kintree_table: joint {j} has parent {parent}; parents must precede children")
        parents.append(parent)
    return parents


def _sparse_or_dense(raw: Mapping[str, Any], name: str, label: str, shape) -> Csr:
    """A [rows, cols] matrix (dense or sparse in the file) as CSR keeping every non-zero."""
    value = _get(raw, name, label)
    if _pickle.is_sparse(value):
        try:
            rows, cols, vals, got = _pickle.as_sparse(value)
        except DsnetError as e:
            raise DsnetError(f"{label}: {name}: {e}") from None
        if tuple(got) != tuple(shape):
            raise DsnetError(f"{label}: {name} has shape {list(got)}, expected {list(shape)}")
        return csr_from_coo(rows, cols, vals, shape, f"{label}: {name}")
    a = _dense(raw, name, label, (2,))
    if tuple(a.shape) != tuple(shape):
        raise DsnetError(f"{label}: {name} has shape {list(a.shape)}, expected {list(shape)}")
    return csr_from_dense(a, f"{label}: {name}")


def build_body(
    raw: Mapping[str, Any],
    *,
    label: str = "model",
    family: Optional[str] = None,
    storage: str = "f32",
    betas: Optional[int] = None,
    expression: Optional[int] = None,
    source: Optional[str] = None,
) -> BodyFile:
    """Validate the official arrays ``raw`` and lay them out as a :class:`BodyFile`.

    ``family`` overrides detection; ``storage`` is the blend shapes' storage (f32, f16, bf16, or
    int8: the pose blend shapes only, with per-column scales; see :func:`int8_per_column`);
    ``betas`` keeps the first N shape components (default all); ``expression`` keeps the first N
    SMPL-X expression components (default all; SMPL-X only). Everything the Rust loader checks is
    checked here, so a file this writes loads.
    """
    if storage not in BODY_STORAGES:
        raise DsnetError(f"unknown --dtype {storage!r} (expected f32, f16, bf16 or int8)")
    if family is not None and family not in FAMILIES:
        raise DsnetError(f"unknown --family {family!r} (expected one of {', '.join(FAMILIES)})")

    template = _dense(raw, "v_template", label, (2,))
    if template.shape[1] != 3 or template.shape[0] == 0:
        raise DsnetError(f"{label}: v_template has shape {list(template.shape)}, expected [V, 3]")
    V = template.shape[0]

    weights = _dense(raw, "weights", label, (2,))
    if weights.shape[0] != V or weights.shape[1] == 0:
        raise DsnetError(f"{label}: weights has shape {list(weights.shape)}, expected [{V}, J]")
    J = weights.shape[1]

    kintree = _pickle.as_array(_get(raw, "kintree_table", label))
    parents = _parents(np.asarray(kintree), J, label)

    detected = detect_family(J, V) if family is None else family
    if detected != "custom" and len(FAMILY_JOINT_NAMES[detected]) != J:
        raise DsnetError(f"--family {detected} needs {len(FAMILY_JOINT_NAMES[detected])} joints, {label} has {J}")
    joint_names = list(FAMILY_JOINT_NAMES[detected]) if detected != "custom" else [f"joint_{i}" for i in range(J)]

    shapedirs = _dense(raw, "shapedirs", label, (3,))
    if shapedirs.shape[:2] != (V, 3):
        raise DsnetError(f"{label}: shapedirs has shape {list(shapedirs.shape)}, expected [{V}, 3, B]")
    total = shapedirs.shape[2]
    if detected == "smplx":
        split = SMPLX_SHAPE_SPACE_DIM if total > SMPLX_SHAPE_SPACE_DIM else min(SMPLX_SMALL_SHAPE_DIM, total)
    else:
        split = total
    shape_avail, expr_avail = split, total - split
    num_betas = shape_avail if betas is None else int(betas)
    if not 1 <= num_betas <= shape_avail:
        raise DsnetError(f"--betas {num_betas}: {label} has {shape_avail} shape components (choose 1..{shape_avail})")
    if detected != "smplx" and expression:
        raise DsnetError(f"--expression {expression}: only SMPL-X files have expression directions ({label} is {detected})")
    num_expr = expr_avail if expression is None else int(expression)
    if not 0 <= num_expr <= expr_avail:
        raise DsnetError(f"--expression {num_expr}: {label} has {expr_avail} expression components (choose 0..{expr_avail})")
    kept = np.concatenate([shapedirs[:, :, :num_betas], shapedirs[:, :, split : split + num_expr]], axis=2)
    shape_dirs = kept.reshape(3 * V, -1).T

    P = 9 * (J - 1)
    posedirs = _dense(raw, "posedirs", label, (2, 3))
    if posedirs.ndim == 3 and posedirs.shape == (V, 3, P):
        posedirs = posedirs.reshape(3 * V, P)
    elif posedirs.ndim == 2 and posedirs.shape == (3 * V, P):
        pass
    else:
        raise DsnetError(f"{label}: posedirs has shape {list(posedirs.shape)}, expected [{V}, 3, {P}]")
    pose_dirs = posedirs.T

    joint_regressor = _sparse_or_dense(raw, "J_regressor", label, (J, V))

    weights32 = weights.astype(np.float32).astype(np.float64)
    sums = weights32.sum(axis=1)
    worst = int(np.argmax(np.abs(sums - 1.0)))
    if abs(sums[worst] - 1.0) > WEIGHT_SUM_TOLERANCE:
        raise DsnetError(f"{label}: skinning weights of vertex {worst} sum to {sums[worst]:.6g}, not 1 (within {WEIGHT_SUM_TOLERANCE:g})")
    skinning = csr_from_dense(weights, f"{label}: weights")

    f = _dense(raw, "f", label, (2,))
    if f.shape[1] != 3 or f.shape[0] == 0:
        raise DsnetError(f"{label}: f has shape {list(f.shape)}, expected [F, 3]")
    if f.dtype.kind == "f" and not np.all(f == np.round(f)):
        raise DsnetError(f"{label}: f holds non-integer vertex indices")
    triangles = f.astype(np.int64)
    if triangles.min() < 0 or triangles.max() >= V:
        raise DsnetError(f"{label}: f refers to vertex {int(triangles.max() if triangles.max() >= V else triangles.min())}, outside 0..{V - 1}")

    return BodyFile(
        family=detected,
        joint_names=joint_names,
        parents=parents,
        template=template,
        shape_dirs=shape_dirs,
        num_betas=num_betas,
        num_expression=num_expr,
        pose_dirs=pose_dirs,
        joint_regressor=joint_regressor,
        skinning=skinning,
        triangles=triangles,
        storage=storage,
        source=source,
    )


def convert(
    input_path: str,
    output_path: str,
    *,
    family: Optional[str] = None,
    storage: str = "f32",
    betas: Optional[int] = None,
    expression: Optional[int] = None,
) -> BodyFile:
    """Convert an official model file to a ``.body.safetensors`` file; returns the body written."""
    if os.path.abspath(input_path) == os.path.abspath(output_path):
        raise DsnetError("the output would overwrite the input")
    raw = read_official(input_path)
    label = os.path.basename(input_path)
    body = build_body(raw, label=label, family=family, storage=storage, betas=betas, expression=expression, source=label)
    write_file_atomically(output_path, body.to_bytes())
    return body


# --------------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------------


def _parser() -> ArgumentParser:
    parser = ArgumentParser(prog="python -m dsnet.convert", description="Convert official body model files to libdsnet's formats.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=ArgumentParser)
    sub.required = True
    smpl = sub.add_parser("smpl", help="an official SMPL / SMPL+H / SMPL-X .npz or .pkl to a .body.safetensors")
    smpl.add_argument("input", metavar="IN", help="official .npz or .pkl model file")
    smpl.add_argument("-o", "--output", required=True, metavar="OUT", help="output .body.safetensors")
    smpl.add_argument("--family", choices=FAMILIES, help="override the family detected from the joint count")
    smpl.add_argument("--dtype", choices=sorted(BODY_STORAGES), default="f32", help="storage of shape_dirs and pose_dirs (default f32; int8: pose_dirs only, with per-column scales)")
    smpl.add_argument("--betas", type=int, metavar="N", help="keep the first N shape components (default all)")
    smpl.add_argument("--expression", type=int, metavar="N", help="SMPL-X: keep the first N expression components (default all)")
    return parser


def _main(argv: Optional[Sequence[str]]) -> None:
    args = _parser().parse_args(argv)
    if args.command == "smpl":
        convert(args.input, args.output, family=args.family, storage=args.dtype, betas=args.betas, expression=args.expression)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Command-line entry point; returns the exit status."""
    return run_cli(_main, argv, "dsnet.convert")


if __name__ == "__main__":
    raise SystemExit(main())
