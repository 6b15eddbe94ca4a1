"""numba's cache keyed by the sources of the kernels and of everything they call.

numba keeps a compiled kernel (``@njit(cache=True)``) with a key made of its own bytecode and the
modification time of its own file. Kernels in another file that it calls, and the constants it
reads from other modules (``NUM_ARM``, the offsets of the model terms), are compiled into it but
not part of that key. When one of them changes and its caller's file does not, numba loads the
caller as it was compiled before (numba issue #6845): after a ``git pull`` that changes
``impedance.py`` alone, the whole-body controller's compiled tick (in
``cartesian_impedance_base.py``) would run the old control law, and ``moca_drake.app.kernels`` would
find it cached.

`Configure` gives numba a cache directory of its own for each version of the sources that can
reach a kernel: every module of the package that defines a kernel, and every module of the package
those import at their top level, directly or not, with the packages above them (hashed by content,
so a checkout of the same sources finds its cache again). A change to any of them starts an empty
cache, which the next ``moca-drake compile`` (or the next run, or ``pytest``, which compile what is
missing) fills. The directory is ``__pycache__/numba-<key>`` in the package, or under
``NUMBA_CACHE_DIR`` when that is set, or under ``~/.cache/moca-drake`` when neither can be written;
`Prune` removes the package's directories of other keys but the two last compiled into. numba's cache directory is one per process: other numba code run in a process that
has imported the package caches there too.
"""

from __future__ import annotations

import ast
import hashlib
import json
import os
import re
import shutil
import sys
import tempfile
import warnings
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
# A kernel's decorator (``@njit``, ``@numba.njit``, ``@nb.njit``), or a decorator made of numba's
# (``_kernel = njit(cache=True)``).
_KERNEL = re.compile(rb"^[ \t]*@(?:\w+\.)*(?:njit|jit|vectorize|guvectorize|cfunc|stencil)\b"
                     rb"|^\w+\s*=\s*(?:\w+\.)*(?:njit|jit)\(", re.M)
_PREFIX = "numba-"
_MARK = "MOCA_DRAKE_NUMBA_CACHE_DIR"  # the NUMBA_CACHE_DIR that Configure set


