"""The SoftHand's single synergy: one command closes all fingers together (the four fingers are
one link on the synergy joint, the thumb follows it through the explicit servo of AddMocaPlant),
and the servo is stable and keeps the hand off its stops, so the plant's step holds no constraint
for the hand."""

import math

import numpy as np
import pytest

from moca_drake.plant.servos import HandGains

GAINS = HandGains()
H = 1e-3  # the plant's step
# The links' inertias about their joints (models/moca/softhand.urdf): I_c + m d².
I_FINGERS = 3.177e-05 + 0.06 * 0.039**2
I_THUMB = 6.551e-06 + 0.02 * 0.03**2


def _hand_state(rig):
    thumb = rig.plant.GetJointByName("softhand_thumb_joint")
    return (rig.moca.synergy_joint.get_angle(rig.plant_context), thumb.get_angle(rig.plant_context),
            rig.moca.synergy_joint.get_angular_rate(rig.plant_context), thumb.get_angular_rate(rig.plant_context))


@pytest.mark.parametrize("closure", [0.0, 0.5, 1.0])
def test_synergy_closes_all_fingers_together(make_rig, closure):
    rig = make_rig("empty", closure=closure)
    rig.simulator.Initialize()
    rig.simulator.AdvanceTo(1.0)
    q_syn, q_thumb, _, _ = _hand_state(rig)
    driver = rig.moca.hand_driver
    target = driver.open_position + closure * (driver.closed_position - driver.open_position)
    # At rest the servo is off by the links' gravity torque over its stiffness (< 0.06 kg 9.81 m/s²
    # 0.039 m / 20 N m/rad = 1.2 mrad for the fingers, 0.02 9.81 0.03 / 4 = 1.5 mrad for the thumb).
    assert q_syn == pytest.approx(target, abs=0.06 * 9.81 * 0.039 / GAINS.synergy_kp + 1e-4)
    assert q_thumb == pytest.approx(GAINS.thumb_ratio * q_syn, abs=0.02 * 9.81 * 0.03 / GAINS.thumb_kp + 1e-4)


def test_servo_gains_are_inside_the_explicit_stability_bound():
    """The documented bound of HandGains: b = Kd h / I < 2 and a = Kp h² / I < 4 - 2b."""
    for kp, kd, inertia in ((GAINS.synergy_kp, GAINS.synergy_kd, I_FINGERS), (GAINS.thumb_kp, GAINS.thumb_kd, I_THUMB)):
        a, b = kp * H * H / inertia, kd * H / inertia
        assert b < 2.0 and a < 4.0 - 2.0 * b
        assert 0.5 < kd / (2.0 * math.sqrt(kp * inertia)) < 1.0  # well damped, as documented


def test_closing_step_settles_without_hitting_the_stops(make_rig):
    """From open, a full-closure command: the driver ramps the synergy at its speed, so the fingers
    close in (q_closed - q_open) / speed (plus the servo's lag, under 0.05 s), never pass the joint
    limits, and come to rest (the explicit loop does not ring); the open and closed hand leave the
    plant's step free of hand constraints (no joint within SAP's limit window)."""
    rig = make_rig("empty", closure=0.0)
    rig.simulator.Initialize()
    rig.simulator.AdvanceTo(0.3)
    syn = rig.moca.synergy_joint
    lower, upper = syn.position_lower_limit(), syn.position_upper_limit()
    rig.set_closure(1.0)
    t0 = rig.context.get_time()
    trace = []
    driver = rig.moca.hand_driver
    ramp = (driver.closed_position - driver.open_position) / driver.speed
    while rig.context.get_time() < t0 + ramp + 0.3 - 1e-9:
        rig.simulator.AdvanceTo(rig.context.get_time() + H)
        trace.append(_hand_state(rig))
    trace = np.array(trace)
    target = rig.moca.hand_driver.closed_position
    assert trace[:, 0].min() >= lower - 1e-6 and trace[:, 0].max() <= upper + 1e-6
    reached = np.flatnonzero(np.abs(trace[:, 0] - target) < 0.01)
    assert reached.size and ramp - 0.05 < reached[0] * H < ramp + 0.05
    # No snap of the fingers: the fastest they move is the servo's answer to the ramp's first step
    # (a target step of speed h and a rate step of speed in one plant step of h:
    # v1 = h speed (Kp h + Kd) / I), with 20% for gravity and the arm; the snap of a stepped target
    # at the effort limit reached 10 rad/s and more.
    v1 = H * driver.speed * (GAINS.synergy_kp * H + GAINS.synergy_kd) / I_FINGERS
    assert np.abs(trace[:, 2]).max() < 1.2 * max(v1, driver.speed)
    assert np.abs(trace[-100:, 2]).max() < 0.05 and np.abs(trace[-100:, 3]).max() < 0.05  # at rest
    for q, joint in ((trace[-1, 0], syn), (trace[-1, 1], rig.plant.GetJointByName("softhand_thumb_joint"))):
        assert joint.position_lower_limit() < q < joint.position_upper_limit()


def test_non_finite_closure_holds_the_hand(make_rig):
    rig = make_rig("empty", closure=0.6)
    rig.simulator.Initialize()
    rig.simulator.AdvanceTo(0.8)
    q_before = rig.moca.synergy_joint.get_angle(rig.plant_context)
    rig.set_closure(np.nan)
    rig.simulator.AdvanceTo(1.6)
    q_after = rig.moca.synergy_joint.get_angle(rig.plant_context)
    assert np.isfinite(q_after)
    assert q_after == pytest.approx(q_before, abs=0.02)
