"""Where the binding looks for libdsnet (dsnet._library): the library bundled in the package,
then DSNET_LIBRARY, then the repository's build; the error names every place tried. With
DSNET_TEST_INSTALLED=1 (.ci/check-wheel: the tests run against the installed wheel), also that
the package imported is the installed one and that it uses its bundled library."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

PYTHON_DIR = Path(__file__).resolve().parents[1]  # bindings/python
REPO = PYTHON_DIR.parents[1]
INSTALLED = os.environ.get("DSNET_TEST_INSTALLED") == "1"
if not INSTALLED:
    sys.path.insert(0, str(PYTHON_DIR))

import dsnet  # noqa: E402
from dsnet import _library  # noqa: E402


@pytest.fixture
def places(tmp_path, monkeypatch):
    """Three fake places, none holding a library yet: bundled, DSNET_LIBRARY's, the repo build."""
    bundled = tmp_path / "pkg" / "libdsnet.so"
    env = tmp_path / "env" / "libdsnet.so"
    repo = tmp_path / "repo" / "target" / "release" / "libdsnet.so"
    for p in (bundled, env, repo):
        p.parent.mkdir(parents=True)
    monkeypatch.setattr(_library, "bundled_path", lambda: bundled)
    monkeypatch.setattr(_library, "candidate_paths", lambda: [repo])
    monkeypatch.delenv(_library.ENV_VAR, raising=False)
    return bundled, env, repo


def test_nothing_found_lists_every_place(places):
    bundled, env, repo = places
    with pytest.raises(dsnet.Error) as e:
        _library.library_path()
    assert e.value.status == "LIBRARY_NOT_FOUND"
    for needle in (f"{bundled} (next to the package)", "DSNET_LIBRARY (not set)", f"{repo} (repository build)"):
        assert needle in e.value.message


def test_order_bundled_then_env_then_repo(places, monkeypatch):
    bundled, env, repo = places
    repo.write_bytes(b"")
    assert _library.library_path() == repo
    env.write_bytes(b"")
    monkeypatch.setenv(_library.ENV_VAR, str(env))
    assert _library.library_path() == env
    bundled.write_bytes(b"")
    assert _library.library_path() == bundled


def test_env_naming_no_file_is_an_error_naming_it(places, monkeypatch):
    bundled, env, repo = places
    repo.write_bytes(b"")
    monkeypatch.setenv(_library.ENV_VAR, str(env))
    with pytest.raises(dsnet.Error) as e:
        _library.library_path()
    assert f"DSNET_LIBRARY={env} is not a file" in e.value.message and str(bundled) in e.value.message


@pytest.mark.skipif(not INSTALLED, reason="only against the installed wheel (DSNET_TEST_INSTALLED=1)")
def test_installed_package_uses_its_bundled_library():
    package = Path(dsnet.__file__).resolve().parent
    assert REPO not in package.parents, f"dsnet was imported from the source tree: {package}"
    assert _library.bundled_path() == package / "libdsnet.so" and _library.bundled_path().is_file()
    assert _library.library_path() == _library.bundled_path()
    model = dsnet.Model(body=None, dynamics="demo")
    assert model.num_vertices == 6890
    assert Path(_library.load()._name).resolve() == _library.bundled_path()
