"""Hostile files through the Python binding: seeded mutations of the body, dynamics and state-blob
fixtures (v1 from tests/fixtures, v2 saved by a warmed demo character) -- truncations, header
length edits, bit flips in the JSON header and in the data, and byte splices -- at least 200 per
kind. Each is refused with a :class:`dsnet.Error` whose message is one non-empty line, or (a
mutation the format cannot detect, e.g. in tensor data) loads; nothing crashes, and a refused
restore leaves the character as it was. The Rust and C API replay the larger corpora of
tests/formats.
"""

from __future__ import annotations

import random
import struct
import sys
from pathlib import Path

import numpy as np
import pytest

PYTHON_DIR = Path(__file__).resolve().parents[1]
FIXTURES = PYTHON_DIR.parents[1] / "tests" / "fixtures"
sys.path.insert(0, str(PYTHON_DIR))

import dsnet  # noqa: E402
from dsnet_testutil import skip_without_library  # noqa: E402

pytestmark = skip_without_library()

PER_KIND = 220


def mutants(data: bytes, seed: int, n: int = PER_KIND):
    """``n`` seeded mutations of ``data`` (the first 8 bytes are a safetensors header length)."""
    rng = random.Random(seed)
    header = struct.unpack("<Q", data[:8])[0] if len(data) >= 8 else 0
    for i in range(n):
        d = bytearray(data)
        kind = i % 6
        if kind == 0:
            del d[rng.randrange(len(d)):]
        elif kind == 1:
            d[:8] = struct.pack("<Q", rng.choice([0, 1, header - 1, header + 1, len(d), 1 << 40, 2**64 - 1]))
        elif kind == 2:
            at = 8 + rng.randrange(max(1, min(header, len(d) - 8)))
            d[at] ^= 1 << rng.randrange(8)
        elif kind == 3:
            at = rng.randrange(len(d))
            d[at] = rng.randrange(256)
        elif kind == 4:
            at = 8 + rng.randrange(max(1, min(header, len(d) - 8)))
            d[at:at] = rng.choice([b"{", b"}", b"\"", b",", b"[9999999999999]", b"\x00", b"\xff\xfe"])
        else:
            a, b = sorted(rng.randrange(len(d)) for _ in range(2))
            d[a:b] = d[a:b][::-1]
        yield bytes(d)


def one_line_error(e: BaseException) -> str:
    msg = str(e)
    assert msg and "\n" not in msg, repr(msg)
    return msg


@pytest.mark.parametrize("fixture", ["body_small.body.safetensors", "research_small.body.safetensors"])
def test_hostile_body_files(fixture):
    data = (FIXTURES / fixture).read_bytes()
    refused = loaded = 0
    for i, d in enumerate(mutants(data, seed=11)):
        try:
            m = dsnet.Model(body=d)
        except dsnet.Error as e:
            one_line_error(e)
            refused += 1
            continue
        loaded += 1
        c = m.character()
        c.step(np.zeros(3 * len(m.parents), np.float32))
        m.close()
    print(f"{fixture}: {refused} refused, {loaded} loaded")
    assert refused + loaded == PER_KIND and refused > PER_KIND // 2


def test_hostile_dynamics_files():
    body = (FIXTURES / "research_small.body.safetensors").read_bytes()
    data = (FIXTURES / "research_small.dsnet.safetensors").read_bytes()
    refused = loaded = 0
    for d in mutants(data, seed=12):
        try:
            m = dsnet.Model(body=body, dynamics=d)
        except dsnet.Error as e:
            one_line_error(e)
            refused += 1
            continue
        loaded += 1
        c = m.character()
        for _ in range(3):
            c.step(np.zeros(3 * len(m.parents), np.float32))
        m.close()
    print(f"research_small dynamics: {refused} refused, {loaded} loaded")
    assert refused + loaded == PER_KIND and refused > PER_KIND // 2


def resign(blob: bytearray) -> None:
    """FNV-1a 64 over all but the last 8 bytes, stored in them (docs/FORMAT.md section 3)."""
    h = 0xCBF29CE484222325
    for b in blob[:-8]:
        h = ((h ^ b) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    blob[-8:] = struct.pack("<Q", h)


@pytest.mark.parametrize("version", [1, 2])
def test_hostile_state_blobs(version):
    m = dsnet.Model(dynamics="demo-z8")  # the generated weights: the v1 fixture was saved on them
    j = len(m.parents)
    c = m.character()
    if version == 1:
        blob = (FIXTURES / "state_v1_demo_z8.bin").read_bytes()
        c.restore_state(blob)
    else:
        for f in range(4):
            c.step(np.full(3 * j, 0.05 * f, np.float32))
        blob = c.save_state()
    before = (c.save_state(), c.vertices.tobytes())
    rng = random.Random(13 + version)
    refused = restored = 0
    for i in range(PER_KIND):
        d = bytearray(blob)
        at = rng.randrange(min(len(d), 160)) if i % 2 else rng.randrange(len(d))
        d[at] ^= 1 << rng.randrange(8)
        if i % 3 == 0:
            del d[rng.randrange(len(d)):]
        elif i % 3 == 1:
            resign(d)  # past the checksum: the field checks must catch it
        target = c.copy()
        try:
            target.restore_state(bytes(d))
        except dsnet.Error as e:
            one_line_error(e)
            refused += 1
            assert (target.save_state(), target.vertices.tobytes()) == before, f"mutant {i} changed the character"
            continue
        restored += 1
        target.step(np.zeros(3 * j, np.float32))
        assert np.isfinite(target.vertices).all()
    print(f"state blob v{version}: {refused} refused, {restored} restored")
    assert refused + restored == PER_KIND and refused > PER_KIND // 2
    m.close()
