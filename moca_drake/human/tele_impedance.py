"""The tele-impedance interface of the Manipulation mode, Eq. (17)."""

from dataclasses import dataclass, field
import math

from numba import njit
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from moca_drake.human.arm_model import ArmModel, MakeArmGeometry, _arm_joint_angles, _endpoint_stiffness
from moca_drake.human.body_model import INDEX, NUM_SEGMENTS, BodyModel
from moca_drake.human.emg import EmgConfig, EmgProcessor
from moca_drake.human.human_signal import EMG_CHANNELS, POSE_SIZE, _unpack

_T8, _UPPER_ARM, _FOREARM, _HAND, _PELVIS = (INDEX[n] for n in ("T8", "RightUpperArm", "RightForeArm", "RightHand", "Pelvis"))
#: The pseudo-inverse's cut-off of Eq. (17)'s J_a⁺ (ArmModel.endpoint_stiffness's default).
_PINV_RCOND = 1e-6


@dataclass
class TeleImpedanceConfig:
    # Capture period (s): the interface runs at the motion-capture rate.
    period: float = 1.0 / 80.0
    emg: EmgConfig = field(default_factory=EmgConfig)
    # Robot translational stiffness K = clamp(K_min I + scale K̂_h) with eigenvalues in
    # [K_min, K_max] (N/m): the human estimate mapped 1:1 above the robot's floor stiffness, the
    # ceiling the robot's safe range (ImpedanceLimits' default maximum).
    scale: float = 1.0
    min_stiffness: float = 200.0
    max_stiffness: float = 3000.0
    # Rotational stiffness of the robot (N m/rad): Eq. (17) estimates the translational endpoint
    # stiffness only.
    rotational_stiffness: float = 30.0

    def Validate(self) -> None:
        """Raises ValueError naming the field for an impossible setting."""
        values = {"period": self.period, "scale": self.scale, "min_stiffness": self.min_stiffness,
                  "max_stiffness": self.max_stiffness, "rotational_stiffness": self.rotational_stiffness}
        for name, value in values.items():
            if not math.isfinite(value) or value < 0.0 or (name in ("period", "scale") and value == 0.0):
                raise ValueError(f"TeleImpedanceConfig.{name} must be finite and "
                                 f"{'positive' if name in ('period', 'scale') else 'at least 0'}, got {value}.")
        if self.max_stiffness < self.min_stiffness:
            raise ValueError(f"TeleImpedanceConfig.max_stiffness ({self.max_stiffness}) is below min_stiffness "
                             f"({self.min_stiffness}).")


def operator_heading(R_pelvis: np.ndarray) -> np.ndarray:
    """The operator frame Σ_O in the world: z up, x the Pelvis x axis projected on the floor."""
    x = R_pelvis[:, 0].copy()
    x[2] = 0.0
    n = np.linalg.norm(x)
    x = x / n if n > 1e-6 else np.array([1.0, 0.0, 0.0])
    return np.column_stack([x, [-x[1], x[0], 0.0], [0.0, 0.0, 1.0]])


def robot_stiffness(K_h: np.ndarray, config: TeleImpedanceConfig) -> np.ndarray:
    """The robot's 6x6 Cartesian stiffness from the human's 3x3 endpoint stiffness."""
    K = config.min_stiffness * np.eye(3) + config.scale * K_h
    e, V = np.linalg.eigh(0.5 * (K + K.T))
    K6 = np.zeros((6, 6))
    K6[:3, :3] = (V * np.clip(e, config.min_stiffness, config.max_stiffness)) @ V.T
    K6[3:, 3:] = config.rotational_stiffness * np.eye(3)
    return K6


