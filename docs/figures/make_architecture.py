"""Regenerates docs/figures/teleoperation_diagram.svg, the loop of Fig. 2 as Drake draws it:
MakeTeleoperationDiagram's diagram for the door scenario, GetGraphvizString(max_depth=1) rendered by
Graphviz's ``dot`` (Debian: ``apt-get install graphviz``).

    python docs/figures/make_architecture.py
"""

from pathlib import Path
import shutil
import subprocess
import sys

from moca_drake.app.scenario_config import LoadScenario, ResolveTasks, ScenarioPath, ScenarioTeleoperationConfig
from moca_drake.devices.operator_source import OperatorSource
from moca_drake.teleoperation import MakeTeleoperationDiagram

OUT = Path(__file__).resolve().with_name("teleoperation_diagram.svg")


def main() -> int:
    if shutil.which("dot") is None:
        print("make_architecture.py: Graphviz's dot is missing (apt-get install graphviz)", file=sys.stderr)
        return 2
    config = LoadScenario(ScenarioPath("door_opening"))
    teleop = MakeTeleoperationDiagram(ScenarioTeleoperationConfig(config, OperatorSource()),
                                      ResolveTasks(config.tasks, config.scene))
    dot = teleop.diagram.GetGraphvizString(max_depth=1)
    OUT.write_bytes(subprocess.run(["dot", "-Tsvg"], input=dot.encode(), capture_output=True, check=True).stdout)
    print(OUT)
    return 0


if __name__ == "__main__":
    sys.exit(main())
