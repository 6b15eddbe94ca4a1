"""Navigation (Sec. V, Fig. 4) through the Python API: the synthetic operator leans the base 3 m down
the course between the obstacles, then stands still in the dead-zone. Every second it prints what
the loop of Fig. 2 carries in Locomotion: the operator's CoP displacement ΔCP beyond the dead-zone
(the CoP estimator), the virtual torque of Eq. (16), the admittance's velocity command (Eq. 5)
and the base's pose, as the physics gave it.

Usage: python examples/navigation.py [--seed N]
(`moca-drake run navigation` runs the same scenario with its playback, figures and metrics.)
"""

import argparse

from moca_drake import BuildScenario, LoadScenario, ScenarioPath


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    config = LoadScenario(ScenarioPath("navigation"))
    config.seed = args.seed
    run = BuildScenario(config)
    cop = run.teleop["cop_estimator"].GetOutputPort("cop_displacement")
    tau = run.teleop["virtual_torques"].get_virtual_torque_output_port()
    command = run.teleop["admittance"].get_base_velocity_commanded_output_port()
    base = run.teleop.moca.get_base_state_output_port()
    print("   t s | ΔCP x, y mm | τ_vir F_x, F_y N | command ẋ, ẏ m/s | base x, y m")
    for t in range(1, int(run.duration) + 1):
        run.Advance(float(t))
        dcp, f, v, q = run.Eval(cop), run.Eval(tau), run.Eval(command), run.Eval(base)
        print(f"{t:6.1f} | {1e3 * dcp[0]:+6.1f} {1e3 * dcp[1]:+6.1f} | {f[0]:+7.1f} {f[1]:+7.1f} | "
              f"{v[0]:+6.3f} {v[1]:+6.3f} | {q[0]:+5.2f} {q[1]:+5.2f}")
        if t > 1 and run.TasksDone():
            break


if __name__ == "__main__":
    main()