@njit(cache=True)
def _to_robot(K_W, R_pelvis, k_min, scale, k_max, k_rot, K_h_out, K_out) -> bool:
    """The end of a frame in one compiled call: K̂_h from the world into Σ_O (operator_heading,
    K_O = R_WOᵀ K_W R_WO) and the robot's stiffness (robot_stiffness), written into K_h_out (9)
    and K_out (36, row-major); False (outputs untouched) if K_O is not finite."""
    x0, x1 = R_pelvis[0, 0], R_pelvis[1, 0]
    n = math.sqrt(x0 * x0 + x1 * x1)
    if n > 1e-6:
        x0, x1 = x0 / n, x1 / n
    else:
        x0, x1 = 1.0, 0.0
    R = np.array([[x0, -x1, 0.0], [x1, x0, 0.0], [0.0, 0.0, 1.0]])
    K_O = R.T @ K_W @ R
    if not math.isfinite(K_O.sum()):
        return False
    K = k_min * np.eye(3) + scale * K_O
    e, V = np.linalg.eigh(0.5 * (K + K.T))
    for i in range(3):
        e[i] = min(max(e[i], k_min), k_max)
    K_t = (V * e) @ V.T
    K_out[:] = 0.0
    for i in range(3):
        for j in range(3):
            K_h_out[3 * i + j] = K_O[i, j]
            K_out[6 * i + j] = K_t[i, j]
        K_out[6 * (3 + i) + 3 + i] = k_rot
    return True


@njit(cache=True)
def _stiffness_frame(poses, a_cc, rcond, lengths, axes, origin_seg, origin, insert_seg, insert, muscle_stiffness,
                     moves_origin, moves_insert, k_min, scale, k_max, k_rot, K_h_out, K_out) -> int:
    """A frame's pose part in one native call: the poses (unpack_poses), the arm's joint angles
    (ArmStateFromPoses), K̂_h in the world (ArmModel.endpoint_stiffness) and _to_robot. Returns 0,
    1 without a valid pose (outputs untouched), 2 for a K_O that is not finite (untouched)."""
    R = np.empty((NUM_SEGMENTS, 3, 3))
    a = poses.reshape(NUM_SEGMENTS, 7)
    if not _unpack(a, R):
        return 1
    R_T8 = R[_T8].copy()
    q = _arm_joint_angles(R_T8, R[_UPPER_ARM].copy(), R[_FOREARM].copy(), R[_HAND].copy())
    K_W = _endpoint_stiffness(q, a_cc, R_T8, a[_UPPER_ARM, :3].copy(), lengths, axes, origin_seg, origin,
                              insert_seg, insert, muscle_stiffness, moves_origin, moves_insert, rcond)
    if not _to_robot(K_W, R[_PELVIS].copy(), k_min, scale, k_max, k_rot, K_h_out, K_out):
        return 2
    return 0


