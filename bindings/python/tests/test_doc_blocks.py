"""The extraction of runnable code blocks (tests/doc_blocks.py, which `.ci/test` runs on README.md
and docs/C_API.md): only blocks marked ``<!-- runnable -->`` right before the fence are taken, a
file without any is an error, and so are runnable blocks in a language it cannot run and
unterminated fences. Running the blocks themselves is `.ci/test`'s step, not this test's.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[3]
_spec = importlib.util.spec_from_file_location("doc_blocks", REPO / "tests" / "doc_blocks.py")
doc_blocks = importlib.util.module_from_spec(_spec)
sys.modules["doc_blocks"] = doc_blocks  # dataclasses look their module up there
_spec.loader.exec_module(doc_blocks)

DOC = """# Title

```python
print("not marked: an illustration")
```

<!-- runnable -->
```python
print("one")
```

<!-- runnable -->

```c
int main(void) { return 0; }   /* a blank line between marker and fence: not marked */
```

- a list item:

  <!-- runnable -->
  ```sh
  echo indented
  ```

<!-- runnable -->
````c
```
int main(void) { return 0; }
````
"""


def test_only_marked_blocks_are_taken():
    blocks = doc_blocks.runnable_blocks(DOC, "doc.md")
    assert [(b.line, b.language) for b in blocks] == [(8, "python"), (21, "sh"), (26, "c")]
    assert blocks[0].source == 'print("one")\n'
    assert blocks[1].source == "echo indented\n"  # the list indentation is removed
    assert blocks[2].source == "```\nint main(void) { return 0; }\n"  # a longer fence holds a shorter one
    assert blocks[0].name == "doc.md:8 (python)"


def test_a_file_without_runnable_blocks_fails(tmp_path):
    f = tmp_path / "plain.md"
    f.write_text("```python\nprint(1)\n```\n")
    with pytest.raises(doc_blocks.DocError, match="no runnable code blocks"):
        doc_blocks.collect([f])
    assert doc_blocks.main([str(f), "--list"]) == 1


def test_unknown_language_and_unterminated_fence_fail():
    with pytest.raises(doc_blocks.DocError, match=r"doc.md:2: runnable block in language 'rust'"):
        doc_blocks.runnable_blocks("<!-- runnable -->\n```rust\nfn main() {}\n```\n", "doc.md")
    with pytest.raises(doc_blocks.DocError, match="language '\\(none\\)'"):
        doc_blocks.runnable_blocks("<!-- runnable -->\n```\nx\n```\n", "doc.md")
    with pytest.raises(doc_blocks.DocError, match="doc.md:1: unterminated code fence"):
        doc_blocks.runnable_blocks("```c\nint x;\n", "doc.md")


def test_the_documents_have_runnable_blocks_in_c_and_python():
    blocks = doc_blocks.collect(doc_blocks.DEFAULT_FILES)
    by_file = {}
    for b in blocks:
        by_file.setdefault(b.path, set()).add(b.language)
    assert {"c", "python"} <= by_file["README.md"]
    assert "c" in by_file["docs/C_API.md"]
    # The complete example tests/capi/capi_c.rs also extracts (between its markers) is one of them.
    doc = (REPO / "docs" / "C_API.md").read_text()
    example_line = doc[: doc.index("<!-- example:begin -->")].count("\n") + 3
    assert any(b.path == "docs/C_API.md" and b.line == example_line for b in blocks)
