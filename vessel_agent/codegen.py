"""A disk cache of compiled controllers: C code generated once, compiled once, loaded by every vessel.

The key is a hash of everything that shapes the generated code and its build (the problem's
structure, the solver and its options, the CasADi version, the source of the model and of the
controller, the compiler's flags); the model's parameters are NLP parameters, so one library serves
every vessel, mismatched models included. The first process to need a library builds it under a file lock; the others wait for it and load it.

The cache lives in ``$USV_FLEET_CACHE`` or else ``$XDG_CACHE_HOME/usv-fleet`` (``~/.cache/usv-fleet``);
when that folder cannot be used (a file, a folder one may not write, ``/proc``…), in a private
folder of the temporary directory, and one line on stderr says so. The C compiler is ``$CC`` or ``cc``.
"""

from __future__ import annotations

import fcntl
import functools
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any, Callable

from fleet.net.shell import die_with_parent

COMPILE_FLAGS = ("-O2", "-fPIC", "-shared")
CACHE_ENV = "USV_FLEET_CACHE"


class CompileError(RuntimeError):
    """The controller could not be compiled; the message is one line."""


def configured_cache_dir() -> Path:
    """Where the cache is meant to be: ``$USV_FLEET_CACHE``, else ``$XDG_CACHE_HOME/usv-fleet``."""
    root = os.environ.get(CACHE_ENV)
    if root:
        return Path(root)
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "usv-fleet"


def cache_dir() -> Path:
    """The folder the compiled controllers are kept in: the configured one if it can be used, else
    a private folder of the temporary directory (said once per process, in one line on stderr).

    Raises
    ------
    CompileError
        Neither can be used; the message is one line.
    """
    return _usable(configured_cache_dir())


@functools.cache
def _usable(configured: Path) -> Path:
    problem = _unusable(configured)
    if problem is None:
        return configured
    fallback = Path(tempfile.gettempdir()) / f"usv-fleet-cache-{os.getuid()}"
    fallback_problem = _unusable(fallback, private=True)
    if fallback_problem is not None:
        raise CompileError(f"the controller cache {configured} cannot be used ({problem}), nor {fallback} "
                           f"({fallback_problem}): set {CACHE_ENV} to a folder you may write")
    print(f"warning: the controller cache {configured} cannot be used ({problem}); using {fallback}",
          file=sys.stderr, flush=True)
    return fallback


def _unusable(folder: Path, private: bool = False) -> str | None:
    """Why compiled controllers cannot be kept in ``folder`` (None if they can). A ``private``
    folder must also be this user's alone: libraries are loaded from it."""
    try:
        if private:
            folder.mkdir(mode=0o700, exist_ok=True)
        (folder / "controllers").mkdir(parents=True, exist_ok=True)
        info = folder.stat()
    except OSError as exc:
        return exc.strerror or type(exc).__name__
    if not os.access(folder / "controllers", os.W_OK | os.X_OK):
        return "not writable"
    if private and (info.st_uid != os.getuid() or info.st_mode & 0o077):
        return "not this user's alone"
    return None


def compiler() -> str | None:
    """The C compiler to use, or None if there is none."""
    return shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")


def key_of(structure: dict[str, Any], sources: list[Path]) -> str:
    """A stable hash of the structure (JSON-able), of the compiler's flags and of the given source files."""
    h = hashlib.sha256(json.dumps([structure, COMPILE_FLAGS], sort_keys=True).encode())
    for path in sources:
        h.update(path.read_bytes())
    return h.hexdigest()[:24]


def library(key: str, generate: Callable[[Path], None]) -> Path:
    """The compiled library for ``key``, built by ``generate(c_file)`` and the C compiler if absent."""
    folder = cache_dir() / "controllers"
    name = f"controller_{key}"  # a C identifier: CasADi names the generated code after the file
    lib = folder / f"{name}.so"
    if lib.exists():
        return lib
    cc = compiler()
    if cc is None:
        raise CompileError("no C compiler ($CC, cc or gcc) to build the controller; install one or set "
                           "brain_params.controller.compiled = false")
    with open(folder / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # one builder; the others wait here, then find the library
        if lib.exists():
            return lib
        for stale in folder.glob(f"{name}.build-*"):  # a builder that was killed: the lock was its
            shutil.rmtree(stale, ignore_errors=True)
        with tempfile.TemporaryDirectory(dir=folder, prefix=f"{name}.build-") as tmp:
            c_file = Path(tmp) / f"{name}.c"
            generate(c_file)
            built = Path(tmp) / f"{name}.so"
            # the compiler dies with its builder (a sweep's worker killed with the sweep, say)
            proc = subprocess.run([cc, *COMPILE_FLAGS, str(c_file), "-o", str(built), "-lm"],
                                  capture_output=True, text=True, preexec_fn=die_with_parent)
            if proc.returncode != 0:
                raise CompileError(f"compiling the controller failed ({cc}): {_first_error(proc.stderr)}")
            os.replace(built, lib)  # atomic: a reader sees the whole library or none
    return lib


def _first_error(stderr: str) -> str:
    """The compiler's first line that says "error" (gcc and clang open with "In function …"), else
    its first line."""
    lines = stderr.strip().splitlines() or ["no output"]
    return next((line for line in lines if "error" in line), lines[0])
