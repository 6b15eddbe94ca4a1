"""The robot's joint servos in the simulation: the stand-ins for the SUMMIT's wheel-velocity loops
and the SoftHand's motor, each an explicit PD in Drake's C++ primitives on a desired state that the
base velocity interface or the hand driver computes (on the real robot those loops are firmware).
"""

from dataclasses import dataclass

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import Joint, JointActuatorIndex
from pydrake.systems.primitives import MatrixGain, Multiplexer, Saturation


@dataclass
class BaseGains:
    """PD gains of the base joints: the stand-in for the SUMMIT's high-gain wheel-velocity loops.

    With about 70 kg moving in x and y and about 10 kg m² in yaw, the defaults give a critically
    damped loop at 30 rad/s: Kp = m ω², Kd = 2 m ω. A constant push F then deflects the base by F/Kp
    (0.8 mm for 50 N) and a commanded twist is tracked with no steady-state error.

    The PD is explicit (evaluated from the state at the start of each plant step, like a wheel
    servo sampled at the plant's rate), not one of the plant's implicit SAP PD constraints: at
    ω h = 0.03 and Kd h / m ≤ 0.09 (h = 1 ms, m ≥ 7 kg m² in yaw) the explicit loop is far inside
    its stability bound (ω h < 2), and the plant step is cheaper without the constraints.
    """

    kp_xy: float = 63000.0  # N/m
    kd_xy: float = 4200.0  # N s/m
    kp_yaw: float = 9000.0  # N m/rad
    kd_yaw: float = 600.0  # N m s/rad


@dataclass
class HandGains:
    """The SoftHand's servo: the synergy joint's PD on the driver's target, and the thumb's PD on
    ``thumb_ratio`` times the synergy joint's measured angle and velocity (the single tendon's
    coupling of the thumb to the fingers).

    Explicit, like the base's (``BaseGains``): with the links' inertias about their joints
    (fingers 1.23e-4 kg m², thumb 2.46e-5 kg m², from softhand.urdf) both loops have
    ω = sqrt(Kp / I) = 800 rad/s and ζ = 0.7. Sampled at h = 1 ms with the plant's semi-implicit
    Euler step, a PD loop is stable iff b = Kd h / I < 2 and a = Kp h² / I < 4 - 2b; here a = 0.65,
    b = 1.14 (a < 1.72). The stiffness keeps the open fingers' sag under gravity (their weight's
    moment over Kp) below 0.29 mrad (thumb 0.37 mrad), so the hand's centre of mass stays within
    15 µm of where the controllers' lumped hand model has it: a gravity mismatch of at most
    (m g d)² / Kp summed over fingers and thumb, 9e-6 N m (at the softer gains a mismatch of 4e-5 N m
    showed as a drift of an arm under pure gravity compensation). The targets stay ``joint_margin`` inside the joint limits, so that the
    resting hand is off its stops and the plant's step carries no constraint for the hand.
    """

    synergy_kp: float = 80.0  # N m/rad
    synergy_kd: float = 0.14  # N m s/rad
    thumb_kp: float = 16.0
    thumb_kd: float = 0.028
    thumb_ratio: float = 0.8  # thumb angle per synergy angle
    joint_margin: float = 0.02  # rad


#: Each Panda joint's reflected drive inertia, rotor_inertia × gear_ratio² (kg m²): Franka's figures
#: for the FR3's axes, which Drake's franka_description panda_arm.urdf carries as gear ratio 100 and
#: rotor inertia ρ/10⁴ (RobotLocomotion/models @2d626c34, franka_description/README.md, "Rotor
#: Inertia and Gear Ratio"); models/moca/panda_arm.urdf carries the same. The Panda's own are not
#: published; the FR3's are the best public figures for this arm (docs/design.md).
PANDA_REFLECTED_INERTIA = (0.605721456, 0.605721456, 0.462474144, 0.462474144, 0.205544064, 0.205544064, 0.205544064)


def SetReflectedInertia(plant: MultibodyPlant, arm_joints, enabled: bool) -> None:
    """Before Finalize: the arm actuators' reflected inertia as the model file gives it
    (``enabled``), or none (rotor inertia 0: the arm's links alone, the results before the drives
    were modelled). Drake adds ρ = rotor_inertia × gear_ratio² to the mass matrix's diagonal."""
    if enabled:
        return
    for joint in arm_joints:
        ActuatorOf(plant, joint).set_default_rotor_inertia(0.0)


