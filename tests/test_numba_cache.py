"""numba's cache keyed by the kernels' sources (moca_drake.numba_cache): a change to a kernel's
callee in another module, which numba's own key misses, must not leave the caller's old code in
use."""

import os
import subprocess
import sys
import textwrap

from moca_drake import numba_cache

CALLER = """
from numba import njit
from pkg.callee import f

@njit(cache=True)
def g(x):
    return f(x) + 1.0
"""
CALLEE = """
from numba import njit

SCALE = {scale}

@njit(cache=True)
def f(x):
    return SCALE * x
"""
RUN = """
import json, os
from pathlib import Path
import pkg
from moca_drake import numba_cache
if {configure}:
    numba_cache.Configure(Path(pkg.__file__).parent)
from pkg.caller import g
print(json.dumps({{"g": g(1.0), "cache": os.environ.get("NUMBA_CACHE_DIR")}}))
"""


def _run(tmp_path, configure: bool) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tmp_path), "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    env.pop("MOCA_DRAKE_NUMBA_CACHE_DIR", None)
    out = subprocess.run([sys.executable, "-c", RUN.format(configure=configure)], env=env, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    import json
    return json.loads(out.stdout.strip().splitlines()[-1])


def _package(tmp_path, scale: float) -> None:
    pkg = tmp_path / "pkg"
    pkg.mkdir(exist_ok=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "caller.py").write_text(textwrap.dedent(CALLER))
    (pkg / "callee.py").write_text(textwrap.dedent(CALLEE.format(scale=scale)))


def test_a_change_to_a_callee_in_another_module_reaches_its_cached_caller(tmp_path):
    _package(tmp_path, 2.0)
    first = _run(tmp_path, configure=True)
    assert first["g"] == 3.0
    _package(tmp_path, 5.0)  # only the callee's module changes
    second = _run(tmp_path, configure=True)
    assert second["g"] == 6.0, "the cached caller kept the old callee"
    assert second["cache"] != first["cache"]
    _package(tmp_path, 2.0)  # the first sources again: their cache is found again
    assert _run(tmp_path, configure=True) == first


def test_the_key_covers_the_kernels_callees_and_constants_and_not_the_command_line():
    sources = {str(p.relative_to(numba_cache.PACKAGE_DIR)) for p in numba_cache.KernelSources()}
    # The fused robot tick (robot_tick) calls the laws of impedance_law.py and impedance.py and the
    # chain of chain_kernels.py, and reads NUM_ARM/NUM_DOF from robot_model.py (no kernel of its own).
    for name in ("robot/robot_tick.py", "robot/impedance_law.py", "robot/impedance.py", "robot/chain_kernels.py",
                 "robot/compiled_model.py", "robot/robot_model.py", "rotations.py", "human/tele_impedance.py"):
        assert name in sources
    for name in ("cli.py", "scenarios.py", "analysis/figures.py"):
        assert name not in sources


def test_the_package_uses_the_directory_of_its_current_sources():
    directory = numba_cache.Configure()
    assert directory.name == f"numba-{numba_cache.SourceKey()}"
    assert os.environ["NUMBA_CACHE_DIR"] == str(directory)
    import numba.core.config

    assert numba.core.config.CACHE_DIR == str(directory)


def test_prune_keeps_the_current_and_the_two_last_compiled_keys(tmp_path, monkeypatch):
    import time

    root = tmp_path / "pkg"
    (root / "__pycache__").mkdir(parents=True)
    (root / "a.py").write_text("from numba import njit\n\n@njit(cache=True)\ndef f(x):\n    return x\n")
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    current = root / "__pycache__" / f"numba-{numba_cache.SourceKey(root)}"
    current.mkdir()
    older = []
    for i in range(4):
        path = root / "__pycache__" / f"numba-old{i}"
        path.mkdir()
        (path / "f.nbi").write_text("")
        stamp = time.time() - 100 * (4 - i)  # old3 the most recent
        os.utime(path / "f.nbi", (stamp, stamp))
        older.append(path)
    (root / "__pycache__" / "a.f-3.py311.nbi").write_text("")  # from before the keyed cache
    removed = numba_cache.Prune(root)
    assert current.is_dir() and older[3].is_dir() and older[2].is_dir()
    assert not older[0].exists() and not older[1].exists()
    assert not (root / "__pycache__" / "a.f-3.py311.nbi").exists()
    assert len(removed) == 3


def test_the_sources_follow_module_level_imports_of_every_form(tmp_path):
    root = tmp_path / "pkg"
    (root / "sub").mkdir(parents=True)
    for name in ("__init__.py", "sub/__init__.py", "c.py", "d.py", "f.py", "g.py", "h.py", "unused.py",
                 "late.py"):
        (root / name).write_text("X = 1\n")
    (root / "sub" / "e.py").write_text("import pkg.d\nfrom .. import f, g\n")  # reached through b
    (root / "b.py").write_text("from pkg.sub.e import X\n")
    (root / "a.py").write_text(
        "from pkg import (\n    b,  # the laws (see c)\n    c as constants,\n)\n"
        "try:\n    from . import h\nexcept ImportError:\n    h = None\n"
        "import numba as nb\n\n\n@nb.njit(cache=True)\ndef f(x):\n    return x\n\n\n"
        "def later():\n    from pkg import late  # inside a function: not a global a kernel reads\n")
    (root / ".#a.py").symlink_to(tmp_path / "nowhere")  # an editor's lock file: a broken link
    sources = {str(p.relative_to(root)) for p in numba_cache.KernelSources(root)}
    assert sources == {"__init__.py", "a.py", "b.py", "c.py", "d.py", "f.py", "g.py", "h.py",
                       "sub/__init__.py", "sub/e.py"}


def test_a_base_that_cannot_be_written_moves_the_cache_to_the_users(tmp_path, monkeypatch):
    blocked = tmp_path / "a_file"
    blocked.write_text("")  # NUMBA_CACHE_DIR/numba-<key> cannot be made under a file
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(blocked))
    monkeypatch.delenv("MOCA_DRAKE_NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    import numba.core.config

    before = numba.core.config.CACHE_DIR
    try:
        directory = numba_cache.Configure()
        assert directory == tmp_path / "xdg" / "moca-drake" / f"numba-{numba_cache.SourceKey()}"
        assert directory.is_dir() and os.environ["NUMBA_CACHE_DIR"] == str(directory)
    finally:
        monkeypatch.undo()
        os.environ["NUMBA_CACHE_DIR"] = os.environ["MOCA_DRAKE_NUMBA_CACHE_DIR"] = before
        numba.core.config.CACHE_DIR = before
