"""What a second process buys: the plant and the robot side per 1 ms step, each alone, both in one
process, and in two processes taking turns as the loop does (moca_drake/robot_process.py).

- ``plant_alone``: the scene's held plant (benchmarks/plant_only.py), one 1 ms AdvanceTo per step;
- ``robot_side_alone``: controller_tick.py's robot-side harness in Manipulation, one 1 ms
  AdvanceTo per tick;
- ``one_process``: both in this process, one step of each in turn (what the one-process loop asks
  of one core's caches: the plant's data and the controllers' in turn, every millisecond);
- ``two_processes``: the plant in a child process, the robot side here, strictly one after the
  other every step through moca_drake.robot_process.Channel (the robot side ticks, then the plant
  steps while this process waits, as in the loop's lockstep);
- ``round_trip``: a message to the child and its answer, nothing stepped (the channel's cost).

Without interference ``one_process`` would be the sum of the two alone; ``interference_us`` is
what it costs beyond that, and ``two_over_one`` the ratio of one process's step to two processes'
(above 1: the split pays on this machine). Rounds alternate the four measurements (ABAB), and the
figure of each is the median of its rounds. Prints JSON.

    python benchmarks/process_split.py [--scene wall_drilling] [--steps 3000] [--rounds 3]
"""

import argparse
import importlib.metadata
import json
import os
import platform
import subprocess
import sys
import tempfile
import time

import numpy as np

from controller_tick import robot_side_diagram
from moca_drake.robot_process import Channel, LinkStopped
from plant_only import HeldPlant
from pydrake.systems.analysis import Simulator

STATE = np.zeros(26)
COMMAND = np.zeros(15)
PING = np.concatenate([[1.0], np.zeros(14)])


class Harness:
    """The robot-side harness's Simulator, stepped 1 ms at a time."""

    def __init__(self):
        diagram, fixed = robot_side_diagram(manipulation=True)
        self.simulator = Simulator(diagram)
        context = self.simulator.get_mutable_context()
        for name, value in fixed.items():
            diagram.GetInputPort(name).FixValue(context, value)
        self.simulator.Initialize()
        self.simulator.AdvanceTo(0.5)  # warm up

    def step(self) -> None:
        self.simulator.AdvanceTo(self.simulator.get_context().get_time() + 1e-3)


class Plant:
    def __init__(self, scene: str):
        self.held = HeldPlant(scene)
        self.held.advance(0.1)  # warm up

    def step(self) -> None:
        self.held.advance(1e-3)


def per_step(steps: int, *stepped) -> float:
    """µs per step of ``stepped`` one after the other."""
    start = time.perf_counter()
    for _ in range(steps):
        for f in stepped:
            f()
    return (time.perf_counter() - start) / steps * 1e6


def child(path: str, scene: str) -> None:
    """The plant's process of ``two_processes``: waits for step k's turn, steps, answers k + 1."""
    channel = Channel(path, timeout=60.0)
    parent = os.getppid()
    channel.peer_alive = lambda: os.getppid() == parent
    plant = Plant(scene)
    channel.put_state(-1.0, STATE)  # ready
    k = 0
    try:
        while True:
            if channel.wait_command(float(k))[0] == 0.0:  # else a ping: answered at once
                plant.step()
            channel.put_state(float(k), STATE)
            k += 1
    except LinkStopped:  # the parent's stop; any other error ends this process with its traceback
        pass
    channel.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scene", default="wall_drilling")
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--child", nargs=2, metavar=("PATH", "SCENE"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(*args.child)
        return
    folder = "/dev/shm" if os.path.isdir("/dev/shm") else None
    fd, path = tempfile.mkstemp(prefix="moca-split-", dir=folder)
    os.close(fd)
    channel = Channel(path, create=True, timeout=60.0)
    process = subprocess.Popen([sys.executable, __file__, "--child", path, args.scene])
    channel.peer_alive = lambda: process.poll() is None
    harness, plant = Harness(), Plant(args.scene)
    channel.wait_state(-1.0)
    k = 0

    def turn():  # the robot side ticks, then the plant steps in the child while this one waits
        nonlocal k
        harness.step()
        channel.put_command(float(k), COMMAND)
        channel.wait_state(float(k))
        k += 1

    def ping():
        nonlocal k
        channel.put_command(float(k), PING)
        channel.wait_state(float(k))
        k += 1

    figures = {"plant_alone": [], "robot_side_alone": [], "one_process": [], "two_processes": []}
    try:
        round_trip = per_step(5000, ping)
        for _ in range(args.rounds):
            figures["plant_alone"].append(per_step(args.steps, plant.step))
            figures["robot_side_alone"].append(per_step(args.steps, harness.step))
            figures["one_process"].append(per_step(args.steps, harness.step, plant.step))
            figures["two_processes"].append(per_step(args.steps, turn))
    finally:
        channel.stop(0.0)
        process.wait(30.0)
        channel.close()
    median = {name: round(float(np.median(v)), 1) for name, v in figures.items()}
    print(json.dumps({
        "benchmark": "process_split", "drake": importlib.metadata.version("drake"),
        "python": platform.python_version(), "machine": platform.machine(), "processor": _processor(),
        "scene": args.scene, "steps": args.steps, "rounds": args.rounds,
        **{f"{name}_us": value for name, value in median.items()},
        "round_trip_us": round(round_trip, 1),
        "interference_us": round(median["one_process"] - median["plant_alone"] - median["robot_side_alone"], 1),
        "two_over_one": round(median["one_process"] / median["two_processes"], 3),
        "rounds_us": {name: [round(x, 1) for x in v] for name, v in figures.items()},
    }, indent=2))


def _processor() -> str:
    """The CPU's model name and its L2 cache (the interference depends on them)."""
    try:
        text = open("/proc/cpuinfo").read()
        model = next(line.split(":", 1)[1].strip() for line in text.splitlines() if line.startswith("model name"))
    except (OSError, StopIteration):
        return platform.processor()
    l2 = "/sys/devices/system/cpu/cpu0/cache/index2/size"
    return f"{model}, L2 {open(l2).read().strip()} per core" if os.path.exists(l2) else model


if __name__ == "__main__":
    main()
