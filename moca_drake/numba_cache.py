"""numba's cache keyed by the sources of the kernels and of everything they call.

numba keeps a compiled kernel (``@njit(cache=True)``) with a key made of its own bytecode and the
modification time of its own file. Kernels in another file that it calls, and the constants it
reads from other modules (``NUM_ARM``, the offsets of the model terms), are compiled into it but
not part of that key. When one of them changes and its caller's file does not, numba loads the
caller as it was compiled before (numba issue #6845): after a ``git pull`` that changes
``impedance.py`` alone, the whole-body controller's compiled tick (in
``cartesian_impedance_base.py``) would run the old control law, and ``moca_drake.kernels`` would
find it cached.

`Configure` gives numba a cache directory of its own for each version of the sources that can
reach a kernel: every module of the package that defines a kernel, and every module of the package
those import at module level, directly or not (hashed by content, so a checkout of the same
sources finds its cache again). A change to any of them starts an empty cache, which the next
``moca-drake compile`` (or the next run, which compiles what is missing) fills. The directory is
``__pycache__/numba-<key>`` in the package (or under ``NUMBA_CACHE_DIR`` when that is set, for a
read-only installation); `Prune` removes the package's directories of other keys but the two last
compiled into. numba's cache directory is one per process: other numba code run in a process that
has imported the package caches there too.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import sys
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
# A kernel's decorator, or a decorator made of numba's (``_kernel = njit(cache=True)``).
_KERNEL = re.compile(rb"^[ \t]*@(?:numba\.)?(?:njit|jit|vectorize|guvectorize|cfunc|stencil)\b"
                     rb"|^\w+\s*=\s*(?:numba\.)?(?:njit|jit)\(", re.M)
# A module-level import: ``from a.b import (c, d)`` (the parentheses may span lines) or ``import a.b``.
_IMPORT = re.compile(rb"^from\s+([\w.]+)\s+import\s+(\([^)]*\)|[^\n]*)|^import\s+([\w.]+)", re.M)
_PREFIX = "numba-"
_MARK = "MOCA_DRAKE_NUMBA_CACHE_DIR"  # the NUMBA_CACHE_DIR that Configure set


def _modules(root: Path) -> dict[str, Path]:
    """The package's modules by dotted name."""
    modules = {}
    for path in sorted(root.rglob("*.py")):
        parts = path.relative_to(root.parent).with_suffix("").parts
        modules[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return modules


def KernelSources(root: Path = PACKAGE_DIR) -> list[Path]:
    """The package's modules that define a kernel, and those they import at module level from the
    package, directly or not (sorted)."""
    modules = _modules(root)
    text = {name: path.read_bytes() for name, path in modules.items()}
    package = root.name

    def imports(name: str) -> set[str]:
        found = set()
        for m in _IMPORT.finditer(text[name]):
            source = (m.group(1) or m.group(3)).decode()
            if not (source == package or source.startswith(package + ".")):
                continue
            found.add(source)
            names = re.sub(rb"#[^\n]*", b"", m.group(2) or b"").strip(b"() \t\n")
            for item in names.replace(b"\n", b",").split(b","):
                item = item.split(b" as ")[0].strip().decode()
                if f"{source}.{item}" in modules:  # `from package.sub import module`
                    found.add(f"{source}.{item}")
        for name in list(found):  # importing a.b.c runs a and a.b first
            while "." in name:
                name = name.rpartition(".")[0]
                found.add(name)
        return {f for f in found if f in modules}

    closure = {name for name in modules if _KERNEL.search(text[name])}
    stack = list(closure)
    while stack:
        for name in imports(stack.pop()) - closure:
            closure.add(name)
            stack.append(name)
    return sorted(modules[name] for name in closure)


def SourceKey(root: Path = PACKAGE_DIR) -> str:
    """A hash of the contents (and relative paths) of `KernelSources`: 16 hex digits."""
    digest = hashlib.sha256()
    for path in KernelSources(root):
        digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


def CacheBase(root: Path = PACKAGE_DIR) -> Path:
    """Where the keyed directories go: ``NUMBA_CACHE_DIR`` as the user set it, else the package's
    ``__pycache__``. A ``NUMBA_CACHE_DIR`` that `Configure` set (in this process or in the one that
    started it) stands for its base."""
    user = os.environ.get("NUMBA_CACHE_DIR")
    if user and user == os.environ.get(_MARK):
        return Path(user).parent
    return Path(user) if user else root / "__pycache__"


def Configure(root: Path = PACKAGE_DIR) -> Path:
    """Points numba's cache at `CacheBase`/numba-`SourceKey`; returns that directory. Called once,
    when the package is imported, before any of its kernels is defined; child processes (the
    compile workers of ``moca_drake.kernels``, the robot's process) inherit it through the
    environment, unless given a ``NUMBA_CACHE_DIR`` of their own."""
    directory = str(CacheBase(root) / f"{_PREFIX}{SourceKey(root)}")
    os.environ["NUMBA_CACHE_DIR"] = os.environ[_MARK] = directory
    config = sys.modules.get("numba.core.config")
    if config is not None:  # numba imported already: it has read its configuration
        config.CACHE_DIR = directory
    return Path(directory)


def Prune(root: Path = PACKAGE_DIR, keep: int = 2) -> list[Path]:
    """Removes the keyed cache directories of other versions of the sources from the package's
    ``__pycache__`` but the ``keep`` most recently compiled into (a branch one switches back to),
    and numba's files beside the modules from before the cache was keyed (not from a user's
    NUMBA_CACHE_DIR, which other checkouts may share); returns what it removed."""
    base = root / "__pycache__"
    if CacheBase(root) != base or not base.is_dir():
        return []
    current = f"{_PREFIX}{SourceKey(root)}"
    others = [path for path in base.glob(f"{_PREFIX}*") if path.is_dir() and path.name != current]

    def written(path: Path) -> float:  # when a kernel was last compiled into it
        return max((f.stat().st_mtime for f in path.rglob("*.nbi")), default=path.stat().st_mtime)

    removed = []
    for path in sorted(others, key=written, reverse=True)[keep:]:
        shutil.rmtree(path, ignore_errors=True)
        removed.append(path)
    # numba's files beside the modules, from before the cache was keyed.
    for cache in root.rglob("__pycache__"):
        for path in (*cache.glob("*.nbi"), *cache.glob("*.nbc")):
            path.unlink(missing_ok=True)
            removed.append(path)
    return removed
