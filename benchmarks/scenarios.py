"""Scenario benchmark: each scenario's real-time factor, against the plant-only cost of its scene
measured in the same run.

For each scenario the whole loop runs as ``moca-drake run`` runs it (no outputs). Interleaved with
it, every 50 ms of simulated time, the scene's plant alone (the arm held by a C++ joint PD plus
gravity, no controller: benchmarks/plant_only.py) advances 10 ms, so that both see the same machine:
on a shared machine the speed of the cores changes by tens of percent within minutes, and a ratio
measured this way does not. The loop's wall time excludes the interleaved plant steps.

Prints JSON: per scenario, the simulated time, the loop's wall time and real-time factor, the
plant-only real-time factor and µs per step, the loop's µs per step and the ratio loop / plant-only
(how many plant steps' worth of time one loop step costs), and the scenario's success.

    python benchmarks/scenarios.py [--scenarios navigation door_opening ...] [--duration S]
                                   [--reflected-inertia on|off|both] [--contact-approximation sap|lagged|both]
                                   [--protective-field on|off|both] [--robot-tick fused|systems|both]
                                   [--load N]

``--load N`` runs N other processes burning a core each for the whole benchmark (a busy laptop:
``--load 1`` on two cores leaves the loop one core to share); the plant-only reference sees the
same load, so the ratio loop / plant-only stays comparable with a quiet run's.

``--reflected-inertia both`` runs each scenario without the Panda's drives' reflected inertia
(MocaPlantConfig.reflected_inertia False), then with it, and reports the ratio of their
loop / plant-only costs (on over off): what the drives cost, free of the machine's speed.
``--contact-approximation both`` does the same for MultibodyPlant's discrete contact approximation:
each scenario with "sap", then "lagged" (MocaPlantConfig.contact_approximation), the ratio of their
loop costs (lagged over sap) against the plant alone with SAP's in both.
``--robot-tick both`` runs each scenario with the robot side's 1 kHz systems one per component
(TeleoperationConfig.robot_tick "systems"), then fused in one RobotTick (moca_drake/robot/robot_tick.py,
the default), and reports the ratio of their loop / plant-only costs (fused over systems), the
ratio of their real-time factors, and any metric that differs (none should: the same tick).
``--protective-field both`` does the same for the base's protective field
(MocaPlantConfig.protective_field, moca_drake/plant/protective_field.py): each scenario without it,
then with it, the ratio of their loop costs (on over off); the plant-only reference keeps its
default, the field on, in both.

The simulated robot in a process of its own (moca_drake/robot_process.py, ``--processes 2``) was
removed on 2026-12-20: on the 2-core machines this runs on (the CI's kind) it bought 0.84-1.59x
per scenario over four runs of this benchmark (benchmarks/results/2026-12-18/round6, round8),
never the 1.2x on every scenario that would pay for its 620 lines; LCM is the process split users
need (benchmarks/lcm_split.py).
"""

import argparse
import importlib.metadata
import json
import platform
import subprocess
import sys
import time

from moca_drake.app.scenarios import RunScenario
from moca_drake.app.scenario_config import LoadScenario, ScenarioNames, ScenarioPath
from plant_only import HeldPlant

#: The metrics compared between two settings of one run (what a change of the model moves).
COMPARED = ("success", "goal_distance_m", "door_angle_deg", "holes", "valve_angle_deg", "max_torque_ratio",
            "peak_force_N", "tool_weight_N", "door_platform_clearance_min_m", "sim_time_s")
PLANT_CHUNK_S = 0.01  # plant-only simulated time per 50 ms of the loop
GOAL_REALTIME_FACTOR = 2.0


class Interleaved:
    """The progress callback of RunScenario: advances the plant-only simulation between the loop's
    50 ms chunks and keeps the loop's own wall time apart from the plant's. The loop is timed from
    its first chunk's end (so building the diagram is not counted) to its last."""

    def __init__(self, scene: str):
        self.held = HeldPlant(scene)
        self.held.advance(0.1)  # warm up
        self.loop_wall = 0.0
        self.loop_sim = 0.0
        self.plant_wall = 0.0
        self.plant_sim = 0.0
        self._resumed = None
        self._t = None

    def __call__(self, t: float, T: float) -> None:
        now = time.perf_counter()
        if self._resumed is not None:
            self.loop_wall += now - self._resumed
            self.loop_sim += t - self._t
        self._t = t
        self.held.advance(PLANT_CHUNK_S)
        end = time.perf_counter()
        self.plant_wall += end - now
        self.plant_sim += PLANT_CHUNK_S
        self._resumed = end


