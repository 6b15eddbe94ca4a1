"""The SoftHand's single synergy: one command closes all fingers together (the four fingers are
one link on the synergy joint, the thumb is coupled to it)."""

import numpy as np
import pytest

THUMB_MULTIPLIER = 0.8  # models/moca/softhand.urdf, <mimic>


@pytest.mark.parametrize("closure", [0.0, 0.5, 1.0])
def test_synergy_closes_all_fingers_together(make_rig, closure):
    rig = make_rig("empty", closure=closure)
    rig.simulator.Initialize()
    rig.simulator.AdvanceTo(1.0)
    q_syn = rig.moca.synergy_joint.get_angle(rig.plant_context)
    q_max = rig.moca.synergy_joint.position_upper_limit()
    # The driver's target: q_open + σ (q_closed - q_open) with q_open = -0.05 rad (the preload on
    # the open stop); the joint limits [0, q_max] bound it.
    target = np.clip(-0.05 + closure * (q_max + 0.05), 0.0, q_max)
    assert q_syn == pytest.approx(target, abs=0.01)
    thumb = rig.plant.GetJointByName("softhand_thumb_joint").get_angle(rig.plant_context)
    assert thumb == pytest.approx(THUMB_MULTIPLIER * q_syn, abs=2e-3)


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
