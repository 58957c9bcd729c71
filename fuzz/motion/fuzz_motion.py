"""Fuzzes the Python motion readers of ``dsnet.motion`` (``load``, ``load_amass``, ``load_smpl``)
with atheris (libFuzzer for CPython; ``pip install atheris``).

Property: every input either loads into a valid :class:`dsnet.motion.Motion`
(``motion_corpus.motion_problem``: float32 poses ``[F, J, 3]`` with J the layout's joint count,
translations ``[F, 3]``, 1-D betas, all finite and within the runtime's limits, a frame rate in
the readers' range) or raises :class:`dsnet.motion.MotionError` with a message; any other
exception, a hang (libFuzzer ``-timeout``) or an allocation of 512 MB or more (an address-space
cap set at start: MemoryError; ``-rss_limit_mb`` for memory touched) is a finding.

Input layout: the first byte picks the reader (``b % 3``: ``load``, ``load_amass``,
``load_smpl``) and the container (``b // 3 % 3``):

* 0: the rest is the file's bytes, as is (zip structure, CRCs and deflate streams are fuzzed;
  most mutations stop at the zip layer);
* 1, 2: the rest is a list of members ``[u8 name length][name][u32 LE length][bytes]...``
  that the harness zips with correct CRCs, stored (1) or deflated (2), so mutations reach the
  ``.npy`` headers, dtypes, shapes and the readers' validation rules.

Usage (from the repository root; ``fuzz/corpus/motion`` is git-ignored)::

    PYTHONPATH=bindings/python python fuzz/motion/fuzz_motion.py --seed fuzz/corpus/motion
    nice -n 10 env PYTHONPATH=bindings/python python fuzz/motion/fuzz_motion.py \\
        fuzz/corpus/motion -max_total_time=3600 -rss_limit_mb=1024 -timeout=10

``--seed DIR`` writes the seeds (valid files from ``save_smpl`` / ``save_amass`` for every layout,
an AMASS SMPL-X file with split keys, the broken-file corpus of
bindings/python/tests/motion_corpus.py, each raw and as a member list) and exits.
"""

from __future__ import annotations

import sys

import atheris

# Instrumented for coverage: the readers, and the zip and .npy parsers they call (imported here
# first, so that atheris sees them).
with atheris.instrument_imports(include=["dsnet.motion", "zipfile", "numpy.lib._format_impl",
                                         "numpy.lib._npyio_impl"]):
    import zipfile

    import numpy.lib._format_impl  # noqa: F401
    import dsnet.motion as M

import io
import os
import resource
import struct
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bindings" / "python" / "tests"))
import motion_corpus  # noqa: E402 - the stable corpus (seeds) and the property of a loaded motion
from motion_corpus import motion_problem  # noqa: E402

READERS = (M.load, M.load_amass, M.load_smpl)
_TMP = Path(tempfile.gettempdir()) / f"dsnet-fuzz-motion-{os.getpid()}.npz"


