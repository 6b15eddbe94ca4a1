"""MOCA-Drake: a Drake simulation of the MOCA loco-manipulation teleoperation framework.

Wu, Balatti, Lorenzini, Zhao, Kim, Ajoudani, "A Teleoperation Interface for Loco-Manipulation
Control of Mobile Collaborative Robotic Assistant", IEEE RA-L 4(4), 2019.

The package in layers, bottom up (docs/architecture.md): ``plant`` (the simulated MOCA and its
firmware stand-ins), ``robot`` (the controllers), ``human`` (the operator's models and
estimators), ``devices`` (files, streams, wires, and the choice of an operator source),
``analysis`` (what a run measures), ``teleoperation`` (the loop of Fig. 2), ``app`` (scenarios,
sweeps, the fault matrix, the LCM runners, the CLI). What a researcher composes is exported here,
imported when first used::

    from moca_drake import BuildScenario
    run = BuildScenario("door_opening")   # the loop built, its Simulator initialized
    run.Advance(10.0)                     # 10 s of simulated time
"""

import importlib

__version__ = "0.1.0"

# numba's cache keyed by the sources its kernels are compiled from (before any kernel is defined).
from moca_drake import numba_cache as _numba_cache  # noqa: E402

_numba_cache.Configure()

#: The Python API: name -> the module that defines it.
_API = {
    # A scenario, loaded by name or path, built and run.
    "LoadScenario": "moca_drake.app.scenario_config",
    "ScenarioConfig": "moca_drake.app.scenario_config",
    "ScenarioNames": "moca_drake.app.scenario_config",
    "ScenarioPath": "moca_drake.app.scenario_config",
    "BuildScenario": "moca_drake.app.scenarios",
    "ScenarioRun": "moca_drake.app.scenarios",
    "RunScenario": "moca_drake.app.scenarios",
    "ResolveTasks": "moca_drake.app.scenario_config",
    "ScenarioTeleoperationConfig": "moca_drake.app.scenario_config",
    "run_locomotion": "moca_drake.app.demo_locomotion",
    # The loop of Fig. 2 and its pieces, to wire one's own.
    "MakeTeleoperationDiagram": "moca_drake.teleoperation",
    "TeleoperationConfig": "moca_drake.teleoperation",
    "RobotInterface": "moca_drake.teleoperation",
    "Teleoperation": "moca_drake.teleoperation",
    "Operator": "moca_drake.devices.operator_source",
    "HumanSide": "moca_drake.human.human_side",
    "RobotSide": "moca_drake.robot.robot_side",
    "AddControlCore": "moca_drake.robot.robot_side",
    "AddRobotControl": "moca_drake.robot.robot_side",
    "ArmController": "moca_drake.robot.robot_side",
    "OverlayConfig": "moca_drake.analysis.overlay",
    "MakeMeshcat": "moca_drake.analysis.visualization",
    "SaveRecordingHtml": "moca_drake.analysis.visualization",
    "LcmRobotConfig": "moca_drake.devices.lcm_robot",
    "InputError": "moca_drake.errors",
    "OperatorSource": "moca_drake.devices.operator_source",
    "AddOperatorSource": "moca_drake.devices.operator_source",
    "AddHumanSide": "moca_drake.human.human_side",
    "AddRobotSide": "moca_drake.robot.robot_side",
    "AddMocaPlant": "moca_drake.plant.moca_plant",
    "MocaPlantConfig": "moca_drake.plant.moca_plant",
    "AdvanceWithGrasp": "moca_drake.plant.grasp",
    "AddLcmRobotInterface": "moca_drake.devices.lcm_robot",
    # The systems of Fig. 2.
    "CopEstimator": "moca_drake.human.cop_estimator",
    "VirtualTorques": "moca_drake.human.virtual_torques",
    "ModeSwitch": "moca_drake.human.mode_switch",
    "MotionPlanner": "moca_drake.human.motion_planner",
    "TeleImpedance": "moca_drake.human.tele_impedance",
    "SyntheticOperator": "moca_drake.human.synthetic_operator",
    "Admittance": "moca_drake.robot.admittance",
    "WholeBodyImpedanceController": "moca_drake.robot.whole_body_impedance",
    "ArmImpedanceController": "moca_drake.robot.arm_impedance",
    "ExternalTorqueObserver": "moca_drake.robot.external_torque_observer",
    "CollisionReflex": "moca_drake.robot.collision_reflex",
}
__all__ = sorted(_API)


def __getattr__(name):
    if name in _API:
        value = getattr(importlib.import_module(_API[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'moca_drake' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_API))
