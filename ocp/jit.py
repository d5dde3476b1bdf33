"""Compile a CasADi function to native code once, cached on disk across processes.

``compiled(fn)`` generates C for ``fn`` (CasADi's code generator), compiles it
with the system C compiler into a shared library named by the SHA-256 of the
source and the flags, and loads it with ``casadi.external``.  A second call with
the same function (in any process) finds the library and only loads it, so
compilation is paid once per machine and code version; the cost is reported in
:class:`Compiled`, apart from any run time.  Without a working compiler the
original (virtual-machine) function is returned, marked ``native=False``, so
results never depend on a compiler being present, only their speed does.

The cache folder is ``$TLO_JIT_CACHE`` if set, else
``$XDG_CACHE_HOME/tether-lowthrust-ocp`` (``~/.cache/...`` by default).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

FLAGS = ("-O2", "-shared", "-fPIC")
"""Compiler flags: optimised, but no fast-math, so IEEE results equal the VM's up to rounding."""


@dataclass(frozen=True)
class Compiled:
    """A function ready to call, and what it cost to get it.

    function : the callable CasADi function (native or VM).
    native : True if it runs compiled code.
    compile_time_s : code generation + compilation in this call, s (0.0 on a cache hit).
    library : path of the shared library, '' when not native.
    message : why it is not native, '' otherwise.
    """

    function: ca.Function
    native: bool
    compile_time_s: float
    library: str
    message: str = ""


def cache_dir() -> Path:
    """Folder of compiled libraries (see module doc)."""
    env = os.environ.get("TLO_JIT_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "tether-lowthrust-ocp"


def compiled(fn: ca.Function, compiler: str = "gcc") -> Compiled:
    """Native version of ``fn``, compiled once per source and flags (see module doc)."""
    start = time.perf_counter()
    name = fn.name()
    gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
    gen.add(fn)
    source = gen.dump()
    digest = hashlib.sha256((source + " ".join(FLAGS) + compiler).encode()).hexdigest()[:20]
    folder = cache_dir()
    library = folder / f"{name}_{digest}.so"
    if library.exists():
        return Compiled(ca.external(name, str(library)), True, 0.0, str(library))
    if shutil.which(compiler) is None:
        return Compiled(fn, False, 0.0, "", f"compiler {compiler!r} not found")
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        c_file = Path(tmp) / f"{name}.c"
        c_file.write_text(source)
        out = Path(tmp) / library.name
        proc = subprocess.run([compiler, *FLAGS, str(c_file), "-o", str(out), "-lm"],
                              capture_output=True, text=True)
        if proc.returncode != 0:
            return Compiled(fn, False, time.perf_counter() - start, "",
                            f"{compiler} failed: {proc.stderr.strip()[:300]}")
        os.replace(out, library)  # atomic: a concurrent process sees all or nothing
    return Compiled(ca.external(name, str(library)), True, time.perf_counter() - start,
                    str(library))