def members_to_zip(data: bytes, compression: int) -> bytes:
    """The member list ``[u8 n][name][u32 len][bytes]...`` (truncated at the end of ``data``) as a zip."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression) as z:
        i = 0
        seen = set()
        while i < len(data):
            n = data[i]
            # zipfile cuts names at a NUL and cannot write an empty one
            name = data[i + 1:i + 1 + n].decode("utf-8", "replace").replace("\0", "") or "x"
            i += 1 + n
            (size,) = struct.unpack("<I", data[i:i + 4].ljust(4, b"\0"))
            i += 4
            body = data[i:i + size]
            i += size
            if name in seen:  # zipfile warns on duplicates; the raw mode covers them
                continue
            seen.add(name)
            z.writestr(name, body)
    return buf.getvalue()


def zip_to_members(raw: bytes) -> bytes:
    """The inverse of :func:`members_to_zip`, for seeding."""
    out = bytearray()
    with zipfile.ZipFile(io.BytesIO(raw)) as z:
        for info in z.infolist():
            name = info.filename.encode()[:255]
            body = z.read(info)
            out += bytes([len(name)]) + name + struct.pack("<I", len(body)) + body
    return bytes(out)


def one_input(data: bytes) -> None:
    if not data:
        return
    reader = READERS[data[0] % 3]
    container = data[0] // 3 % 3
    body = data[1:]
    if container == 1:
        body = members_to_zip(body, zipfile.ZIP_STORED)
    elif container == 2:
        body = members_to_zip(body, zipfile.ZIP_DEFLATED)
    _TMP.write_bytes(body)
    try:
        m = reader(_TMP)
    except M.MotionError as e:
        assert str(e), "MotionError without a message"
        return
    problem = motion_problem(m)
    assert problem is None, f"loaded an invalid motion: {problem}"


# ---------------------------------------------------------------------------------------------
# seeds


def _valid_motions():
    rng = np.random.default_rng(7)
    for layout, joints in M.LAYOUTS.items():
        for up, fps in (("y", 30.0), ("z", 120.0)):
            yield M.Motion(poses=rng.normal(0, 0.3, (4, joints, 3)), trans=rng.normal(0, 1, (4, 3)), fps=fps,
                           betas=rng.normal(0, 1, 10), gender="female", layout=layout, up=up)


def seed_files():
    """(name, bytes) of every seed file (whole files; the caller adds the reader/container byte)."""
    with tempfile.TemporaryDirectory() as tmp:
        return _seed_files(Path(tmp))


def _seed_files(tmp: Path):
    out = []
    for i, m in enumerate(_valid_motions()):
        for save, ext in ((M.save_smpl, "smpl"), (M.save_amass, "npz")):
            path = tmp / f"valid_{i}_{m.layout}.{ext}"
            save(path, m)
            out.append((path.name, path.read_bytes()))
            # the same arrays stored, not deflated: mutations of the raw file reach the .npy bytes
            with np.load(path) as f:
                arrays = {k: f[k] for k in f.files}
            buf = io.BytesIO()
            np.savez(buf, **arrays)
            out.append(("stored_" + path.name, buf.getvalue()))
    n = 4
    split = {"root_orient": np.zeros((n, 3)), "pose_body": np.full((n, 63), 0.1), "pose_hand": np.zeros((n, 90)),
             "pose_jaw": np.zeros((n, 3)), "pose_eye": np.zeros((n, 6)), "trans": np.zeros((n, 3)),
             "betas": np.zeros(16), "num_betas": np.array(10), "gender": np.array("male"),
             "mocap_frame_rate": np.array(60.0)}
    buf = io.BytesIO()
    np.savez(buf, **split)
    out.append(("amass_smplx_split.npz", buf.getvalue()))
    for path, _ in motion_corpus.write_corpus(tmp / "corpus"):
        out.append(("corpus_" + path.name, path.read_bytes()))
    return out


def write_seeds(folder) -> int:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    count = 0
    for name, raw in seed_files():
        variants = [(0, raw)]
        try:
            members = zip_to_members(raw)
            variants += [(1, members), (2, members)]
        except Exception:  # noqa: BLE001 - a broken corpus file has no member list: raw only
            pass
        for container, body in variants:
            for reader in range(3):
                (folder / f"{name}.r{reader}c{container}").write_bytes(bytes([container * 3 + reader]) + body)
                count += 1
    return count


def main():
    if len(sys.argv) >= 3 and sys.argv[1] == "--seed":
        print(write_seeds(sys.argv[2]), "seeds in", sys.argv[2])
        return
    # A cap on the address space 512 MB above what the interpreter has mapped now: an allocation of
    # that much (e.g. numpy's array for a header that claims a huge shape, allocated before the data
    # is read) raises MemoryError, which no reader catches, so it is reported as a crash even where
    # Linux would have overcommitted it. -rss_limit_mb catches memory actually touched.
    vm = int(next(line.split()[1] for line in open("/proc/self/status") if line.startswith("VmSize:"))) * 1024
    resource.setrlimit(resource.RLIMIT_AS, (vm + (512 << 20), resource.getrlimit(resource.RLIMIT_AS)[1]))
    try:
        atheris.Setup(sys.argv, one_input)
        atheris.Fuzz()
    finally:
        _TMP.unlink(missing_ok=True)


if __name__ == "__main__":
    main()
