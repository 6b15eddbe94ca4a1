"""The Panda's drives' reflected inertia (models/moca/panda_arm.urdf's drake:rotor_inertia and
drake:gear_ratio; MocaPlantConfig.reflected_inertia): checked against a second library, held the
same in the plant and in the controllers' models, and what it does to a joint-impedance loop at
1 kHz (libfranka's example gains, over LCM from a client of the message definitions)."""

import re
from pathlib import Path

import numpy as np
import pytest
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import MultibodyForces
from pydrake.systems.framework import DiagramBuilder

from moca_drake.plant.controller_plant import MakeMocaControllerPlant
from moca_drake.plant.moca_plant import AddMocaPlant, MocaPlantConfig
from moca_drake.robot.compiled_model import CompiledChain

PANDA_URDF = Path(__file__).resolve().parents[1] / "models" / "moca" / "panda_arm.urdf"
#: Franka's reflected inertias of the FR3's axes (kg m²), as Drake's franka_description README
#: gives them: written here from that table, not read from the package.
REFLECTED = np.array([0.605721456, 0.605721456, 0.462474144, 0.462474144, 0.205544064, 0.205544064, 0.205544064])


def _pinocchio_arm(armature):
    """The arm's URDF in Pinocchio (its visuals and collisions left out: urdfdom has no capsule),
    with ``armature`` on its joints (Pinocchio's crba adds it to M's diagonal, rnea adds armature·q̈)."""
    pin = pytest.importorskip("pinocchio")
    xml = re.sub(r"<(visual|collision)\b.*?</\1>", "", PANDA_URDF.read_text(), flags=re.S)
    model = pin.buildModelFromXML(xml)
    model.armature = np.asarray(armature, float)
    return pin, model, model.createData()


def _drake_arm():
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(PANDA_URDF))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("panda_link0"))
    plant.Finalize()
    return plant, plant.CreateDefaultContext()


def test_the_arm_with_its_drives_is_pinocchios_with_the_same_armature():
    """Drake parses the URDF's gear ratio and rotor inertia into ρ = rotor_inertia · gear_ratio²,
    Franka's figure for each axis; its M(q) and inverse dynamics M q̈ + C q̇ − τ_g are Pinocchio's
    (crba, rnea) with that armature, to round-off (1e-12 relative), at random states."""
    plant, context = _drake_arm()
    actuators = [plant.get_joint_actuator(i) for i in plant.GetJointActuatorIndices()]
    np.testing.assert_allclose([a.default_reflected_inertia() for a in actuators], REFLECTED, rtol=1e-12)
    pin, model, data = _pinocchio_arm(REFLECTED)
    _, links, links_data = _pinocchio_arm(np.zeros(7))
    rng = np.random.default_rng(0)
    lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    for _ in range(20):
        q = rng.uniform(lower, upper)
        v, a = rng.uniform(-2.0, 2.0, 7), rng.uniform(-5.0, 5.0, 7)
        plant.SetPositions(context, q)
        plant.SetVelocities(context, v)
        M = plant.CalcMassMatrix(context)
        M_pin = pin.crba(model, data, q)
        M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T
        np.testing.assert_allclose(M, M_pin, rtol=0.0, atol=1e-12 * np.abs(M).max())
        forces = MultibodyForces(plant)
        plant.CalcForceElementsContribution(context, forces)  # gravity
        tau = plant.CalcInverseDynamics(context, a, forces)
        np.testing.assert_allclose(tau, pin.rnea(model, data, q, v, a), rtol=0.0, atol=1e-12 * max(1.0, np.abs(tau).max()))
        # The drives add ρ q̈ and nothing else: the links alone in Pinocchio, plus diag(ρ).
        M_links = pin.crba(links, links_data, q)
        M_links = np.triu(M_links) + np.triu(M_links, 1).T
        np.testing.assert_allclose(M - M_links, np.diag(REFLECTED), atol=1e-12)


