"""The plant of a scene alone, the arm held without a controller: the reference the loop's cost is
read against (benchmarks/plant_step.py, benchmarks/scenarios.py).

``HeldPlant(scene)`` builds what ``AddMocaPlant`` builds (the plant, the base's velocity
interface and servo, the hand driver) with the arm held at q_ready by an explicit joint PD plus
the gravity torques of q_ready, in one of Drake's C++ primitives (an AffineSystem of the arm's
state): the arm is driven by a torque as in the loop, so the plant carries no SAP constraint for it,
and no Python controller runs. The base is commanded to stand still and the hand to stay open.
With ``sleep``, the scene's resting bodies fall asleep as in the loop (moca_drake.plant.sleep), the check
every 10 ms included in the time; without it (the default, the reference of benchmarks/scenarios.py
across releases) they stay awake.
"""

import math

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import AffineSystem, ConstantVectorSource

from moca_drake.plant.grasp import AdvanceWithGrasp
from moca_drake.plant.models import Q_READY
from moca_drake.plant.moca_plant import AddMocaPlant

# Joint PD of the hold (N m/rad, N m s/rad): stable as an explicit loop on the Panda's links at 1 ms.
HOLD_KP = np.array([600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0])
HOLD_KD = np.array([10.0, 10.0, 10.0, 4.0, 4.0, 4.0, 2.0])


class HeldPlant:
    """A Simulator of the held plant with its handles."""

    def __init__(self, scene: str, sleep: bool = False):
        self.sleep = sleep  # whether resting scene bodies sleep (moca_drake.plant.sleep), checked every 10 ms
        builder = DiagramBuilder()
        self.moca = moca = AddMocaPlant(builder, scene)
        plant = moca.plant
        probe = plant.CreateDefaultContext()
        g = -plant.CalcGravityGeneralizedForces(probe)
        g_arm = np.array([g[j.velocity_start()] for j in moca.arm_joints])
        # u = g(q_ready) + Kp (q_ready - q) - Kd v, from the arm's state (q, v).
        D = np.hstack([-np.diag(HOLD_KP), -np.diag(HOLD_KD)])
        hold = builder.AddNamedSystem("arm_hold", AffineSystem(
            np.zeros((0, 0)), np.zeros((0, 14)), np.zeros(0), np.zeros((7, 0)), D, g_arm + HOLD_KP * Q_READY, 0.0))
        builder.Connect(plant.get_state_output_port(moca.panda), hold.get_input_port())
        builder.Connect(hold.get_output_port(), moca.get_arm_actuation_input_port())
        for port, value in ((moca.get_base_velocity_commanded_input_port(), np.zeros(3)),
                            (moca.get_hand_closure_commanded_input_port(), np.zeros(1))):
            source = builder.AddSystem(ConstantVectorSource(value))
            builder.Connect(source.get_output_port(), port)
        self.diagram = builder.Build()
        self.simulator = Simulator(self.diagram)
        self.context = self.simulator.get_mutable_context()
        self.plant_context = plant.GetMyMutableContextFromRoot(self.context)
        moca.grasp.Initialize(self.plant_context)
        self.simulator.Initialize()

    def advance(self, duration: float) -> None:
        t = self.context.get_time() + duration
        if self.sleep:
            AdvanceWithGrasp(self.simulator, t, self.moca.plant, self.moca.grasp, self.moca.sleep)
        else:
            self.simulator.AdvanceTo(t)

    def asleep(self) -> list[str]:
        """The scene bodies asleep now."""
        return [n for n in self.moca.sleep.sleeper_names if self.moca.sleep.asleep(self.plant_context, n)]

    def constraint_counts(self) -> dict:
        """What the SAP problem of the next step holds at the current state: PD-controlled
        actuators, coupler constraints (from a <mimic>), active grasp constraints, joint-limit
        constraints (SAP adds one for a joint whose limit lies within 2 h |v| of its position,
        estimated here with the current velocity) and point-contact pairs."""
        plant, ctx = self.moca.plant, self.plant_context
        h = plant.time_step()
        pd = sum(1 for i in plant.GetJointActuatorIndices() if plant.get_joint_actuator(i).has_controller())
        grasp = self.moca.grasp
        grasp_ids = {cid for n in grasp.graspable_names for cid in grasp.constraint_ids(n)}
        active = [cid for cid in plant.GetConstraintIds() if plant.GetConstraintActiveStatus(ctx, cid)]
        grasps = 1 if grasp.grasped(ctx) is not None else 0
        # The models' other constraints are the <mimic> couplers.
        couplers = sum(1 for cid in active if cid not in grasp_ids)
        limits = 0
        for j in (plant.get_joint(i) for i in plant.GetJointIndices()):
            if j.num_positions() != 1 or j.num_velocities() != 1:
                continue
            q, v = j.GetOnePosition(ctx), j.GetOneVelocity(ctx)
            window = 2.0 * h * abs(v)
            lo, hi = j.position_lower_limits()[0], j.position_upper_limits()[0]
            if (math.isfinite(lo) and lo >= q - window) or (math.isfinite(hi) and hi <= q + window):
                limits += 1
        contacts = plant.get_contact_results_output_port().Eval(ctx).num_point_pair_contacts()
        return {"pd_actuators": pd, "couplers": couplers, "grasps": grasps, "joint_limits": limits,
                "contact_pairs": contacts}
