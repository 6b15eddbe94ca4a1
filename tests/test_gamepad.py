"""The gamepad operator (moca_drake.devices.gamepad): its map in both modes, and the door opened with it.

The door test scripts a person with a gamepad who watches the robot and the door (the TCP, the
base, the door's angle), as one does on screen: the door turns on its hinge under the simulated
controller, pulled by the target the sticks move."""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from moca_drake.devices.gamepad import (AXIS_LEFT_X, AXIS_LEFT_Y, AXIS_RIGHT_X, AXIS_RIGHT_Y, BUTTON_DOWN,
                                        BUTTON_HAND, BUTTON_MODE, BUTTON_UP, TRIGGER_STIFFNESS, GamepadInput,
                                        GamepadManipulationConfig, GamepadTeleop)
from moca_drake.rotations import quaternion_to_rotation

H = 1.0 / 80.0


def _pad(axes=None, **pressed):
    """A GamepadInput with the named buttons' values (mode, hand, up, down, trigger)."""
    buttons = [0.0] * 17
    index = {"mode": BUTTON_MODE, "hand": BUTTON_HAND, "up": BUTTON_UP, "down": BUTTON_DOWN,
             "trigger": TRIGGER_STIFFNESS}
    for name, value in pressed.items():
        buttons[index[name]] = float(value)
    return GamepadInput(list(axes if axes is not None else [0.0] * 4), buttons)


def _teleop(script, ee=(0.6, 0.1, 0.9, 1.0, 0.0, 0.0, 0.0), base=(0.2, 0.3, math.pi / 2)):
    pad = GamepadTeleop(script, GamepadManipulationConfig())
    sim = Simulator(pad)
    ctx = sim.get_mutable_context()
    pad.get_ee_pose_measured_input_port().FixValue(ctx, np.array(ee))
    pad.get_base_pose_measured_input_port().FixValue(ctx, np.array(base))
    sim.Initialize()
    return pad, sim, ctx


def _out(pad, ctx, name):
    return pad.GetOutputPort(name).Eval(ctx)


def test_locomotion_sticks_drive_the_base_and_start_enters_manipulation_at_the_tcp():
    """In Locomotion the left stick forward gives the joystick baseline's full force; a Start
    press enters Manipulation with the target at the measured TCP and ψ0 the base's yaw."""
    script = lambda t: _pad([0.0, -1.0, 0.0, 0.0], mode=0.2 <= t < 0.3)  # noqa: E731
    pad, sim, ctx = _teleop(script)
    sim.AdvanceTo(0.1)
    np.testing.assert_allclose(_out(pad, ctx, "virtual_torque"), [12.0, 0.0, 0.0])
    assert _out(pad, ctx, "mode")[0] == 0.0
    sim.AdvanceTo(0.21)
    assert _out(pad, ctx, "mode")[0] == 1.0
    assert _out(pad, ctx, "base_yaw_at_entry")[0] == pytest.approx(math.pi / 2)
    np.testing.assert_allclose(_out(pad, ctx, "virtual_torque"), 0.0)  # the sticks now move the target


def test_manipulation_moves_the_target_in_the_base_frame_at_entry():
    """With the base turned 90° (its x along the world's y), the left stick forward for 1 s moves
    the target max_speed along world y; RB moves it up at max_speed until the leash holds it; the right stick right turns
    the hand clockwise about the vertical at max_angular_speed. The twist is the target's rate."""
    c = GamepadManipulationConfig()
    entry = 2 * H  # the press is read on the third frame (t = 2h)

    def script(t):
        if t < entry + H / 2:
            return _pad(mode=t >= entry)
        if t < entry + 1.0:
            return _pad([0.0, -1.0, 0.0, 0.0], mode=1)
        if t < entry + 2.5:
            return _pad(up=1)
        return _pad([0.0, 0.0, 1.0, 0.0])

    ee = np.array([0.6, 0.1, 0.9, 1.0, 0.0, 0.0, 0.0])
    pad, sim, ctx = _teleop(script, ee=ee)
    sim.AdvanceTo(entry + 1.0 - 1e-9)
    target = _out(pad, ctx, "ee_pose_desired")
    # Frames entry+h ... entry+1-h moved it: 80 - 1 frames.
    np.testing.assert_allclose(target[:3], ee[:3] + [0.0, c.max_speed * (1.0 - H), 0.0], atol=1e-12)
    np.testing.assert_allclose(_out(pad, ctx, "ee_twist_desired")[:3], [0.0, c.max_speed, 0.0], atol=1e-12)
    sim.AdvanceTo(entry + 2.5 - 1e-9)
    # Up for 1.5 s (0.225 m); the leash (0.2 m from the measured TCP, which here does not move) holds it back.
    lead = _out(pad, ctx, "ee_pose_desired")[:3] - ee[:3]
    assert np.linalg.norm(lead) == pytest.approx(c.max_lead, abs=1e-9)
    assert _out(pad, ctx, "gamepad_status")[2] > 0
    sim.AdvanceTo(entry + 3.0 - 1e-9)
    R = quaternion_to_rotation(_out(pad, ctx, "ee_pose_desired")[3:])
    angle = math.atan2(R[1, 0], R[0, 0])
    # Frames entry+2.5 ... entry+3-h: 40 frames of h.
    assert angle == pytest.approx(-c.max_angular_speed * 0.5, abs=1e-9)  # clockwise seen from above


