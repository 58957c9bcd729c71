#!/usr/bin/env python3
"""Runs the runnable code blocks of README.md and docs/C_API.md (`.ci/test` runs this).

Convention
----------
A fenced code block is *runnable* when the line right before its opening fence is exactly

    <!-- runnable -->

(an HTML comment: invisible on GitHub). Its fence's info string names the language:

- ``python``: run with this script's interpreter (CI: the venv's), working directory the
  repository root, ``DSNET_LIBRARY`` set to the library under test and ``bindings/python`` on
  ``PYTHONPATH``;
- ``c``: compiled with ``$CC`` (else ``cc``) ``-std=c99 -Wall -Wextra -Werror -pedantic -I include``
  and linked against the build tree with ``-L <lib-dir> -ldsnet -lm``, no rpath, then run with
  only ``LD_LIBRARY_PATH=<lib-dir>``, so it also checks that the build tree provides the
  library's SONAME (``libdsnet.so.0``, see build.rs);
- ``sh`` / ``bash``: run with ``bash -euo pipefail`` in the repository root. Mark only blocks that
  are safe to run on a CI machine (no installs, no writes outside ``target/``).

A block passes when it exits 0. Any other fence (or an indented block) is an illustration and is
never run; a runnable block in another language, an unterminated fence, or a listed file with no
runnable block at all is an error, so that the check cannot silently pass on nothing.

Usage: ``python tests/doc_blocks.py [--lib-dir target/release] [--list] [FILE ...]`` (default
files: README.md docs/C_API.md). Exits 1 if any block fails, after running all of them.
"""

from __future__ import annotations

import argparse
import os
import shlex
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import List

REPO = Path(__file__).resolve().parents[1]
DEFAULT_FILES = ("README.md", "docs/C_API.md")
MARKER = "<!-- runnable -->"
LANGUAGES = {"python": "python", "py": "python", "c": "c", "sh": "sh", "bash": "sh", "shell": "sh"}
C_FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]
TIMEOUT_S = 600


class DocError(Exception):
    """A document that breaks the convention (not a failing block)."""


@dataclass
class Block:
    path: str  # as given, for messages
    line: int  # 1-based line of the opening fence
    language: str  # one of LANGUAGES' values
    source: str

    @property
    def name(self) -> str:
        return f"{self.path}:{self.line} ({self.language})"


def runnable_blocks(text: str, path: str = "<text>") -> List[Block]:
    """The runnable blocks of a markdown document, in order. Raises DocError on an unterminated
    fence or a runnable block of a language this script cannot run."""
    lines = text.splitlines()
    blocks: List[Block] = []
    i = 0
    while i < len(lines):
        stripped = lines[i].lstrip()
        if not stripped.startswith("```"):
            i += 1
            continue
        indent = len(lines[i]) - len(stripped)
        ticks = len(stripped) - len(stripped.lstrip("`"))
        info = stripped[ticks:].strip()
        start = i
        j = i + 1
        while j < len(lines):
            s = lines[j].strip()
            if s.startswith("`" * ticks) and s.strip("`") == "":
                break
            j += 1
        if j == len(lines):
            raise DocError(f"{path}:{start + 1}: unterminated code fence")
        marked = start > 0 and lines[start - 1].strip() == MARKER
        if marked:
            word = info.split()[0].lower() if info else ""
            if word not in LANGUAGES:
                raise DocError(
                    f"{path}:{start + 1}: runnable block in language {word or '(none)'!r}; "
                    f"runnable languages: {sorted(set(LANGUAGES))}"
                )
            body = [line[indent:] if line[:indent].strip() == "" else line for line in lines[start + 1 : j]]
            blocks.append(Block(path, start + 1, LANGUAGES[word], "\n".join(body) + "\n"))
        i = j + 1
    return blocks