def ActuatorOf(plant: MultibodyPlant, joint: Joint):
    # (GetJointActuatorIndices() is empty before Finalize(), so look through all actuators.)
    for i in range(plant.num_actuators()):
        actuator = plant.get_joint_actuator(JointActuatorIndex(i))
        if actuator.joint().index() == joint.index():
            return actuator
    raise ValueError(f"Joint {joint.name()!r} has no actuator.")


def AddBaseServo(builder, plant, summit_xl, base_joints, gains: BaseGains, desired) -> None:
    """The base joints' explicit PD, u = clamp(Kp (q_d - q) + Kd (v_d - v), ±effort), from the
    velocity interface's desired state and the measured base state, in Drake's C++ primitives
    (a Multiplexer, a MatrixGain and a Saturation, "base_servo_*")."""
    kp = np.array([gains.kp_xy, gains.kp_xy, gains.kp_yaw])
    kd = np.array([gains.kd_xy, gains.kd_xy, gains.kd_yaw])
    effort = np.array([ActuatorOf(plant, j).effort_limit() for j in base_joints])
    K = np.hstack([np.diag(kp), np.diag(kd), -np.diag(kp), -np.diag(kd)])
    AddLinearServo(builder, "base_servo", desired, plant.get_state_output_port(summit_xl), K, effort,
                    plant.get_actuation_input_port(summit_xl))


def AddLinearServo(builder, name: str, desired, measured, K: np.ndarray, effort: np.ndarray, actuation) -> None:
    """u = clamp(K [desired; measured], ±effort) into ``actuation``, in Drake's C++ primitives: a
    Multiplexer, a MatrixGain and a Saturation, named ``name``_states, _pd and _effort_limit."""
    stack = builder.AddNamedSystem(f"{name}_states", Multiplexer([desired.size(), measured.size()]))
    gain = builder.AddNamedSystem(f"{name}_pd", MatrixGain(K))
    limit = builder.AddNamedSystem(f"{name}_effort_limit", Saturation(-effort, effort))
    builder.Connect(desired, stack.get_input_port(0))
    builder.Connect(measured, stack.get_input_port(1))
    builder.Connect(stack.get_output_port(), gain.get_input_port())
    builder.Connect(gain.get_output_port(), limit.get_input_port())
    builder.Connect(limit.get_output_port(), actuation)


def AddHandServo(builder, plant, softhand, synergy_joint, gains: HandGains, desired) -> None:
    """The SoftHand's explicit servo (``HandGains``) in Drake's C++ primitives ("softhand_servo_*"):
    u_syn = Kp (q_d - q_syn) + Kd (v_d - v_syn), u_thumb = Kp' (r q_syn - q_thumb) + Kd' (r v_syn - v_thumb),
    each clamped at its actuator's effort limit."""
    thumb_joint = plant.GetJointByName("softhand_thumb_joint", softhand)
    joints = [synergy_joint, thumb_joint]
    if plant.num_positions(softhand) != 2 or [j.position_start() for j in joints] != sorted(j.position_start() for j in joints):
        raise RuntimeError("softhand: expected the synergy joint and then the thumb joint.")
    actuators = [ActuatorOf(plant, j) for j in joints]
    if [a.input_start() for a in actuators] != sorted(a.input_start() for a in actuators):
        raise RuntimeError("softhand: the actuators are not in the order of their joints.")
    r, g = gains.thumb_ratio, gains
    # Columns: q_d, v_d (driver), q_syn, q_thumb, v_syn, v_thumb (the hand's state).
    K = np.array([[g.synergy_kp, g.synergy_kd, -g.synergy_kp, 0.0, -g.synergy_kd, 0.0],
                  [0.0, 0.0, r * g.thumb_kp, -g.thumb_kp, r * g.thumb_kd, -g.thumb_kd]])
    effort = np.array([a.effort_limit() for a in actuators])
    AddLinearServo(builder, "softhand_servo", desired, plant.get_state_output_port(softhand), K, effort,
                    plant.get_actuation_input_port(softhand))
