"""Eq. (16) and the CoP estimator feeding it, stepped in a Simulator."""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource
from scipy.spatial.transform import Rotation

from moca_drake.human.body_model import NUM_SEGMENTS, SEGMENTS, MakeBodyModel, Subject
from moca_drake.human.cop_estimator import CopEstimator
from moca_drake.human.human_signal import pack_poses
from moca_drake.human.postures import StandingPose
from moca_drake.human.sesc import SescModel, sesc_from_body
from moca_drake.human.virtual_torques import VirtualTorques, critical_damping

H80 = 1.0 / 80.0


def test_constant_displacement_gives_k_s_times_it():
    vt = VirtualTorques()
    sim = Simulator(vt)
    ctx = sim.get_mutable_context()
    vt.get_cop_displacement_input_port().FixValue(ctx, [0.04, -0.02])
    sim.AdvanceTo(1.0)
    np.testing.assert_allclose(vt.get_virtual_torque_output_port().Eval(ctx), [12.0, -6.0, 0.0], atol=1e-6)
    assert vt.damping == pytest.approx(critical_damping(300.0, 10.0)) == pytest.approx(2 * np.sqrt(3000))


def test_ramp_adds_the_damping_term():
    """ΔCP(t) = a t: τ = K_S a t + K_D a once the derivative filter has settled."""
    vt = VirtualTorques(derivative_cutoff_hz=5.0)
    sim = Simulator(vt)
    ctx = sim.get_mutable_context()
    a = 0.05
    for k in range(1, 161):
        vt.get_cop_displacement_input_port().FixValue(ctx, [a * k * H80, 0.0])
        sim.AdvanceTo(k * H80 + 1e-6)
    t = 160 * H80
    tau = vt.get_virtual_torque_output_port().Eval(ctx)
    assert tau[0] == pytest.approx(300.0 * a * t + vt.damping * a, rel=0.01)


def test_nan_gives_zero():
    vt = VirtualTorques()
    sim = Simulator(vt)
    ctx = sim.get_mutable_context()
    vt.get_cop_displacement_input_port().FixValue(ctx, [np.nan, 0.0])
    sim.AdvanceTo(0.2)
    np.testing.assert_array_equal(vt.get_virtual_torque_output_port().Eval(ctx), 0.0)


def lean_pose(body, pitch, roll=0.0, yaw=0.0):
    """Standing with the whole body pivoting about the ankles (a lean) by pitch/roll (rad)."""
    rel = np.tile(np.eye(3), (NUM_SEGMENTS, 1, 1))
    lean = Rotation.from_euler("xy", [roll, pitch]).as_matrix()
    rel[0] = lean
    for side in ("Right", "Left"):  # keep the feet flat: undo the lean at the ankles
        rel[SEGMENTS.index(f"{side}Foot")] = lean.T
    p0, R = StandingPose(body, rel, yaw=yaw)
    from moca_drake.human.body_model import ForwardKinematics

    p = ForwardKinematics(body, p0, R)
    q = Rotation.from_matrix(R).as_quat(scalar_first=True)
    return pack_poses(p, q)


@pytest.mark.parametrize("yaw", [0.0, 1.2])
def test_leaning_forward_drives_forward_and_standing_still_does_nothing(yaw):
    body = MakeBodyModel(Subject(1.75, 72.0))
    sesc = SescModel(d=sesc_from_body(body), calibration_rms_m=0.0, num_postures=0)
    builder = DiagramBuilder()
    source = builder.AddSystem(ConstantVectorSource(lean_pose(body, 0.0, yaw=yaw)))
    cop = builder.AddSystem(CopEstimator(sesc, body))
    vt = builder.AddSystem(VirtualTorques())
    builder.Connect(source.get_output_port(), cop.get_segment_poses_input_port())
    builder.Connect(cop.GetOutputPort("cop_displacement"), vt.get_cop_displacement_input_port())
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    src_ctx = source.GetMyMutableContextFromRoot(ctx)
    sim.AdvanceTo(0.5)
    # Upright: the CoM is over the middle of the feet, inside the dead-zone.
    np.testing.assert_array_equal(vt.get_virtual_torque_output_port().Eval(vt.GetMyContextFromRoot(ctx)), 0.0)
    source.get_mutable_source_value(src_ctx).set_value(lean_pose(body, 0.25, yaw=yaw))
    # The step's derivative decays with the 2 Hz filter's envelope exp(-0.707 2π 2 t): 2.5 s take
    # the damping term below 1e-6 N.
    sim.AdvanceTo(3.0)
    tau = vt.get_virtual_torque_output_port().Eval(vt.GetMyContextFromRoot(ctx))
    d = cop.GetOutputPort("cop_displacement").Eval(cop.GetMyContextFromRoot(ctx))
    assert d[0] > 0.005 and abs(d[1]) < 1e-6  # forward in the stance frame, whatever the heading
    np.testing.assert_allclose(tau, [300.0 * d[0], 0.0, 0.0], atol=1e-6)
    # Leaning left: +y.
    source.get_mutable_source_value(src_ctx).set_value(lean_pose(body, 0.0, roll=-0.20, yaw=yaw))
    sim.AdvanceTo(5.5)
    tau = vt.get_virtual_torque_output_port().Eval(vt.GetMyContextFromRoot(ctx))
    assert tau[1] > 1.0 and abs(tau[0]) < 1e-6


