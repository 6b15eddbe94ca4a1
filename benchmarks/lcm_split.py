"""The controller's side of the LCM seam alone (``moca-drake run SCENARIO --robot lcm``), unpaced.

The controllers, the human side and the operator of a scenario (moca_drake.app.lcm_controller.
MakeLcmController, on an in-process ``memq://`` LCM) answer a stand-in robot: every command is
answered at once with the next status (the arm moving on a smooth trajectory, so that nothing is
served from a cache), one per 1 ms tick, as lcm-sim in lockstep does. Prints one JSON object:

- ``controller_us_per_tick``: wall time per tick of the controller's side (StatusDrivenStepper.
  step: LCM handling, the tick's AdvanceTo, the command's encoding), the stand-in robot's own
  time left out, its mean and its p99, p99.9 and largest (``frame_ticks``: the same apart for the
  ticks that handle an 80 Hz frame of the human interface and those that do not; ``stage_ticks``:
  by the stage of the frame they handle, moca_drake.human.human_side.STAGE_OFFSET);
  ``realtime_factor_unpaced`` = 1000 /
  the mean; ``mode_at_end`` 1 when the run reached Manipulation (the stand-in robot's base does
  not move, so door_opening's operator, driving to the door, never switches: the run times
  Locomotion).
- ``held_status_us_per_tick_one_call`` and ``..._per_tick_calls``: the same diagram with a status
  that does not change, advanced 1 s in one AdvanceTo and in 1000 (one per tick): the
  controllers' own cost, and what calling AdvanceTo once per tick adds (the Simulator
  redetermines the witness functions of every system at the end of each call: about 2 µs per
  Python system).
- ``plant_only_us_per_step``: the scene's plant alone, timed in the same run (benchmarks/plant_only.py),
  and ``controller_tick_over_plant_only_step``: the figures of two machines compare as ratios.
- ``decode_us``: per message, the receivers' decoding and checks (moca_drake.devices.lcm_robot.
  DecodeArmStatus, DecodeSignal: the generated decoder, run once in LCM's callback), against the
  deep copy of a Python message that Drake's LcmSubscriberSystem of a Python type makes at its
  every update and context copy: what the change to the receivers bought (the side cost 1418 µs
  per tick before it on the 2-core machine of 2026-12-20, 446-501 µs after, docs/lcm.md).

    python benchmarks/lcm_split.py [--scenario door_opening] [--seconds 3] [--operator SOURCE]
"""

import argparse
import copy
import json
import math
import time

import numpy as np
from pydrake.lcm import DrakeLcm

import drake as lcmtypes
from moca_drake.app.lcm_controller import MakeLcmController
from moca_drake.devices.lcm_robot import BASE_STATUS_NAMES, CHANNELS, DecodeArmStatus, DecodeSignal
from moca_drake.plant.models import Q_READY
from moca_drake.app.scenario_config import LoadScenario, ScenarioPath
from moca_drake.devices.operator_source import OperatorSource
from moca_drake.human.human_side import STAGE_OFFSET
from plant_only import HeldPlant


FRAME_S = 1.0 / 80.0  # the human interface's period


def _stage_in_tick(t0: float, t1: float) -> int:
    """The stage of an 80 Hz frame whose instant the tick [t0, t1) handles (0 the source's frame,
    1 the estimators', 2 the virtual torques' and the planner's), -1 none: the instants as Drake
    computes them (offset + k * period), compared without a tolerance."""
    for d in range(3):
        offset = d * STAGE_OFFSET
        k = math.floor((t0 - offset) / FRAME_S)
        for j in (k - 1, k, k + 1, k + 2):
            if t0 <= offset + j * FRAME_S < t1:
                return d
    return -1


def _tail(ticks) -> dict:
    us = 1e6 * np.asarray(ticks)
    return {"ticks": int(us.size), "median_us": round(float(np.median(us)), 1),
            "p99_9_us": round(float(np.percentile(us, 99.9)), 1), "max_us": round(float(us.max()), 1),
            "over_1_ms": int((us > 1000.0).sum())}


def _status_messages():
    arm = lcmtypes.lcmt_panda_status()
    arm.num_joints = 7
    for name in ("joint_position_desired", "joint_velocity_desired", "joint_acceleration_desired", "joint_torque",
                 "joint_torque_desired", "joint_torque_external"):
        setattr(arm, name, [0.0] * 7)
    arm.control_mode = lcmtypes.lcmt_panda_status.CONTROL_MODE_TORQUE
    base = lcmtypes.lcmt_drake_signal()
    base.dim, base.coord, base.val = 6, list(BASE_STATUS_NAMES), [0.0] * 6
    return arm, base


def _publish(lcm, arm, base, k, moving=True):
    t = k * 1e-3
    phase = 2 * np.pi * 0.5 * t + np.arange(7)
    arm.joint_position = list(Q_READY + (0.05 * np.sin(phase) if moving else 0.0))
    arm.joint_velocity = list(0.05 * np.pi * np.cos(phase) if moving else np.zeros(7))
    arm.utime, arm.robot_utime, base.timestamp = 1_000_000 + k, 1000 * k, 1000 * k
    lcm.Publish(CHANNELS["base_status"], base.encode())
    lcm.Publish(CHANNELS["status"], arm.encode())