class TeleImpedance(LeafSystem):
    """Eq. (17): K̂_h = J_a⁺ᵀ (J_muscᵀ a_cc K_syn J_musc) J_a⁺, and its mapping to the robot.

    Every capture frame: the right arm's joint angles from the segment orientations (arm_model.py),
    J_a and J_musc at that posture; the frame's raw EMG through the filters (emg.py; their state in
    the Context) to a_cc = min(a_BB, a_TB); K̂_h in the operator frame Σ_O (x the operator's heading,
    z up), which maps onto the robot's base frame as the motion does; the robot's translational
    stiffness clamp(K_min I + scale K̂_h) (eigenvalues in [K_min, K_max]) and a constant rotational
    stiffness (the last two steps in one compiled call, _to_robot, equal to operator_heading and
    robot_stiffness). Bad EMG: the robot stiffness falls to its minimum, ``fault`` is set and the co-contraction is
    forgotten (a frame with no EMG samples that follows holds the floor); a frame
    without a valid pose (the operator lost: a stalled stream, an ended recording) holds the
    stiffness as it was, so that the arm holds what it holds, and sets ``fault``.

    .. pydrake_system::

        name: TeleImpedance
        input_ports:
        - segment_poses
        - emg
        output_ports:
        - stiffness_desired
        - human_stiffness_estimated
        - co_contraction
        - fault

    ``emg`` holds the frame's raw samples, an (n, 2) array (biceps, triceps); ``stiffness_desired``
    is 6x6 row-major ([translation; rotation], in Σ_O ≅ the robot base frame),
    ``human_stiffness_estimated`` K̂_h 3x3 row-major in Σ_O.
    """

    def __init__(self, body: BodyModel, config: TeleImpedanceConfig | None = None, offset: float = 0.0):
        super().__init__()
        self._config = config = config or TeleImpedanceConfig()
        config.Validate()
        self._arm = ArmModel(MakeArmGeometry(body))
        self._emg = EmgProcessor(config.emg)
        if self._emg.num_channels != len(EMG_CHANNELS):
            raise ValueError(f"TeleImpedance needs {len(EMG_CHANNELS)} EMG channels ({', '.join(EMG_CHANNELS)}).")
        self._poses = self.DeclareVectorInputPort("segment_poses", POSE_SIZE)
        self._emg_port = self.DeclareAbstractInputPort("emg", AbstractValue.Make(np.zeros((0, 2))))
        n = self._emg.state_size
        self._slices = {"filters": slice(0, n), "a_cc": slice(n, n + 1), "K_h": slice(n + 1, n + 10),
                        "K": slice(n + 10, n + 46), "fault": slice(n + 46, n + 47)}
        initial = np.zeros(n + 47)
        # The robot's stiffness with no estimate (the floor): the initial value and that of a fault.
        self._K_floor = robot_stiffness(np.zeros((3, 3)), config).ravel()
        initial[self._slices["K"]] = self._K_floor
        self._state = self.DeclareDiscreteState(initial)
        self.DeclarePeriodicDiscreteUpdateEvent(config.period, float(offset), self._update)
        ticket = {self.discrete_state_ticket(self._state)}
        for name, key in (("stiffness_desired", "K"), ("human_stiffness_estimated", "K_h"),
                          ("co_contraction", "a_cc"), ("fault", "fault")):
            sl = self._slices[key]
            self.DeclareVectorOutputPort(
                name, sl.stop - sl.start, lambda c, o, sl=sl: o.SetFromVector(c.get_discrete_state(self._state).value()[sl]),
                ticket)

    @property
    def arm(self) -> ArmModel:
        return self._arm

    def get_segment_poses_input_port(self):
        return self._poses

    def get_emg_input_port(self):
        return self._emg_port

    def _update(self, context, discrete_state):
        s = discrete_state.get_mutable_value(self._state)
        sl = self._slices
        samples = self._emg_port.Eval(context)
        fault = 0.0
        if samples.size:
            if samples.ndim == 2 and samples.shape[1] == 2 and np.all(np.isfinite(samples)):
                activations, s[sl["filters"]] = self._emg.process(samples, s[sl["filters"]])
                s[sl["a_cc"]] = float(np.min(activations[-1]))
            else:
                fault = 1.0
        if fault:  # the EMG cannot be trusted: the floor, the most compliant
            s[sl["K"]] = self._K_floor
            s[sl["fault"]] = 1.0
            # No co-contraction is known any more: a frame without samples that follows (a live
            # EMG's frames beat against the loop's) holds the floor, not the level before the fault.
            s[sl["a_cc"]] = 0.0
            return
        c = self._config
        # The settings as floats: an int from a YAML file would compile another specialization.
        status = _stiffness_frame(self._poses.Eval(context), float(s[sl["a_cc"]][0]), _PINV_RCOND,
                                  *self._arm.kernel_arguments, float(c.min_stiffness), float(c.scale),
                                  float(c.max_stiffness), float(c.rotational_stiffness), s[sl["K_h"]], s[sl["K"]])
        if status == 1:  # no operator in this frame (a stall, the end of a recording): hold
            s[sl["fault"]] = 1.0
            return
        if status == 2:
            s[sl["K"]] = self._K_floor
            s[sl["fault"]] = 1.0
            return
        s[sl["fault"]] = 0.0
