"""The disk cache of compiled controllers (vessel_agent/codegen.py): what its key depends on, one
build under the file lock however many processes ask at once, a compiler that fails, and where the
cache lives when the configured folder cannot be used."""

from __future__ import annotations

import dataclasses
import os
import tempfile
import threading

import pytest

from fleet.brains import fleet_brains
from fleet.scenario import load_scenario
from vessel_agent import codegen, ilmpc
from vessel_agent.paper import tracking_problem


def _context(name: str):
    """Vessel A's brain context in a built-in scenario, as ``fleet run`` builds it."""
    sc = load_scenario(name)
    return fleet_brains(sc)["A"].context(sc, "A")

ANSWER = "int answer(void) { return 42; }\n"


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


@pytest.fixture
def own_cache(monkeypatch, tmp_path):
    """``USV_FLEET_CACHE`` at a fresh folder of the test's own."""
    monkeypatch.setenv("USV_FLEET_CACHE", str(tmp_path / "cache"))
    codegen._usable.cache_clear()
    yield tmp_path / "cache" / "controllers"
    codegen._usable.cache_clear()


def test_the_key_is_the_structure_and_the_sources_contents_not_their_order_or_place(tmp_path):
    (tmp_path / "a.py").write_text("x = 1\n")
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "elsewhere" / "b.py").write_text("x = 1\n")
    key = codegen.key_of({"Np": 10, "solver": "sqp"}, [tmp_path / "a.py"])
    assert codegen.key_of({"solver": "sqp", "Np": 10}, [tmp_path / "elsewhere" / "b.py"]) == key
    assert codegen.key_of({"Np": 11, "solver": "sqp"}, [tmp_path / "a.py"]) != key
    (tmp_path / "a.py").write_text("x = 2\n")
    assert codegen.key_of({"Np": 10, "solver": "sqp"}, [tmp_path / "a.py"]) != key


def test_the_key_changes_with_the_compilers_flags(tmp_path, monkeypatch):
    (tmp_path / "a.py").write_text("x = 1\n")
    key = codegen.key_of({"Np": 10}, [tmp_path / "a.py"])
    monkeypatch.setattr(codegen, "COMPILE_FLAGS", ("-O0", "-fPIC", "-shared"))
    assert codegen.key_of({"Np": 10}, [tmp_path / "a.py"]) != key


def test_the_controllers_key_ignores_the_model_and_changes_with_what_shapes_the_code(monkeypatch):
    """The model's parameters are NLP parameters: the mismatched model of paper-docking-mismatch
    shares the library of the true model of paper-formation; a horizon, the solver or CasADi's
    version do not."""
    true = tracking_problem(_context("paper-formation"))
    mismatched = dataclasses.replace(tracking_problem(_context("paper-docking-mismatch")),
                                     Np=true.Np, Nc=true.Nc, Q=true.Q, R=true.R, dt=true.dt)
    assert (mismatched.params, mismatched.output_offset) != (true.params, true.output_offset)
    structure = ilmpc._structure(true, "sqp")
    assert ilmpc._structure(mismatched, "sqp") == structure
    assert ilmpc._structure(dataclasses.replace(true, sqp_iterations=true.sqp_iterations + 1), "sqp") == structure
    for other in (dataclasses.replace(true, Np=true.Np + 1), dataclasses.replace(true, Nc=true.Nc - 1),
                  dataclasses.replace(true, separation=0.0 if true.separation else 1.0)):
        assert ilmpc._structure(other, "sqp") != structure
    assert ilmpc._structure(true, "ipopt") != structure
    monkeypatch.setattr(ilmpc.ca, "__version__", "0.0.0")
    assert ilmpc._structure(true, "sqp") != structure


def test_a_library_is_built_once_and_then_loaded_from_the_cache(own_cache):
    built: list = []

    def generate(c_file):
        built.append(c_file)
        c_file.write_text(ANSWER)

    lib = codegen.library("k1", generate)
    assert codegen.library("k1", generate) == lib and lib.is_file() and len(built) == 1
    assert sorted(p.name for p in own_cache.iterdir()) == ["controller_k1.lock", "controller_k1.so"]  # no leftovers


def test_two_builders_at_once_make_one_build_under_the_lock_and_both_get_it(own_cache, monkeypatch):
    """The second asks while the first generates its C code: it waits on the lock, then finds the
    library instead of building it again."""
    second_waits, built = threading.Event(), []
    flock = codegen.fcntl.flock

    def announced_flock(fd, op):
        if threading.current_thread().name == "second":
            second_waits.set()
        flock(fd, op)

    def generate(c_file):
        built.append(threading.current_thread().name)
        assert second_waits.wait(10), "the second builder never reached the lock"
        c_file.write_text(ANSWER)

    monkeypatch.setattr(codegen.fcntl, "flock", announced_flock)
    got: dict[str, object] = {}

    def build(name):
        got[name] = codegen.library("k2", generate)

    first = threading.Thread(target=build, args=("first",), name="first")
    first.start()
    second = threading.Thread(target=build, args=("second",), name="second")
    while not built:  # the first holds the lock and generates (it waits there for the second)
        first.join(0.01)
        assert first.is_alive() or built, "the first builder ended without building"
    second.start()
    first.join(60)
    second.join(60)
    assert built == ["first"]
    assert got["first"] == got["second"] == own_cache / "controller_k2.so" and got["first"].is_file()


def test_a_half_built_controller_of_a_killed_builder_is_removed_by_the_next(own_cache):
    own_cache.mkdir(parents=True, exist_ok=True)
    stale = own_cache / "controller_k6.build-x1y2z3"  # what a builder killed mid-compile leaves
    stale.mkdir()
    (stale / "controller_k6.c").write_text("int half")
    lib = codegen.library("k6", lambda c_file: c_file.write_text(ANSWER))
    assert sorted(p.name for p in own_cache.iterdir()) == ["controller_k6.lock", "controller_k6.so"] and lib.is_file()


def test_code_that_does_not_compile_is_one_line_naming_the_compiler_and_leaves_nothing(own_cache):
    with pytest.raises(codegen.CompileError, match=r"^compiling the controller failed \(.*cc\): .*error") as err:
        codegen.library("k3", lambda c_file: c_file.write_text("int answer(void) { return 42 }\n"))
    assert "\n" not in str(err.value)
    assert [p.name for p in own_cache.iterdir()] == ["controller_k3.lock"]  # no library, no build folder
    assert codegen.library("k3", lambda c_file: c_file.write_text(ANSWER)).is_file()  # a failure is not kept


def test_a_compiler_that_fails_without_a_word_is_still_one_line(own_cache, monkeypatch, tmp_path):
    (tmp_path / "broken-cc").write_text("#!/bin/sh\nexit 1\n")
    (tmp_path / "broken-cc").chmod(0o755)
    monkeypatch.setenv("CC", str(tmp_path / "broken-cc"))
    with pytest.raises(codegen.CompileError, match=r"^compiling the controller failed \(.*broken-cc\): no output$"):
        codegen.library("k4", lambda c_file: c_file.write_text(ANSWER))


def test_no_compiler_at_all_says_how_to_do_without(own_cache, monkeypatch, tmp_path):
    monkeypatch.setenv("CC", "no-such-cc")
    monkeypatch.setenv("PATH", str(tmp_path))  # no cc, no gcc
    with pytest.raises(codegen.CompileError, match=r"no C compiler .*set brain_params\.controller\.compiled = false"):
        codegen.library("k5", lambda c_file: pytest.fail("nothing to compile it with"))