def test_bad_frame_faults_and_stops():
    body = MakeBodyModel()
    sesc = SescModel(d=sesc_from_body(body), calibration_rms_m=0.0, num_postures=0)
    est = CopEstimator(sesc, body)
    sim = Simulator(est)
    ctx = sim.get_mutable_context()
    bad = lean_pose(body, 0.15)
    bad[3:7] = 0.0  # a zero quaternion
    est.get_segment_poses_input_port().FixValue(ctx, bad)
    sim.AdvanceTo(0.1)
    assert est.GetOutputPort("fault").Eval(ctx)[0] == 1.0
    np.testing.assert_array_equal(est.GetOutputPort("cop_displacement").Eval(ctx), 0.0)


def test_virtual_torque_is_saturated_at_its_stated_limit():
    """A CoP displacement no person produces (a tracking glitch, 1000 m): the virtual torque's
    planar norm is the stated limit, in the direction of the displacement; an ordinary lean (2.5 cm,
    7.5 N) is untouched."""
    from pydrake.systems.analysis import Simulator

    from moca_drake.human.virtual_torques import VirtualTorques

    for displacement, expected in (((600.0, -800.0), None), ((0.025, 0.0), (7.5, 0.0))):
        system = VirtualTorques()
        simulator = Simulator(system)
        context = simulator.get_mutable_context()
        system.get_cop_displacement_input_port().FixValue(context, displacement)
        simulator.AdvanceTo(1.0)
        tau = system.get_virtual_torque_output_port().Eval(context)
        if expected is None:
            assert np.hypot(tau[0], tau[1]) == pytest.approx(60.0, rel=1e-12)
            np.testing.assert_allclose(tau[:2] / 60.0, [0.6, -0.8], rtol=1e-9)
        else:
            np.testing.assert_allclose(tau[:2], expected, rtol=1e-6)


def test_estimator_equals_the_numpy_pipeline():
    """The CoP estimator's compiled frame equals SescModel.com, FootPoints and MakeDeadZone composed
    in numpy, for random postures (segments turned at random about the standing pose, the body
    moved and turned on the floor), each held still for the stance's settling time: ΔCP is the
    dead-zone's where both feet bear weight (neither foot's lowest point FOOT_LIFT_M above the
    other's), 0 on one foot."""
    from moca_drake.human.body_model import FootPoints
    from moca_drake.human.cop_estimator import FOOT_LIFT_M, STANCE_SETTLE_S
    from moca_drake.human.human_signal import unpack_poses
    from moca_drake.human.support_polygon import MakeDeadZone, closest_point_on_polygon

    body = MakeBodyModel()
    sesc = SescModel(d=sesc_from_body(body), calibration_rms_m=0.0, num_postures=0)
    est = CopEstimator(sesc, body)
    from moca_drake.human.body_model import ForwardKinematics

    rng = np.random.default_rng(8)
    both = 0
    for _ in range(20):
        ctx = est.CreateDefaultContext()
        rel = Rotation.from_rotvec(rng.normal(scale=0.15, size=(NUM_SEGMENTS, 3))).as_matrix()
        p_pelvis, R_seg = StandingPose(body, rel, yaw=rng.uniform(-3.0, 3.0), xy=rng.uniform(-2.0, 2.0, 2))
        p = ForwardKinematics(body, p_pelvis, R_seg)
        quat = Rotation.from_matrix(R_seg).as_quat(scalar_first=True)
        x = pack_poses(p, quat)
        est.get_segment_poses_input_port().FixValue(ctx, x)
        for _ in range(int(round(STANCE_SETTLE_S * 80.0))):  # the estimator's 80 Hz frames
            ctx.SetDiscreteState(est.EvalUniquePeriodicDiscreteUpdate(ctx))
        pp, R = unpack_poses(x)
        com = sesc.com(pp[0], R)
        feet = FootPoints(body, pp, R)
        zone = MakeDeadZone(feet, 0.5)
        clearance = np.array([feet[:2, 2].min(), feet[2:, 2].min()]) - feet[:, 2].min()
        on_both = bool(np.all(clearance <= FOOT_LIFT_M))
        both += on_both
        assert est.GetOutputPort("fault").Eval(ctx)[0] == 0.0
        np.testing.assert_array_equal(est.GetOutputPort("feet_in_contact").Eval(ctx), 1.0 * (clearance <= FOOT_LIFT_M))
        np.testing.assert_allclose(est.GetOutputPort("com_estimated").Eval(ctx), com, rtol=1e-12, atol=1e-12)
        cop = closest_point_on_polygon(zone.support, com[:2])[0] if on_both else com[:2]  # inside the feet
        np.testing.assert_allclose(est.GetOutputPort("cop_estimated").Eval(ctx), cop, rtol=1e-12, atol=1e-12)
        expected = zone.to_stance(zone.displacement(cop)) if on_both else np.zeros(2)
        np.testing.assert_allclose(est.GetOutputPort("cop_displacement").Eval(ctx), expected, rtol=1e-9, atol=1e-12)
    assert 0 < both < 20  # both cases drawn (17 of the 20 on both feet)