@pytest.mark.parametrize("reflected", [True, False])
def test_the_plant_and_every_model_of_the_controllers_have_the_same_drives(reflected):
    """With MocaPlantConfig.reflected_inertia on or off, the simulated robot's arm block of M, the
    controller plant's and the compiled chain's (what the impedance laws and the observer use) are
    the same at random states; on, they exceed the links' alone by ρ on the diagonal exactly."""
    builder = DiagramBuilder()
    moca = AddMocaPlant(builder, "empty", MocaPlantConfig(reflected_inertia=reflected))
    assert moca.reflected_inertia is reflected
    sim, sim_context = moca.plant, moca.plant.CreateDefaultContext()
    model = MakeMocaControllerPlant(reflected_inertia=reflected)
    links = MakeMocaControllerPlant(reflected_inertia=False)
    plant, context = model.plant, model.plant.CreateDefaultContext()
    links_context = links.plant.CreateDefaultContext()
    chain = CompiledChain(model)
    n = plant.num_velocities()
    terms = np.empty(4096)
    rng = np.random.default_rng(1)
    for _ in range(10):
        q = np.concatenate([rng.uniform(-1.0, 1.0, 3), rng.uniform(plant.GetPositionLowerLimits()[3:],
                                                                  plant.GetPositionUpperLimits()[3:])])
        plant.SetPositions(context, q)
        links.plant.SetPositions(links_context, q)
        M = plant.CalcMassMatrix(context)
        expected = np.diag(np.r_[np.zeros(3), REFLECTED if reflected else np.zeros(7)])
        np.testing.assert_allclose(M - links.plant.CalcMassMatrix(links_context), expected, atol=1e-12)
        chain.CalcTerms(np.concatenate([q, np.zeros(n)]), terms)
        M_chain = terms[2 * n:2 * n + n * n].reshape(n, n)
        np.testing.assert_allclose(M_chain, M, rtol=0.0, atol=1e-12 * np.abs(M).max())
        for joint, qi in zip(moca.arm_joints, q[3:]):
            joint.set_angle(sim_context, qi)
        arm = [j.velocity_start() for j in moca.arm_joints]
        M_sim = sim.CalcMassMatrix(sim_context)[np.ix_(arm, arm)]
        # The simulated hand's joints at their start, the arm's block is the lumped hand's (as
        # tests/test_models.py checks with the drives on).
        np.testing.assert_allclose(M_sim, M[3:, 3:], atol=1e-9)
        for i, a in enumerate(moca.arm_joints):
            actuator = [sim.get_joint_actuator(k) for k in sim.GetJointActuatorIndices()
                        if sim.get_joint_actuator(k).joint().index() == a.index()][0]
            assert actuator.default_reflected_inertia() == pytest.approx(REFLECTED[i] if reflected else 0.0, abs=1e-15)


def test_libfrankas_joint_impedance_gains_hold_the_arm_over_udpm():
    """libfranka's joint-impedance example gains (K = 600, 600, 600, 600, 250, 150, 50 N m/rad; D =
    50, 50, 50, 50, 30, 25, 15 N m s/rad) from a client written from the LCM message definitions,
    `lcm-sim empty` in its own process over udpm (lockstep), holding the start pose for 6 s with
    τ = τ_g(q) + K (q₀ − q) − D q̇, τ_g from Pinocchio on the arm's URDF (the hand's 0.5 kg left to
    K: a static offset of a few mrad). The discrete loop at h = 1 ms is stable only while h D/M_ii <
    2 on every joint: the wrist's links alone have M_77 ≈ 0.005 kg m² (h D/M ≈ 2.8, unstable), its
    drive adds 0.206. In the last 2 s: |q̇| ≤ 0.05 rad/s and |q − q₀| ≤ 0.05 rad on every joint."""
    import subprocess
    import sys
    import time

    from pydrake.lcm import DrakeLcm
    from test_lcm_robot import _free_udp_port
    from test_lcm_sim import Client, _answer_until_it_exits

    pin, model, data = _pinocchio_arm(REFLECTED)
    K = np.array([600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0])
    D = np.array([50.0, 50.0, 50.0, 50.0, 30.0, 25.0, 15.0])
    url = f"udpm://239.255.76.67:{_free_udp_port()}?ttl=0"
    sim = subprocess.Popen([sys.executable, "-m", "moca_drake.app.cli", "lcm-sim", "empty", "--duration", "6",
                            "--lcm-url", url, "--commands-timeout", "60"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lcm = DrakeLcm(url)
    q0 = []

    def joint_impedance(status):
        q, v = np.array(status.joint_position), np.array(status.joint_velocity)
        if not q0:
            q0.append(q.copy())
        return pin.computeGeneralizedGravity(model, data, q) + K * (q0[0] - q) - D * v

    client = Client(lcm, joint_impedance)
    # The deadline is for a hung process only: lockstep waits for each command.
    out, err = _answer_until_it_exits(sim, lcm, client, time.monotonic() + 600.0, timeout=60.0)
    assert sim.returncode == 0 and "Traceback" not in err, err
    t = 1e-6 * np.array([s.robot_utime for s in client.statuses])
    assert t[-1] > 5.9
    last = t > t[-1] - 2.0
    q = np.array([s.joint_position for s in client.statuses])[last]
    v = np.array([s.joint_velocity for s in client.statuses])[last]
    assert np.abs(v).max() <= 0.05, np.abs(v).max(axis=0)
    assert np.abs(q - q0[0]).max() <= 0.05, np.abs(q - q0[0]).max(axis=0)
