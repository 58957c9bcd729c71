"""Helpers shared by the converter and exporter tests (paths, subprocess runs, file reading)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Dict, Sequence

import numpy as np

PYTHON_DIR = Path(__file__).resolve().parents[1]  # bindings/python
REPO = PYTHON_DIR.parents[1]
FIXTURES = REPO / "tests" / "fixtures"

if os.environ.get("DSNET_TEST_INSTALLED") != "1":  # else: the installed package (.ci/check-wheel)
    sys.path.insert(0, str(PYTHON_DIR))

from dsnet._format import SafetensorsFile  # noqa: E402


def library_available() -> bool:
    """True when the binding finds libdsnet (built, or named by DSNET_LIBRARY)."""
    import dsnet
    from dsnet import _library

    try:
        _library.library_path()
        return True
    except dsnet.Error:
        return False


def skip_without_library():
    """A pytest mark that skips a test when libdsnet is not built and DSNET_LIBRARY is not set."""
    import pytest

    return pytest.mark.skipif(not library_available(), reason="libdsnet not built and DSNET_LIBRARY not set")

_BLOCKER = '''raise ImportError("{name} must not be imported by dsnet's converters and exporters")\n'''


def blocked_modules_dir(root: Path, names: Sequence[str] = ("chumpy", "scipy", "torch")) -> Path:
    """A directory of packages that raise on import; put first on PYTHONPATH so that a
    subprocess fails loudly if the code under test imports any of them."""
    d = root / "blocked_modules"
    for name in names:
        pkg = d / name
        pkg.mkdir(parents=True, exist_ok=True)
        (pkg / "__init__.py").write_text(_BLOCKER.format(name=name))
    return d


def run_module(module: str, args: Sequence[str], blocked: Path = None) -> subprocess.CompletedProcess:
    """Run ``python -m module args`` with PYTHONPATH=bindings/python (after ``blocked``)."""
    source = [str(PYTHON_DIR)] if os.environ.get("DSNET_TEST_INSTALLED") != "1" else []
    paths = ([str(blocked)] if blocked else []) + source
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(paths)
    env.pop("PYTHONSTARTUP", None)
    return subprocess.run(
        [sys.executable, "-m", module, *map(str, args)],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


def assert_one_line_failure(result: subprocess.CompletedProcess, *needles: str) -> str:
    """The run failed with exactly one stderr line (no traceback) containing every needle."""
    assert result.returncode != 0, f"expected failure, got 0; stderr={result.stderr!r}"
    lines = result.stderr.splitlines()
    assert len(lines) == 1, f"expected one stderr line, got {len(lines)}: {result.stderr!r}"
    assert "Traceback" not in result.stderr
    for needle in needles:
        assert needle in lines[0], f"{needle!r} not in {lines[0]!r}"
    return lines[0]


def read(path) -> SafetensorsFile:
    """A safetensors file (BF16 understood)."""
    return SafetensorsFile.open(path)


def load_cases(path) -> Dict[str, np.ndarray]:
    """All arrays of a golden ``*.cases.safetensors`` file as float64/int arrays."""
    f = read(path)
    return {name: np.array(f.array(name)) for name in f.names()}


def csr_dense(f: SafetensorsFile, prefix: str, index: str, values: str, shape) -> np.ndarray:
    """The dense float64 matrix of a CSR stored under ``prefix`` in ``f``."""
    indptr = f.array(f"{prefix}.indptr").astype(np.int64)
    idx = f.array(f"{prefix}.{index}").astype(np.int64)
    val = f.array(f"{prefix}.{values}").astype(np.float64)
    assert indptr[0] == 0 and np.all(np.diff(indptr) >= 0) and indptr[-1] == idx.size == val.size
    out = np.zeros(shape)
    rows = np.repeat(np.arange(shape[0]), np.diff(indptr))
    np.add.at(out, (rows, idx), val)
    return out


def _rodrigues(r):
    """smplx's batch_rodrigues for one axis-angle (angle = |r + 1e-8|)."""
    theta = np.linalg.norm(r + 1e-8)
    k = r / theta
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * K + (1 - np.cos(theta)) * K @ K


def numpy_smpl(f, betas, pose, transl, offsets=None):
    """SMPL forward in float64 from a body file (reference LBS of DSNET_REFERENCE.md section 2);
    ``offsets`` [V,3] are added to the posed rest shape (joints from the shaped template alone)."""
    parents = json.loads(f.metadata["parents"])
    J = len(parents)
    template = f.array("template").astype(np.float64)
    V = template.shape[0]
    v_shaped = template + (betas @ f.array("shape_dirs").astype(np.float64)[: betas.size]).reshape(V, 3)
    joints = csr_dense(f, "joint_regressor", "indices", "values", (J, V)) @ v_shaped
    R = [_rodrigues(pose[3 * j : 3 * j + 3]) for j in range(J)]
    feat = np.concatenate([(R[j] - np.eye(3)).ravel() for j in range(1, J)])
    v_posed = v_shaped + (feat @ f.array("pose_dirs").astype(np.float64)).reshape(V, 3)
    if offsets is not None:
        v_posed = v_posed + offsets
    G = []
    for j in range(J):
        L = np.eye(4)
        L[:3, :3] = R[j]
        L[:3, 3] = joints[j] - (joints[parents[j]] if j else 0)
        G.append(L if j == 0 else G[parents[j]] @ L)
    A = np.stack(G)
    A[:, :3, 3] -= np.einsum("jab,jb->ja", A[:, :3, :3], joints)
    T = np.einsum("vj,jab->vab", csr_dense(f, "skinning", "joints", "weights", (V, J)), A)
    verts = np.einsum("vab,vb->va", T[:, :3, :3], v_posed) + T[:, :3, 3] + transl
    return verts, np.stack(G)[:, :3, 3] + transl
