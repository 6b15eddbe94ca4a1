"""The Python API of README.md's "In Python": its example, run as written, prints the door turning on
its hinge under the loop (the base driven up to the closet, the handle grasped and pulled)."""

import contextlib
import io
from pathlib import Path
import re

README = Path(__file__).resolve().parents[1] / "README.md"


def _example() -> str:
    section = README.read_text().split("## In Python", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_the_readme_python_example_runs_and_the_door_turns():
    out = io.StringIO()
    namespace = {}
    with contextlib.redirect_stdout(out):
        exec(compile(_example(), "README.md (In Python)", "exec"), namespace)
    rows = [tuple(map(float, re.findall(r"[-+]?\d+\.\d+", line))) for line in out.getvalue().splitlines()]
    assert [t for t, _, _ in rows] == [2.0, 4.0, 6.0, 8.0, 10.0]
    assert abs(namespace["run"].time - 10.0) < 1e-9
    # Leaning, the operator drove the base forward to the closet (DriveTo x 0.12 m, tolerance 0.04).
    assert rows[0][1] > 0.05
    # The door stays shut until the hand has the handle (about 6.6 s), then turns under the pull.
    assert all(abs(door) < 0.5 for _, _, door in rows[:3]) and rows[4][2] > rows[3][2] > 0.5
