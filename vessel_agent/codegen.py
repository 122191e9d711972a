"""A disk cache of compiled controllers: C code generated once, compiled once, loaded by every vessel.

The key is a hash of everything that shapes the generated code (the problem's structure, the solver
and its options, the CasADi version, the source of the model and of the controller); the model's
parameters are NLP parameters, so one library serves every vessel, mismatched models included. The
first process to need a library builds it under a file lock; the others wait for it and load it.

The cache lives in ``$USV_FLEET_CACHE`` or else ``$XDG_CACHE_HOME/usv-fleet`` (``~/.cache/usv-fleet``).
The C compiler is ``$CC`` or ``cc``.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any, Callable

COMPILE_FLAGS = ("-O2", "-fPIC", "-shared")


class CompileError(RuntimeError):
    """The controller could not be compiled; the message is one line."""


def cache_dir() -> Path:
    root = os.environ.get("USV_FLEET_CACHE")
    if root:
        return Path(root)
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "usv-fleet"


def compiler() -> str | None:
    """The C compiler to use, or None if there is none."""
    return shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")


def key_of(structure: dict[str, Any], sources: list[Path]) -> str:
    """A stable hash of the structure (JSON-able) and of the given source files."""
    h = hashlib.sha256(json.dumps(structure, sort_keys=True).encode())
    for path in sources:
        h.update(path.read_bytes())
    return h.hexdigest()[:24]


def library(key: str, generate: Callable[[Path], None]) -> Path:
    """The compiled library for ``key``, built by ``generate(c_file)`` and the C compiler if absent."""
    folder = cache_dir() / "controllers"
    folder.mkdir(parents=True, exist_ok=True)
    name = f"controller_{key}"  # a C identifier: CasADi names the generated code after the file
    lib = folder / f"{name}.so"
    if lib.exists():
        return lib
    cc = compiler()
    if cc is None:
        raise CompileError("no C compiler ($CC, cc or gcc) to build the controller; install one or set "
                           "controller.compiled = false")
    with open(folder / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # one builder; the others wait here, then find the library
        if lib.exists():
            return lib
        with tempfile.TemporaryDirectory(dir=folder) as tmp:
            c_file = Path(tmp) / f"{name}.c"
            generate(c_file)
            built = Path(tmp) / f"{name}.so"
            proc = subprocess.run([cc, *COMPILE_FLAGS, str(c_file), "-o", str(built), "-lm"],
                                  capture_output=True, text=True)
            if proc.returncode != 0:
                first = (proc.stderr.strip().splitlines() or ["no output"])[0]
                raise CompileError(f"compiling the controller failed ({cc}): {first}")
            os.replace(built, lib)  # atomic: a reader sees the whole library or none
    return lib