def Measure(scenario_name: str, seconds: float, robot_tick: str = "fused", operator: str | None = None) -> dict:
    scenario = LoadScenario(ScenarioPath(scenario_name))
    scenario.settings = dict(scenario.settings, robot_tick=robot_tick)
    lcm = DrakeLcm("memq://")
    simulator, teleop, stepper, _, _ = MakeLcmController(scenario, lcm,
                                                        OperatorSource.Parse(operator) if operator else None)
    arm, base = _status_messages()
    n = int(round(seconds * 1000))
    warm = 200
    for k in range(warm):
        _publish(lcm, arm, base, k)
        stepper.step(0.0)
    ticks = np.empty(n)
    # Which stage of an 80 Hz frame a tick handles (moca_drake.human.human_side.STAGE_OFFSET): 0
    # the source's frame, 1 the estimators', 2 the virtual torques' and the planner's; -1 none. A
    # tick advances [t, t + 1 ms): it handles the events at t and those before t + 1 ms.
    stage = np.full(n, -1)
    for k in range(warm, warm + n):
        _publish(lcm, arm, base, k)
        t = simulator.get_context().get_time()
        t_next = (round(t / 1e-3) + 1) * 1e-3  # the tick's end, as StatusDrivenStepper computes it
        stage[k - warm] = _stage_in_tick(t, t_next)
        start = time.perf_counter()
        stepper.step(0.0)
        ticks[k - warm] = time.perf_counter() - start
    frame = stage == 0
    per_tick = 1e6 * float(np.mean(ticks))
    mode = teleop["mode_switch"]
    manipulation = float(mode.GetOutputPort("mode").Eval(mode.GetMyContextFromRoot(simulator.get_context()))[0])
    # The same diagram, the status held: its own cost, in one call and in one call per tick.
    _publish(lcm, arm, base, warm + n, moving=False)
    lcm.HandleSubscriptions(0)
    t0 = simulator.get_context().get_time()
    start = time.perf_counter()
    simulator.AdvanceTo(t0 + 1.0)
    one_call = 1e3 * (time.perf_counter() - start)
    k0 = round((t0 + 1.0) / 1e-3)
    start = time.perf_counter()
    for k in range(1, 1001):
        simulator.AdvanceTo((k0 + k) * 1e-3)
    per_call = 1e3 * (time.perf_counter() - start)
    # Decoding, per message.
    _publish(DrakeLcm("memq://"), arm, base, 1)
    arm_bytes, base_bytes = arm.encode(), base.encode()
    reps = 2000

    def each(f, *args):
        start = time.perf_counter()
        for _ in range(reps):
            f(*args)
        return round(1e6 * (time.perf_counter() - start) / reps, 1)

    # The reference, timed in the same run: the scene's plant alone (benchmarks/plant_only.py), so
    # that another machine's figures compare as ratios.
    held = HeldPlant(scenario.scene)
    held.advance(0.05)
    start = time.perf_counter()
    held.advance(0.3)
    plant_us = 1e6 * (time.perf_counter() - start) / 300
    return {"scenario": scenario_name, "operator": operator or "synthetic", "ticks": n, "controller_us_per_tick": round(per_tick, 1),
            "plant_only_us_per_step": round(plant_us, 1),
            "controller_tick_over_plant_only_step": round(per_tick / plant_us, 2),
            "controller_us_per_tick_p99": round(1e6 * float(np.percentile(ticks, 99)), 1),
            "controller_us_per_tick_p99_9": round(1e6 * float(np.percentile(ticks, 99.9)), 1),
            "controller_us_per_tick_max": round(1e6 * float(np.max(ticks)), 1),
            "frame_ticks": {part: _tail(ticks[sel]) for part, sel in (("with_a_frame", frame), ("without", ~frame))},
            "stage_ticks": {part: _tail(ticks[stage == d]) for part, d in
                            (("frame", 0), ("estimators", 1), ("virtual_torques_and_planner", 2), ("none", -1))},
            "mode_at_end": manipulation,
            "realtime_factor_unpaced": round(1000.0 / per_tick, 2),
            "held_status_us_per_tick_one_call": round(one_call, 1),
            "held_status_us_per_tick_calls": round(per_call, 1),
            "decode_us": {"arm_status_checked": each(DecodeArmStatus, arm_bytes),
                          "base_status_checked": each(DecodeSignal, base_bytes, BASE_STATUS_NAMES),
                          "deep_copy_of_a_python_arm_status": each(copy.deepcopy, arm)}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="door_opening")
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--operator", default=None, help="an --operator source (default: the scenario's synthetic "
                        "operator), e.g. landmarks:tests/data/cmu_02_06_landmarks.npz")
    parser.add_argument("--robot-tick", choices=("fused", "systems", "both"), default="fused",
                        help="the robot side's 1 kHz systems fused (the default) or one system each; both: "
                             "each in turns, three rounds, and the ratio of the medians of their mean ticks")
    args = parser.parse_args()
    if args.robot_tick != "both":
        print(json.dumps(Measure(args.scenario, args.seconds, args.robot_tick, args.operator), indent=2))
        return
    # In turns, three rounds (the machine's speed drifts by tens of percent between minutes): the
    # ratio of the medians of the mean ticks, and each round's.
    rounds = [{build: Measure(args.scenario, args.seconds, build, args.operator) for build in ("systems", "fused")}
              for _ in range(3)]
    median = {build: float(np.median([r[build]["controller_us_per_tick"] for r in rounds])) for build in ("systems", "fused")}
    print(json.dumps({**rounds[-1]["fused"], "systems": rounds[-1]["systems"],
                      "mean_tick_us_per_round": [{b: r[b]["controller_us_per_tick"] for b in r} for r in rounds],
                      "tick_ratio_fused_over_systems": round(median["fused"] / median["systems"], 3)}, indent=2))


if __name__ == "__main__":
    main()