def test_the_derivative_filter_is_the_butterworth_design():
    """dΔCP/dt as the system filters it equals scipy's lfilter of the backward differences with
    butter(2, 2 Hz, fs = 80 Hz), for a noisy lean; the filter passes the lean (1 Hz: gain 0.97)
    and takes off the jitter (20 Hz: gain 0.01)."""
    from scipy.signal import butter, freqz, lfilter

    vt = VirtualTorques()
    sim = Simulator(vt)
    ctx = sim.get_mutable_context()
    rng = np.random.default_rng(2)
    n = 240
    x = 0.05 * np.sin(2 * np.pi * 0.5 * np.arange(n) * H80) + rng.normal(0.0, 0.002, n)
    got = []
    for k in range(n):
        vt.get_cop_displacement_input_port().FixValue(ctx, [x[k], 0.0])
        sim.AdvanceTo(k * H80 + 1e-6)
        got.append(ctx.get_discrete_state_vector().value()[2])
    rate = np.diff(np.concatenate([[x[0]], x])) / H80
    b, a = butter(2, 2.0, fs=80.0)
    np.testing.assert_allclose(got, lfilter(b, a, rate), rtol=1e-9, atol=1e-12)
    _, h = freqz(b, a, worN=[1.0, 20.0], fs=80.0)
    assert abs(h[0]) > 0.95 and abs(h[1]) < 0.015


def test_frame_times_give_the_rate_of_a_capture_slower_than_the_loop():
    """ΔCP ramping at 0.01 m/s in a 60 Hz capture read every 12.5 ms (one tick in four brings no
    new frame): with the frames' time stamps the rate is the ramp's on every tick, so τ_vir settles
    to K_S ΔCP + K_D v without ripple; without them the backward difference over the tick reads 0
    on the repeated ticks and 4/3 v on the others, and the filtered rate ripples."""
    speed, fs, h = 0.01, 60.0, 1.0 / 80.0

    def run(stamped: bool):
        vt = VirtualTorques()
        sim = Simulator(vt)
        ctx = sim.get_mutable_context()
        out = []
        for k in range(400):
            t = k * h
            frame = math.floor(t * fs + 1e-9) / fs  # the newest 60 Hz frame at this tick
            vt.get_cop_displacement_input_port().FixValue(ctx, [speed * frame, 0.0])
            if stamped:
                vt.get_frame_time_input_port().FixValue(ctx, [frame])
            sim.AdvanceTo(t + h)
            s = ctx.get_discrete_state(0).value()  # ΔCP as the update took it (0:2), τ (4:7)
            out.append((vt.get_virtual_torque_output_port().Eval(ctx)[0] - vt.stiffness * s[0]) / vt.damping)
        return np.array(out[200:])  # the filtered rate: τ's damping share over K_D

    stamped, plain = run(True), run(False)
    np.testing.assert_allclose(stamped, speed, rtol=1e-6)
    assert np.ptp(plain) > 0.01 * speed