def measure(name: str, duration: float | None, reflected_inertia: bool = True,
            contact_approximation: str = "sap", protective_field: bool = True,
            robot_tick: str = "fused") -> tuple[dict, dict]:
    """One run of the scenario, interleaved with its plant alone: (figures, the run's metrics)."""
    config = LoadScenario(ScenarioPath(name))
    config.settings["robot_tick"] = robot_tick
    config.settings["plant.reflected_inertia"] = reflected_inertia
    config.settings["plant.contact_approximation"] = contact_approximation
    config.settings["plant.protective_field.enabled"] = protective_field
    probe = Interleaved(config.scene)
    start = time.perf_counter()
    metrics = RunScenario(config, duration=duration, progress=probe)
    total = time.perf_counter() - start
    loop_us = probe.loop_wall / probe.loop_sim * 1e3  # per 1 ms step
    plant_us = probe.plant_wall / probe.plant_sim * 1e3
    return {
        "sim_time_s": metrics["sim_time_s"],
        "loop_wall_time_s": round(probe.loop_wall, 2),
        "realtime_factor": round(probe.loop_sim / probe.loop_wall, 3),
        "loop_us_per_step": round(loop_us, 1),
        "plant_only_us_per_step": round(plant_us, 1),
        "plant_only_realtime_factor": round(1e3 / plant_us, 3),
        "loop_over_plant_only": round(loop_us / plant_us, 2),
        "success": metrics["success"],
        "benchmark_wall_time_s": round(total, 1),
    }, metrics


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenarios", nargs="*", default=None, help="default: all")
    parser.add_argument("--duration", type=float, default=None, help="simulated time per scenario (default: its own)")
    parser.add_argument("--reflected-inertia", choices=("on", "off", "both"), default="on",
                        help="the Panda's drives' reflected inertia (both: each scenario without, then with it)")
    parser.add_argument("--contact-approximation", choices=("sap", "lagged", "both"), default="sap",
                        help="the plant's discrete contact approximation (both: each scenario with sap, then lagged)")
    parser.add_argument("--protective-field", choices=("on", "off", "both"), default="on",
                        help="the base's protective field (both: each scenario without, then with it)")
    parser.add_argument("--robot-tick", choices=("fused", "systems", "both"), default="fused",
                        help="the robot side's 1 kHz systems fused in one RobotTick or one system per component "
                             "(both: each scenario with the systems, then fused)")
    parser.add_argument("--load", type=int, default=0, metavar="N",
                        help="N other processes, each burning a core, for the whole run (default 0: quiet)")
    args = parser.parse_args()
    if args.load < 0:
        parser.error("--load: a number of processes, 0 or more")
    if (args.reflected_inertia, args.contact_approximation, args.protective_field, args.robot_tick).count("both") > 1:
        parser.error("compare one thing at a time: --reflected-inertia both, --contact-approximation both, "
                     "--protective-field both or --robot-tick both")
    results = {"benchmark": "scenarios", "drake": importlib.metadata.version("drake"),
               "python": platform.python_version(), "machine": platform.machine(), "load_processes": args.load}
    burners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.load)]
    try:
        run_all(args, results)
    finally:
        for burner in burners:
            burner.kill()
            burner.wait()
    factors = [v["realtime_factor"] for v in results.values() if isinstance(v, dict)]
    results["goal"] = f"every scenario at least {GOAL_REALTIME_FACTOR}x real time"
    results["goal_met"] = bool(factors) and min(factors) >= GOAL_REALTIME_FACTOR
    print(json.dumps(results, indent=2))


def run_all(args, results: dict) -> None:
    field = args.protective_field != "off"
    for name in args.scenarios or ScenarioNames():
        on = args.reflected_inertia != "off"
        if args.robot_tick == "both":
            (systems, m_systems), (fused, m_fused) = (
                measure(name, args.duration, on, args.contact_approximation, field, build)
                for build in ("systems", "fused"))
            changed = {k: (m_systems.get(k), m_fused.get(k)) for k in COMPARED if m_systems.get(k) != m_fused.get(k)}
            results[name] = {**fused, "systems": systems, "results_changed": changed,
                             "cost_ratio_fused_over_systems": round(
                                 fused["loop_over_plant_only"] / systems["loop_over_plant_only"], 3),
                             "speedup_fused_over_systems": round(fused["realtime_factor"] / systems["realtime_factor"], 3)}
            continue
        if args.protective_field == "both":
            (off_, m_off), (on_, m_on) = (measure(name, args.duration, on, args.contact_approximation, flag)
                                          for flag in (False, True))
            changed = {k: (m_off.get(k), m_on.get(k)) for k in COMPARED + ("platform_contact_s",
                                                                           "platform_contact_force_max_N")
                       if m_off.get(k) != m_on.get(k)}
            results[name] = {**on_, "without_protective_field": off_, "results_changed": changed,
                             "cost_ratio_on_over_off": round(on_["loop_over_plant_only"] / off_["loop_over_plant_only"], 3)}
            continue
        if args.contact_approximation == "both":
            (sap, m_sap), (lagged, m_lagged) = (measure(name, args.duration, on, ca) for ca in ("sap", "lagged"))
            same = {k: (m_sap.get(k), m_lagged.get(k)) for k in COMPARED if m_sap.get(k) != m_lagged.get(k)}
            results[name] = {**lagged, "sap": sap, "results_changed": same,
                             "cost_ratio_lagged_over_sap": round(lagged["loop_over_plant_only"] / sap["loop_over_plant_only"], 3)}
            continue
        if args.reflected_inertia != "both":
            results[name] = measure(name, args.duration, on, args.contact_approximation, field)[0]
            continue
        off, on = (measure(name, args.duration, flag, args.contact_approximation, field)[0] for flag in (False, True))
        results[name] = {**on, "without_reflected_inertia": off,
                         "cost_ratio_on_over_off": round(on["loop_over_plant_only"] / off["loop_over_plant_only"], 3)}


if __name__ == "__main__":
    main()
