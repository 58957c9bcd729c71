"""The restricted unpickler of ``dsnet.convert`` (``dsnet._pickle.load_pickle``) is a security
boundary: official SMPL ``.pkl`` files are pickles, and a pickle from someone else must not run
code or exhaust memory. Each hostile pickle below is refused with a :class:`DsnetError` whose
message names the problem, and runs nothing (the code-execution cases would create a marker
file). ``test_mutations_of_a_real_pickle`` is the mutation-loop fuzz (``DSNET_PICKLE_MUTATIONS``
cases, default 400; docs/RELIABILITY.md records a long run).
"""

from __future__ import annotations

import os
import pickle
import random
import struct
import sys
from pathlib import Path

import pytest

PYTHON_DIR = Path(__file__).resolve().parents[1]  # bindings/python
FIXTURES = PYTHON_DIR.parents[1] / "tests" / "fixtures"
sys.path.insert(0, str(PYTHON_DIR))

from dsnet._format import DsnetError  # noqa: E402
from dsnet._pickle import MAX_ELEMENTS, MAX_NESTING, load_pickle  # noqa: E402


def proto2(*ops: bytes) -> bytes:
    """A protocol-2 pickle of the given opcodes, then STOP."""
    return b"\x80\x02" + b"".join(ops) + b"."


def glob(module: str, name: str) -> bytes:
    return b"c" + module.encode() + b"\n" + name.encode() + b"\n"


def text(s: str) -> bytes:
    b = s.encode()
    return b"X" + struct.pack("<I", len(b)) + b  # BINUNICODE