@pytest.mark.parametrize("trigger", [0.0, 0.25, 1.0])
def test_the_trigger_sets_the_stiffness_between_floor_and_ceiling(trigger):
    c = GamepadManipulationConfig()
    pad, sim, ctx = _teleop(lambda t: _pad(trigger=trigger))
    sim.AdvanceTo(0.05)
    K = _out(pad, ctx, "stiffness_desired").reshape(6, 6)
    k = c.min_stiffness + trigger * (c.max_stiffness - c.min_stiffness)
    np.testing.assert_allclose(K, np.diag([k] * 3 + [c.rotational_stiffness] * 3))


def test_a_hand_press_toggles_the_hand_and_a_held_button_counts_once():
    script = lambda t: _pad(hand=(0.1 <= t < 0.5) or (0.7 <= t < 0.8))  # noqa: E731
    pad, sim, ctx = _teleop(script)
    sim.AdvanceTo(0.45)
    assert _out(pad, ctx, "hand_closure_commanded")[0] == 1.0
    sim.AdvanceTo(0.65)
    assert _out(pad, ctx, "hand_closure_commanded")[0] == 1.0
    sim.AdvanceTo(0.85)
    assert _out(pad, ctx, "hand_closure_commanded")[0] == 0.0


@pytest.mark.parametrize("lost", [None, GamepadInput([np.nan, -1.0, 0.0, 0.0], [0.0] * 17),
                                  GamepadInput([0.0, -1.0], [0.0] * 17), GamepadInput([0.0, -1.0, 0.0, 0.0], [1.0])])
def test_a_lost_gamepad_holds_the_target_and_gives_no_force(lost):
    """In Manipulation, a gamepad that disappears (None), reads NaN or reports too few axes or
    buttons reads as released: the target stays where it was, no twist, no force, mode held."""
    entry = 2 * H

    def script(t):
        if t < entry + H / 2:
            return _pad(mode=t >= entry)
        if t < 0.5:
            return _pad([0.0, -1.0, 0.0, 0.0])
        return lost

    pad, sim, ctx = _teleop(script)
    sim.AdvanceTo(0.5 - 1e-9)
    held = _out(pad, ctx, "ee_pose_desired").copy()
    sim.AdvanceTo(1.0)
    np.testing.assert_array_equal(_out(pad, ctx, "ee_pose_desired"), held)
    np.testing.assert_array_equal(_out(pad, ctx, "ee_twist_desired"), 0.0)
    np.testing.assert_array_equal(_out(pad, ctx, "virtual_torque"), 0.0)
    assert _out(pad, ctx, "mode")[0] == 1.0
    assert _out(pad, ctx, "gamepad_status")[0] == 0.0


def test_the_entry_waits_for_a_valid_measurement():
    """A Start press while the TCP measurement is not valid (NaN) does not enter Manipulation."""
    pad, sim, ctx = _teleop(lambda t: _pad(mode=1), ee=(np.nan,) * 7)
    sim.AdvanceTo(0.2)
    assert _out(pad, ctx, "mode")[0] == 0.0


def test_the_axes_map_as_the_button_map_says():
    """The indices the docs and the printed map name."""
    assert (AXIS_LEFT_X, AXIS_LEFT_Y, AXIS_RIGHT_X, AXIS_RIGHT_Y) == (0, 1, 2, 3)
    assert (BUTTON_HAND, BUTTON_DOWN, BUTTON_UP, TRIGGER_STIFFNESS, BUTTON_MODE) == (0, 4, 5, 7, 9)


