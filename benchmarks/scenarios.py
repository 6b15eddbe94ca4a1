"""Scenario benchmark: each scenario's real-time factor and where its wall time goes.

Prints JSON: per scenario, the simulated and wall time and the real-time factor of a plain run,
then, from a second run under cProfile, the share of the simulation's time (inside Simulator.AdvanceTo) spent in the plant (Drake's
C++ step, contact solver and framework: the time not spent in Python callbacks), in the robot
controllers (moca_drake.robot: impedance controllers, admittance, observer, base interface,
hand driver), in the human interface (moca_drake.human: the operator, CoP, virtual torques,
mode switch, planner, tele-impedance) and in the rest of the project's Python (the loop's glue,
grasp updates, monitors and loggers). Python callbacks are those Drake calls from C++; cProfile
slows Python down, so the shares are an upper bound for Python and the plain run's factor is the
one to quote.

    python benchmarks/scenarios.py [--scenarios navigation door_opening ...] [--duration S]
"""

import argparse
import cProfile
import json
import pstats

from moca_drake.scenarios import LoadScenario, RunScenario, ScenarioNames, ScenarioPath

CATEGORIES = (("controllers", "moca_drake/robot/"), ("human_interface", "moca_drake/human/"),
              ("other_python", "moca_drake/"))


def _shares(profile: cProfile.Profile) -> dict:
    """Shares of the time inside Simulator.AdvanceTo: the project's callbacks Drake calls from
    C++ during the step (their cumulative time, nested calls included), and the rest."""
    stats = pstats.Stats(profile).stats
    advance = next(v for k, v in stats.items() if k[0] == "~" and "AdvanceTo" in k[2])
    total = advance[3]
    totals = {name: 0.0 for name, _ in CATEGORIES}
    for (filename, _line, _func), (_cc, _nc, _tt, _ct, callers) in stats.items():
        category = next((name for name, marker in CATEGORIES if marker in filename.replace("\\", "/")), None)
        if category is None:
            continue
        for (caller_file, _l, caller), (_n, _c, _t, ct) in callers.items():
            if caller_file == "~" and "AdvanceTo" in caller:  # called by the Simulator's step itself
                totals[category] += ct
    shares = {name: round(value / total, 3) for name, value in totals.items()}
    shares["plant_and_framework"] = round(max(total - sum(totals.values()), 0.0) / total, 3)
    return shares


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenarios", nargs="*", default=None, help="default: all")
    parser.add_argument("--duration", type=float, default=None, help="simulated time per scenario (default: its own)")
    args = parser.parse_args()
    results = {}
    for name in args.scenarios or ScenarioNames():
        config = LoadScenario(ScenarioPath(name))
        metrics = RunScenario(config, duration=args.duration)
        profile = cProfile.Profile()
        profile.enable()
        RunScenario(LoadScenario(ScenarioPath(name)), duration=metrics["sim_time_s"])
        profile.disable()
        results[name] = {"sim_time_s": metrics["sim_time_s"], "wall_time_s": metrics["wall_time_s"],
                         "realtime_factor": metrics["realtime_factor"], "success": metrics["success"],
                         "time_shares_profiled": _shares(profile)}
    results["goal"] = "full_mission at least 5 times faster than real time (realtime_factor >= 5)"
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
