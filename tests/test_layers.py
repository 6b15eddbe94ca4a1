"""The package's layers (docs/architecture.md): walking every module's imports with ast, no module
imports one of a layer above its own, the modules' top-level imports form no cycle, imports are at
module top but where a module states why not, and no module is over MAX_LINES (470) lines. The walk
sees absolute and relative imports alike (``from . import x``, ``from ..app import cli``), which a
planted module checks."""

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "moca_drake"

#: Bottom up. A module's layer is its package's (a top-level module's: its own entry).
LAYERS = (
    ("errors", "rotations", "numba_cache", "primitives", "json_out"),
    ("plant",),
    ("robot",),
    ("human",),
    ("devices",),
    ("analysis",),
    ("teleoperation",),
    ("app",),
)
#: Modules whose imports inside functions are on purpose, and why.
LAZY = {
    "moca_drake.app.cli": "each command imports what it needs: --help and a bad option answer without Drake",
    "moca_drake.app.cli_run": "as moca_drake.app.cli",
    "moca_drake.app.kernels": "the compile workers import the kernels' modules only; the recording workloads "
                              "(scenarios, the locomotion demo) only when recording",
}
MAX_LINES = 470


def _modules():
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        yield name, path


def _layer(name: str) -> int:
    first = name.split(".")[1] if "." in name else None
    for i, layer in enumerate(LAYERS):
        if first in layer:
            return i
    raise AssertionError(f"{name}: in no layer of tests/test_layers.py")


def _absolute(node: ast.ImportFrom, importer: str, is_package: bool) -> str | None:
    """The absolute module an ImportFrom names (``from ..app import cli`` in moca_drake.human.emg:
    moca_drake.app), or None for an import from outside the package."""
    if node.level == 0:
        return node.module if node.module and node.module.startswith("moca_drake") else None
    package = importer.split(".") if is_package else importer.split(".")[:-1]
    keep = len(package) - (node.level - 1)
    base = package[:keep] if keep >= 1 else []
    if not base or base[0] != "moca_drake":
        raise AssertionError(f"{importer}: a relative import past the package's top")
    return ".".join(base + ([node.module] if node.module else []))


def _imports(path: Path, text: str | None = None, name: str | None = None):
    """(module imported, at module top) for each import of a moca_drake module in ``path`` (or in
    ``text``, as the module ``name``), relative imports made absolute."""
    if name is None:
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
    is_package = path.name == "__init__.py"
    tree = ast.parse(path.read_text() if text is None else text)
    top = {id(node) for node in tree.body}
    for node in ast.walk(tree):
        module = _absolute(node, name, is_package) if isinstance(node, ast.ImportFrom) else None
        if module is not None:
            names = [f"{module}.{a.name}" for a in node.names]
            yield from ((n if (PACKAGE.parent / (n.replace(".", "/") + ".py")).exists() else module,
                         id(node) in top) for n in names)
        elif isinstance(node, ast.Import):
            yield from ((a.name, id(node) in top) for a in node.names if a.name.startswith("moca_drake."))


MODULES = dict(_modules())
PACKAGED = {name: path for name, path in MODULES.items() if name != "moca_drake"}  # the API (__init__) is above all


def test_no_module_imports_from_a_layer_above_its_own():
    upward = {name: sorted({m for m, _ in _imports(path) if m != "moca_drake" and _layer(m) > _layer(name)})
              for name, path in PACKAGED.items()}
    assert {name: above for name, above in upward.items() if above} == {}


def test_imports_are_at_module_top_unless_a_module_says_why():
    inner = {name: sorted({m for m, at_top in _imports(path) if not at_top}) for name, path in PACKAGED.items()
             if name not in LAZY}
    assert {name: found for name, found in inner.items() if found} == {}


def test_the_top_level_imports_form_no_cycle():
    graph = {name: {m for m, at_top in _imports(path) if at_top and m in MODULES and m != name}
             for name, path in MODULES.items()}
    done, path, cycles = set(), [], []

    def visit(node):
        if node in path:
            cycles.append(" -> ".join(path[path.index(node):] + [node]))
            return
        if node in done:
            return
        path.append(node)
        for nxt in sorted(graph[node]):
            visit(nxt)
        path.pop()
        done.add(node)

    for node in sorted(graph):
        visit(node)
    assert cycles == []
    assert sum(len(edges) for edges in graph.values()) > 100  # the walk found the package's imports


def test_the_walk_sees_what_python_imports():
    """The ast walk is checked against itself: teleoperation imports the robot side, and the
    robot side the controllers (a walk that found nothing would pass every test above)."""
    assert ("moca_drake.robot.robot_side", True) in set(_imports(MODULES["moca_drake.teleoperation"]))
    assert ("moca_drake.robot.whole_body_impedance", True) in set(_imports(MODULES["moca_drake.robot.robot_side"]))


def test_the_walk_sees_relative_imports():
    """A module planted with relative imports (as moca_drake/human/emg.py): each is found and made
    absolute, the one inside a function too, the upward one is from a layer above, and one past
    the package's top is refused."""
    planted = ("from ..app import cli\nfrom . import body_model\nfrom .human_signal import POSE_SIZE\n"
               "def f():\n    from .. import errors\n")
    path = PACKAGE / "human" / "emg.py"
    found = set(_imports(path, planted, "moca_drake.human.emg"))
    assert {("moca_drake.app.cli", True), ("moca_drake.human.body_model", True),
            ("moca_drake.human.human_signal", True), ("moca_drake.errors", False)} <= found
    assert _layer("moca_drake.app.cli") > _layer("moca_drake.human.emg")
    try:
        set(_imports(path, "from .... import x\n", "moca_drake.human.emg"))
    except AssertionError as e:
        assert "past the package's top" in str(e)
    else:
        raise AssertionError("a relative import past the package's top was not refused")


def test_no_module_is_over_max_lines():
    lines = {name: len(path.read_text().splitlines()) for name, path in MODULES.items()}
    assert {name: n for name, n in lines.items() if n > MAX_LINES} == {}, "split them along their jobs"


def test_the_camera_is_a_room_of_its_own():
    """devices/camera holds the camera's modules (MediaPipe, the landmarks' files, filter and
    mapping, the webcam, the camera operator), and they import nothing else of devices/: the
    suit's and the LCM's wires could be rooms the same way. Within devices, only
    operator_source (the one place sources are picked) reaches into the camera."""
    camera = {name for name in MODULES if name.startswith("moca_drake.devices.camera.")}
    assert {n.rsplit(".", 1)[1] for n in camera} == {"mediapipe_pose", "landmark_frames", "landmark_filter",
                                                     "pose_landmarks", "webcam", "camera_operator"}
    for name in camera:
        for imported, _ in _imports(MODULES[name]):
            if imported.startswith("moca_drake.devices."):
                assert imported.startswith("moca_drake.devices.camera"), f"{name} imports {imported}"
    for name, path in MODULES.items():
        if name.startswith("moca_drake.devices.") and not name.startswith("moca_drake.devices.camera"):
            reaches = [i for i, _ in _imports(path) if i.startswith("moca_drake.devices.camera")]
            assert not reaches or name == "moca_drake.devices.operator_source", f"{name} imports {reaches}"