def collect(files) -> List[Block]:
    """The runnable blocks of every file; DocError when one of them has none."""
    out: List[Block] = []
    for f in files:
        p = Path(f)
        full = p if p.is_absolute() else REPO / p
        blocks = runnable_blocks(full.read_text(encoding="utf-8"), str(f))
        if not blocks:
            raise DocError(f"{f}: no runnable code blocks (mark them with {MARKER} before the fence)")
        out.extend(blocks)
    return out


def _env(lib_dir: Path) -> dict:
    env = dict(os.environ)
    env["DSNET_LIBRARY"] = str(lib_dir / "libdsnet.so")
    env["PYTHONPATH"] = os.pathsep.join([str(REPO / "bindings" / "python")] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    return env


def run_block(block: Block, lib_dir: Path, work: Path, index: int) -> subprocess.CompletedProcess:
    """Runs one block; returns the completed process of its last stage (compile or run)."""
    env = _env(lib_dir)
    if block.language == "python":
        script = work / f"block{index}.py"
        script.write_text(block.source)
        return subprocess.run([sys.executable, str(script)], cwd=REPO, env=env, capture_output=True, text=True, timeout=TIMEOUT_S)
    if block.language == "sh":
        return subprocess.run(["bash", "-euo", "pipefail", "-c", block.source], cwd=REPO, env=env, capture_output=True, text=True, timeout=TIMEOUT_S)
    source = work / f"block{index}.c"
    exe = work / f"block{index}"
    source.write_text(block.source)
    cc = shlex.split(os.environ.get("CC", "cc"))
    cmd = cc + C_FLAGS + ["-I", str(REPO / "include"), str(source), "-o", str(exe), "-L", str(lib_dir), "-ldsnet", "-lm"]
    compiled = subprocess.run(cmd, capture_output=True, text=True, timeout=TIMEOUT_S)
    if compiled.returncode != 0:
        compiled.stdout = f"$ {shlex.join(cmd)}\n{compiled.stdout}"
        return compiled
    run_env = {k: v for k, v in os.environ.items() if k not in ("LD_LIBRARY_PATH", "LD_PRELOAD")}
    run_env["LD_LIBRARY_PATH"] = str(lib_dir)
    return subprocess.run([str(exe)], cwd=work, env=run_env, capture_output=True, text=True, timeout=TIMEOUT_S)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("files", nargs="*", default=list(DEFAULT_FILES), help="markdown files (default: %(default)s)")
    ap.add_argument("--lib-dir", default=str(REPO / "target" / "release"), help="directory of libdsnet.so (default: %(default)s)")
    ap.add_argument("--list", action="store_true", help="list the runnable blocks, run nothing")
    args = ap.parse_args(argv)
    try:
        blocks = collect(args.files)
    except DocError as e:
        print(f"doc_blocks: {e}", file=sys.stderr)
        return 1
    if args.list:
        for b in blocks:
            print(b.name)
        return 0
    lib_dir = Path(args.lib_dir).resolve()
    if not (lib_dir / "libdsnet.so").is_file():
        print(f"doc_blocks: {lib_dir / 'libdsnet.so'} not found (cargo build --release --lib)", file=sys.stderr)
        return 1
    failed = []
    with tempfile.TemporaryDirectory(prefix="dsnet-doc-blocks-") as tmp:
        for index, block in enumerate(blocks):
            t0 = time.perf_counter()
            try:
                result = run_block(block, lib_dir, Path(tmp), index)
                ok, output = result.returncode == 0, result.stdout + result.stderr
            except subprocess.TimeoutExpired:
                ok, output = False, f"timed out after {TIMEOUT_S} s"
            print(f"{'ok  ' if ok else 'FAIL'} {block.name} {time.perf_counter() - t0:.1f} s", flush=True)
            if not ok:
                failed.append(block)
                print(f"--- output ---\n{output}--- source ---\n{block.source}---", flush=True)
    print(f"{len(blocks) - len(failed)} of {len(blocks)} runnable blocks passed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