def _modules(root: Path) -> dict[str, Path]:
    """The package's modules by dotted name (files whose names are not module names, such as an
    editor's ``.#impedance.py`` lock, are not modules)."""
    modules = {}
    for path in sorted(root.rglob("*.py")):
        parts = path.relative_to(root.parent).with_suffix("").parts
        if all(part.isidentifier() for part in parts):
            modules[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return modules


def _read(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError:  # gone since it was listed (a checkout under way): no source, no kernel
        return b""


def _imported(tree: ast.Module, name: str, is_package: bool) -> set[str]:
    """The modules a module's top level imports (into its globals, which is all a kernel can
    read): the statements of its body and of the if/try/with blocks there, not of functions or
    classes; relative imports resolved; ``from a import b`` counts a.b when it is a module."""
    found = set()
    here = name if is_package else name.rpartition(".")[0]
    stack = list(tree.body)
    while stack:
        node = stack.pop()
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = here.split(".")
                parent = ".".join(parts[:len(parts) - (node.level - 1)]) if node.level - 1 < len(parts) else ""
                base = f"{parent}.{base}" if base else parent
            found.add(base)
            found.update(f"{base}.{alias.name}" for alias in node.names)
        elif isinstance(node, (ast.If, ast.Try, ast.With)) or type(node).__name__ == "TryStar":
            for field in ("body", "orelse", "finalbody", "handlers"):
                stack.extend(getattr(node, field, []))
        elif isinstance(node, ast.ExceptHandler):
            stack.extend(node.body)
    for module in list(found):  # importing a.b.c runs a and a.b first
        while "." in module:
            module = module.rpartition(".")[0]
            found.add(module)
    return found


def KernelSources(root: Path = PACKAGE_DIR) -> list[Path]:
    """The package's modules that define a kernel, and those they import at their top level from
    the package, directly or not, with the packages above them (sorted)."""
    modules = _modules(root)
    text = {name: _read(path) for name, path in modules.items()}
    closure = {name for name in modules if _KERNEL.search(text[name])}
    stack = list(closure)
    while stack:
        name = stack.pop()
        try:
            tree = ast.parse(text[name])
        except SyntaxError:  # numba cannot compile it either; its text is in the key
            continue
        for found in _imported(tree, name, modules[name].name == "__init__.py") & modules.keys():
            if found not in closure:
                closure.add(found)
                stack.append(found)
    closure.discard(__name__)  # this module: no kernel reads anything of it
    return sorted(modules[name] for name in closure)


def SourceKey(root: Path = PACKAGE_DIR) -> str:
    """A hash of the contents (and relative paths) of `KernelSources`: 16 hex digits. Computed
    from the sources when a module's size or modification time differs from those it was last
    computed with (kept in ``__pycache__/numba-key.json`` when writable), else read back."""
    stats = {}
    for name, path in _modules(root).items():
        try:
            stat = path.stat()
        except OSError:
            continue
        stats[str(path.relative_to(root))] = [stat.st_size, stat.st_mtime_ns]
    memo = root / "__pycache__" / f"{_PREFIX}key.json"
    try:
        saved = json.loads(memo.read_text())
        if saved.get("stats") == stats and isinstance(saved.get("key"), str):
            return saved["key"]
    except (OSError, ValueError, AttributeError):
        pass
    digest = hashlib.sha256()
    for path in KernelSources(root):
        digest.update(str(path.relative_to(root)).encode() + b"\0" + _read(path) + b"\0")
    key = digest.hexdigest()[:16]
    try:
        memo.parent.mkdir(exist_ok=True)
        partial = memo.with_suffix(f".{os.getpid()}.tmp")
        partial.write_text(json.dumps({"key": key, "stats": stats}))
        os.replace(partial, memo)
    except OSError:
        pass
    return key


def CacheBase(root: Path = PACKAGE_DIR) -> Path:
    """Where the keyed directories go: ``NUMBA_CACHE_DIR`` as the user set it, else the package's
    ``__pycache__``. A ``NUMBA_CACHE_DIR`` that `Configure` set (in this process or in the one that
    started it) stands for its base."""
    user = os.environ.get("NUMBA_CACHE_DIR")
    if user and user == os.environ.get(_MARK):
        return Path(user).parent
    return Path(os.path.abspath(user)) if user else root / "__pycache__"


def _writable(directory: Path) -> bool:
    try:
        directory.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=directory):
            return True
    except OSError:
        return False


def Configure(root: Path = PACKAGE_DIR) -> Path:
    """Points numba's cache at `CacheBase`/numba-`SourceKey`; returns that directory. Called once,
    when the package is imported, before any of its kernels is defined; child processes (the
    compile workers of ``moca_drake.app.kernels``, the robot's process) inherit it through the
    environment, unless given a ``NUMBA_CACHE_DIR`` of their own. Where that directory cannot be
    written (a read-only installation), the user's cache directory (``$XDG_CACHE_HOME`` or
    ``~/.cache``, ``moca-drake/``) holds it: numba would otherwise fall back, silently, to its own
    unkeyed places."""
    name = f"{_PREFIX}{SourceKey(root)}"
    directory = CacheBase(root) / name
    if not _writable(directory):
        user_cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "moca-drake" / name
        if _writable(user_cache):
            directory = user_cache
        else:
            warnings.warn(f"moca_drake: neither {directory} nor {user_cache} can be written; numba caches the "
                          "kernels where it can, keyed by each kernel's own file only, so a changed callee in "
                          "another module may go unseen until that cache is removed.", stacklevel=2)
    os.environ["NUMBA_CACHE_DIR"] = os.environ[_MARK] = str(directory)
    config = sys.modules.get("numba.core.config")
    if config is not None:  # numba imported already: it has read its configuration
        config.CACHE_DIR = str(directory)
    return directory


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
        if not path.exists():
            removed.append(path)
    # numba's files beside the modules, from before the cache was keyed.
    for cache in root.rglob("__pycache__"):
        for path in (*cache.glob("*.nbi"), *cache.glob("*.nbc")):
            try:
                path.unlink()
                removed.append(path)
            except OSError:
                pass
    return removed