class DoorDriver:
    """A person with a gamepad opening the closet door, watching the robot and the door: drive up to
    the closet (left stick), Start, bring the hand in front of the handle and onto it (sticks, the
    trigger at a tenth), close the hand (A), then pull along the door's arc, leading the handle by a
    few degrees at 8 cm/s (the trigger at half), and open the hand (A) at 75°. The stick is pushed
    in proportion to the distance the person sees (full speed beyond 5 cm), past its dead-zone."""

    def __init__(self, plant, plant_context, max_speed, dead_zone):
        hinge = plant.GetJointByName("closet_door_hinge")
        self.hinge = hinge.frame_on_parent().CalcPoseInWorld(plant_context).translation()
        self.handle = plant.GetFrameByName("closet_handle_grasp").CalcPoseInWorld(plant_context).translation()
        self.approach = self.handle + [-0.08, 0.0, 0.0]
        self.max_speed, self.dead_zone = max_speed, dead_zone
        self.run, self.stage, self.since, self.yaw = None, "drive", 0.0, 0.0
        self.stages = {}  # stage -> time it began

    def _stick(self, error_world, speed):
        """Stick values that move the target towards ``error_world`` at up to ``speed``, in the base
        frame at the switch."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        e = np.array([c * error_world[0] + s * error_world[1], -s * error_world[0] + c * error_world[1],
                      error_world[2]])
        v = e * (self.max_speed / 0.05)
        n = float(np.linalg.norm(v))
        if n > speed:
            v *= speed / n
        u = v / self.max_speed
        dz = self.dead_zone
        r = math.hypot(u[0], u[1])
        k = 0.0 if r < 1e-3 else (dz + (1.0 - dz) * min(1.0, r)) / r
        z = 0.0 if abs(u[2]) < 1e-3 else math.copysign(dz + (1.0 - dz) * min(1.0, abs(u[2])), u[2])
        axes = [0.0] * 4
        axes[AXIS_LEFT_X], axes[AXIS_LEFT_Y], axes[AXIS_RIGHT_Y] = -k * u[1], -k * u[0], -z
        return axes

    def _goto(self, stage, t):
        self.stage, self.since = stage, t
        self.stages.setdefault(stage, t)

    def __call__(self, t):
        pressed, axes = {}, [0.0] * 4
        if self.run is None:
            return _pad()
        run = self.run
        tcp_pose = run.teleop["robot_tick"]
        tcp = tcp_pose.GetOutputPort("ee_pose").Eval(tcp_pose.GetMyContextFromRoot(run.context))[:3]
        q, v = run.plant.GetPositions(run.plant_context), run.plant.GetVelocities(run.plant_context)
        door = run.plant.GetJointByName("closet_door_hinge").get_angle(run.plant_context)
        if self.stage == "drive":
            gap = 0.12 - q[0]
            axes[AXIS_LEFT_Y] = -min(1.0, gap / 0.1 + 0.1) if gap > 0.01 else 0.0
            if gap <= 0.01 and abs(v[0]) < 0.01:
                self._goto("switch", t)
        elif self.stage == "switch":
            pressed["mode"] = t - self.since < 0.1
            self.yaw = q[2]
            if t - self.since > 0.3:
                self._goto("approach", t)
        elif self.stage in ("approach", "reach"):
            error = (self.approach if self.stage == "approach" else self.handle) - tcp
            axes, pressed["trigger"] = self._stick(error, self.max_speed), 0.1
            if np.linalg.norm(error) < (0.01 if self.stage == "approach" else 0.005):
                self._goto("reach" if self.stage == "approach" else "grasp", t)
        elif self.stage == "grasp":
            pressed["hand"], pressed["trigger"] = t - self.since < 0.1, 0.1
            if t - self.since > 1.0:
                self._goto("pull", t)
        elif self.stage == "pull":
            lead = door + 0.1
            r = self.handle - self.hinge
            goal = self.hinge + [math.cos(lead) * r[0] - math.sin(lead) * r[1],
                                 math.sin(lead) * r[0] + math.cos(lead) * r[1], r[2]]
            axes, pressed["trigger"] = self._stick(goal - tcp, 0.08), 0.5
            if door >= math.radians(75.0):
                self._goto("release", t)
        elif self.stage == "release":
            pressed["hand"] = t - self.since < 0.1
        return _pad(axes, **pressed)


def test_the_door_opens_with_the_gamepad():
    """The door scenario done with the gamepad: the scripted person drives up, switches to
    Manipulation, takes the handle and pulls; the door turns on its hinge past 70° (the
    scenario's success criterion) under the whole-body controller the gamepad commands, the hand
    lets go, and the collision reflex never trips."""
    from moca_drake.app.scenarios import BuildScenario
    from moca_drake.app.scenario_config import LoadScenario, ScenarioPath
    from moca_drake.devices.operator_source import OperatorSource

    config = LoadScenario(ScenarioPath("door_opening"))
    holder = {}
    source = OperatorSource(kind="gamepad", gamepad=lambda t: holder["driver"](t) if "driver" in holder else None)
    run = BuildScenario(config, operator=source, duration=40.0)
    pad_config = run.teleop["gamepad"]._config
    driver = DoorDriver(run.plant, run.plant_context, pad_config.max_speed, 0.1)
    driver.run = run
    holder["driver"] = driver
    hinge = run.plant.GetJointByName("closet_door_hinge")
    t = 0.0
    while t < 40.0 and not (driver.stage == "release" and t > driver.since + 1.5):
        t += 0.5
        run.Advance(t)
    angle = math.degrees(hinge.get_angle(run.plant_context))
    assert set(driver.stages) == {"switch", "approach", "reach", "grasp", "pull", "release"}, driver.stages
    assert angle >= config.success["min"]["door_angle_deg"], (angle, driver.stages)
    mode = run.teleop["gamepad"].GetOutputPort("mode").Eval(run.teleop["gamepad"].GetMyContextFromRoot(run.context))
    assert mode[0] == 1.0
    hand = run.teleop["gamepad"].GetOutputPort("hand_closure_commanded").Eval(
        run.teleop["gamepad"].GetMyContextFromRoot(run.context))
    assert hand[0] == 0.0  # released
    reflex = run.teleop["robot_tick"]
    assert reflex.GetOutputPort("status").Eval(reflex.GetMyContextFromRoot(run.context))[0] == 0.0


def test_a_stick_held_across_a_mode_switch_acts_only_once_let_go():
    """The left stick held forward while Start is pressed: in Manipulation the target does not
    move until the stick has been released and pushed again; back in Locomotion the stick still
    held gives no force until released."""
    entry = 2 * H

    def script(t):
        if t < 0.5:
            return _pad([0.0, -1.0, 0.0, 0.0], mode=entry <= t < entry + H / 2)
        if t < 0.6:
            return _pad()  # let go
        if t < 1.0:
            return _pad([0.0, -1.0, 0.0, 0.0], mode=0.9 <= t < 0.9 + H / 2)  # pushed again; Start at 0.9 s
        return _pad([0.0, -1.0, 0.0, 0.0])

    ee = np.array([0.6, 0.1, 0.9, 1.0, 0.0, 0.0, 0.0])
    pad, sim, ctx = _teleop(script, ee=ee)
    sim.AdvanceTo(0.5 - 1e-9)
    assert _out(pad, ctx, "mode")[0] == 1.0
    np.testing.assert_array_equal(_out(pad, ctx, "ee_pose_desired"), ee)  # held, not driven
    sim.AdvanceTo(0.9 - 1e-9)
    assert _out(pad, ctx, "ee_pose_desired")[1] > ee[1] + 0.03  # pushed again: it moves (base yaw 90°)
    sim.AdvanceTo(1.2)
    assert _out(pad, ctx, "mode")[0] == 0.0
    np.testing.assert_array_equal(_out(pad, ctx, "virtual_torque"), 0.0)


def test_a_gamepad_reconnected_with_start_held_does_not_switch():
    script = lambda t: _pad(mode=1) if 0.2 <= t < 0.3 or t >= 0.5 else None  # noqa: E731
    pad, sim, ctx = _teleop(script)
    sim.AdvanceTo(0.25)
    assert _out(pad, ctx, "mode")[0] == 0.0  # connected with Start held
    sim.AdvanceTo(0.8)
    assert _out(pad, ctx, "mode")[0] == 0.0  # lost and back, still held


def test_a_gamepad_run_builds_with_its_meshcat_page():
    """`moca-drake run ... --operator gamepad` draws in Meshcat: the overlay is built beside the
    gamepad (no CoP estimator in the loop), and the loop steps."""
    from moca_drake.analysis.visualization import MakeMeshcat
    from moca_drake.app.scenarios import BuildScenario
    from moca_drake.devices.operator_source import OperatorSource

    meshcat = MakeMeshcat(quiet=True)
    run = BuildScenario("door_opening", operator=OperatorSource(kind="gamepad"), meshcat=meshcat, duration=1.0)
    assert "overlay" in run.teleop.systems and "gamepad" in run.teleop.systems
    assert "cop_estimator" not in run.teleop.systems
    run.Advance(0.2)
    status = run.teleop["gamepad"].GetOutputPort("gamepad_status").Eval(run.teleop["gamepad"].GetMyContextFromRoot(
        run.context))
    assert status[0] == 0.0  # no browser, no gamepad: released
