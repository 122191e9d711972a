"""The disk cache of compiled controllers (vessel_agent/codegen.py): where it lives when the
configured folder cannot be used."""

from __future__ import annotations

import os
import tempfile

import pytest

from vessel_agent import codegen


@pytest.fixture
def cache(monkeypatch, tmp_path):
    """A temporary directory of the test's own, and a clean slate of resolved cache folders."""
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    codegen._usable.cache_clear()
    yield tmp_path
    codegen._usable.cache_clear()


def _point_at(monkeypatch, variable: str, value: str) -> None:
    monkeypatch.delenv("USV_FLEET_CACHE", raising=False)
    monkeypatch.setenv(variable, value)


@pytest.mark.parametrize("variable, where", [("USV_FLEET_CACHE", "a file"), ("XDG_CACHE_HOME", "a file"),
                                             ("USV_FLEET_CACHE", "/proc/1"), ("XDG_CACHE_HOME", "/proc/1")])
def test_an_unusable_cache_folder_falls_back_to_a_private_temporary_one_and_says_so(cache, monkeypatch, capsys,
                                                                                    variable, where):
    if where == "a file":
        where = str(cache / "file")
        (cache / "file").write_text("not a folder")
    _point_at(monkeypatch, variable, where)
    lib = codegen.library("k0", lambda c_file: c_file.write_text("int answer(void) { return 42; }\n"))
    fallback = cache / "tmp" / f"usv-fleet-cache-{os.getuid()}"
    assert lib.parent == fallback / "controllers" and lib.is_file()
    assert fallback.stat().st_mode & 0o777 == 0o700
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("warning: the controller cache ") and str(fallback) in err
    assert codegen.cache_dir() == fallback and capsys.readouterr().err == ""  # said once


def test_a_fallback_folder_that_is_not_this_users_alone_is_one_line_error(cache, monkeypatch):
    (cache / "file").write_text("not a folder")
    _point_at(monkeypatch, "USV_FLEET_CACHE", str(cache / "file"))
    shared = cache / "tmp" / f"usv-fleet-cache-{os.getuid()}"
    shared.mkdir()
    shared.chmod(0o777)  # anyone could put a library there
    with pytest.raises(codegen.CompileError, match=r"nor .* \(not this user's alone\): set USV_FLEET_CACHE") as err:
        codegen.cache_dir()
    assert "\n" not in str(err.value)