def long8(n: int) -> bytes:
    raw = n.to_bytes((n.bit_length() + 8) // 8, "little", signed=True)
    return b"\x8a" + bytes([len(raw)]) + raw  # LONG1


HUGE = 100_000_000_000


def code_cases(marker: Path):
    """(name, pickle, message needle): pickles that would run a command creating ``marker``."""
    cmd = text(f"touch {marker}")
    return [
        ("os.system", proto2(glob("os", "system"), cmd, b"\x85R"), "os.system"),
        ("posix.system", proto2(glob("posix", "system"), cmd, b"\x85R"), "posix.system"),
        ("builtins.eval", proto2(glob("builtins", "eval"), text(f"open({str(marker)!r}, 'w')"), b"\x85R"), "builtins.eval"),
        ("__builtin__.exec", proto2(glob("__builtin__", "exec"), text("import os"), b"\x85R"), "__builtin__.exec"),
        ("builtins.getattr", proto2(glob("builtins", "getattr"), glob("builtins", "dict"), text("x"), b"\x86R"), "builtins.getattr"),
        ("subprocess.Popen", proto2(glob("subprocess", "Popen"), text("touch"), text(str(marker)), b"\x86\x85R"), "subprocess.Popen"),
        # A forbidden call nested inside the arguments of an allowed one (list(os.system(...))).
        ("nested reduce", proto2(glob("builtins", "list"), glob("os", "system"), cmd, b"\x85R\x85R"), "os.system"),
        # Inside a dict that looks like a model file.
        ("inside a model dict", proto2(b"}", text("v_template"), glob("os", "system"), cmd, b"\x85Rs"), "os.system"),
        # The class of a NEWOBJ/INST: an arbitrary class's constructor.
        ("NEWOBJ of a forbidden class", proto2(glob("subprocess", "Popen"), text("touch"), b"\x85\x81"), "subprocess.Popen"),
        ("INST opcode", b"(" + cmd[0:0] + b"S'touch'\nios\nsystem\n.", "os.system"),
        # Allowed-looking names in a module that is not numpy.
        ("lookalike module", proto2(glob("numpy.testing", "_reconstruct"), b")R"), "numpy.testing._reconstruct"),
        ("copyreg with a forbidden class", proto2(glob("copy_reg", "_reconstructor"), glob("os", "system"), glob("__builtin__", "object"), b"N\x87R"), "os.system"),
        # STACK_GLOBAL (protocol 4) spelling.
        ("STACK_GLOBAL", b"\x80\x04" + text("os") + text("system") + b"\x93" + cmd + b"\x85R.", "os.system"),
    ]


@pytest.mark.parametrize("index", range(13))
def test_code_execution_is_refused_and_runs_nothing(tmp_path, index):
    marker = tmp_path / "ran"
    name, data, needle = code_cases(marker)[index]
    with pytest.raises(DsnetError) as e:
        load_pickle(data, "hostile.pkl")
    assert needle in str(e.value), (name, str(e.value))
    assert str(e.value).startswith("hostile.pkl: "), str(e.value)
    assert not marker.exists(), f"{name}: the pickle ran a command"


RESOURCE_CASES = [
    ("BINBYTES8 claiming 2**62 bytes", b"\x80\x04\x8e" + struct.pack("<Q", 1 << 62) + b"abc.", "not a readable model pickle"),
    ("BINUNICODE8 claiming 2**62 bytes", b"\x80\x04\x8d" + struct.pack("<Q", 1 << 62) + b"abc.", "not a readable model pickle"),
    ("BINSTRING claiming 2 GB", proto2(b"T" + struct.pack("<i", 2**31 - 1) + b"abc"), "not a readable model pickle"),
    ("FRAME claiming 2**62 bytes", b"\x80\x04\x95" + struct.pack("<Q", 1 << 62) + b"N.", "not a readable model pickle"),
    ("bytes(1e11)", proto2(glob("__builtin__", "bytes"), long8(HUGE), b"\x85R"), f"limit {MAX_ELEMENTS}"),
    ("bytearray(1e11)", proto2(glob("builtins", "bytearray"), long8(HUGE), b"\x85R"), f"limit {MAX_ELEMENTS}"),
    ("list(range(1e11))", proto2(glob("builtins", "list"), glob("builtins", "range"), long8(HUGE), b"\x85R\x85R"), f"limit {MAX_ELEMENTS}"),
    ("numpy _reconstruct of 1e11 elements", proto2(glob("numpy.core.multiarray", "_reconstruct"), glob("numpy", "ndarray"), long8(HUGE), b"\x85", b"U\x01b", b"\x87R"), f"limit {MAX_ELEMENTS}"),
    ("numpy _reconstruct of an overflowing shape", proto2(glob("numpy._core.multiarray", "_reconstruct"), glob("numpy", "ndarray"), long8(2**40), long8(2**40), b"\x86", b"U\x01b", b"\x87R"), f"limit {MAX_ELEMENTS}"),
    ("GET of a memo entry never PUT", proto2(b"h\x07"), "not a readable model pickle"),
    ("a list that contains itself (memo)", proto2(b"]q\x00h\x00a"), "contains itself"),
    ("a dict that contains itself (memo)", proto2(b"}q\x00X\x01\x00\x00\x00kh\x00s"), "contains itself"),
    ("100,000 nested lists", proto2(b"]" * 100_000 + b"a" * 99_999), "deeper than"),
    ("200 nested lists", proto2(b"]" * 200 + b"a" * 199), f"deeper than {MAX_NESTING}"),
    ("100,000 nested tuples (constant stack)", proto2(b"N" + b"\x85" * 100_000), f"deeper than {MAX_NESTING}"),
    ("100,001 MARKs", proto2(b"(" * 100_001), "deeper than 100000 stack entries"),
    ("a list, not a dict", proto2(b"]"), "not a dict"),
    ("empty", b"", "not a readable model pickle"),
]


@pytest.mark.parametrize("name,data,needle", RESOURCE_CASES, ids=[c[0] for c in RESOURCE_CASES])
def test_resource_bombs_are_refused(name, data, needle):
    with pytest.raises(DsnetError) as e:
        load_pickle(data, "bomb.pkl")
    assert needle in str(e.value), (name, str(e.value))
    assert "\n" not in str(e.value)


def test_the_real_fixtures_still_load():
    for name in ("body_small.pkl", "body_small_chumpy.pkl"):
        d = load_pickle((FIXTURES / name).read_bytes(), name)
        assert "v_template" in d, sorted(d)


def test_mutations_of_a_real_pickle(tmp_path):
    """Mutation loop: bit flips, byte edits, truncations, splices and opcode insertions of the
    fixtures. Each mutant loads (a dict) or is refused with a DsnetError; nothing else escapes
    and nothing runs (a spliced ``os.system`` call would create the marker)."""
    n = int(os.environ.get("DSNET_PICKLE_MUTATIONS", "400"))
    seed = int(os.environ.get("DSNET_PICKLE_SEED", "1"))
    rng = random.Random(seed)
    marker = tmp_path / "ran"
    payload = proto2(glob("os", "system"), text(f"touch {marker}"), b"\x85R")[2:-1]
    seeds = [(FIXTURES / f).read_bytes() for f in ("body_small.pkl", "body_small_chumpy.pkl")]
    loaded = refused = 0
    for i in range(n):
        data = bytearray(rng.choice(seeds))
        for _ in range(rng.randint(1, 4)):
            kind = rng.randrange(6)
            at = rng.randrange(len(data)) if data else 0
            if kind == 0:
                data[at] ^= 1 << rng.randrange(8)
            elif kind == 1:
                data[at] = rng.randrange(256)
            elif kind == 2:
                del data[rng.randrange(len(data) + 1):]
            elif kind == 3:
                data[at:at] = payload
            elif kind == 4:
                data[at:at] = bytes([rng.choice(b"(]}ahq0123NR\x85\x86\x87\x81\x93\x8a\x8e\x95")]) * rng.randint(1, 64)
            else:
                j = rng.randrange(len(data) + 1)
                data[at:at] = data[j:j + rng.randint(1, 256)]
            if not data:
                break
        try:
            out = load_pickle(bytes(data), f"mutant{i}")
            assert isinstance(out, dict)
            loaded += 1
        except DsnetError as e:
            assert str(e).startswith(f"mutant{i}: "), str(e)
            refused += 1
        assert not marker.exists(), f"mutant {i} (seed {seed}) ran a command"
    print(f"pickle mutations: {n} (seed {seed}): {loaded} loaded, {refused} refused")
    assert loaded + refused == n
