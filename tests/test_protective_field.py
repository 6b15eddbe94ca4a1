"""The base's protective field (moca_drake.plant.protective_field): the platform commanded at a wall
stops at the field's stop distance and never touches it, slides along it as commanded, and without
the field drives into it; the velocity interface's constraint holds for any twist and field."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from conftest import Rig
from hypothesis_profiles import Examples
from moca_drake.plant.base_velocity_interface import _hold_field
from moca_drake.plant.moca_plant import MocaPlantConfig
from moca_drake.plant.protective_field import ProtectiveFieldConfig


def _platform_to(rig, instance: str):
    """The smallest signed distance between the platform's and ``instance``'s collision geometries
    (SceneGraph, not the field's code), and the platform's contact force on it (N)."""
    plant = rig.plant
    context = plant.GetMyContextFromRoot(rig.context)
    query = plant.get_geometry_query_input_port().Eval(context)
    platform = {g for i in plant.GetBodyIndices(rig.moca.summit_xl)
                for g in plant.GetCollisionGeometriesForBody(plant.get_body(i))}
    other = {g for i in plant.GetBodyIndices(plant.GetModelInstanceByName(instance))
             for g in plant.GetCollisionGeometriesForBody(plant.get_body(i))}
    d = min(query.ComputeSignedDistancePairClosestPoints(a, b).distance for a in platform for b in other)
    results = plant.get_contact_results_output_port().Eval(context)
    bodies = set(plant.GetBodyIndices(plant.GetModelInstanceByName(instance)))
    f = sum(np.linalg.norm(results.point_pair_contact_info(i).contact_force())
            for i in range(results.num_point_pair_contacts())
            if {results.point_pair_contact_info(i).bodyA_index(), results.point_pair_contact_info(i).bodyB_index()} & bodies)
    return d, float(f)


def _add_monitor(builder, rig):
    """The scenarios' PlatformContactMonitor (the platform against the wall), on the Rig."""
    from moca_drake.analysis.monitors import PlatformContactMonitor

    plant, moca = rig.plant, rig.moca
    platform = [plant.get_body(i) for i in plant.GetBodyIndices(moca.summit_xl)]
    wall = [plant.get_body(i) for i in plant.GetBodyIndices(plant.GetModelInstanceByName("wall"))]
    rig.monitor = builder.AddSystem(PlatformContactMonitor(plant, moca.scene_graph, platform, wall))
    builder.Connect(moca.scene_graph.get_query_output_port(), rig.monitor.get_query_object_input_port())
    builder.Connect(plant.get_body_poses_output_port(), rig.monitor.get_body_poses_input_port())
    builder.Connect(plant.get_contact_results_output_port(), rig.monitor.get_contact_results_input_port())


def _drive_at_the_wall(twist, enabled=True, duration=3.0):
    """MOCA in the drilling scene (the wall's face 0.25 m to the platform's left) under a constant
    twist; per 20 ms: time, platform-wall clearance, contact force, base (x, y), and the
    PlatformContactMonitor's |f|."""
    config = MocaPlantConfig()
    config.protective_field.enabled = enabled
    rig = Rig("wall_drilling", twist=twist, config=config, extra=_add_monitor)
    rig.simulator.Initialize()
    rows = []
    for t in np.arange(0.02, duration + 1e-9, 0.02):
        rig.simulator.AdvanceTo(t)
        d, f = _platform_to(rig, "wall")
        q = rig.plant.GetPositions(rig.plant.GetMyContextFromRoot(rig.context), rig.moca.summit_xl)
        monitor = rig.monitor.GetOutputPort("platform_contact").Eval(rig.monitor.GetMyContextFromRoot(rig.context))
        rows.append((t, d, f, q[0], q[1], monitor[3]))
    return np.array(rows)


FIELD = ProtectiveFieldConfig()
#: How far the base may lag behind its reference (the velocity interface's max_following_error):
#: the bound of the base's overshoot past the reference's stop.
FOLLOWING = MocaPlantConfig().base_interface.max_following_error[0]


def test_commanded_at_a_wall_the_platform_stops_at_the_field_and_never_touches_it():
    """0.3 m/s straight at the wall for 3 s: clearance never below stop_distance less the base's
    following error, no contact force ever, and at rest at the stop distance (the approach's time
    constant, (slow − stop) / approach_speed = 0.4 s, leaves well under a millimetre after 3 s)."""
    rows = _drive_at_the_wall((0.0, 0.3, 0.0))
    d, f = rows[:, 1], rows[:, 2]
    assert d[0] > FIELD.slow_distance  # the field had something to do
    assert d.min() >= FIELD.stop_distance - FOLLOWING and f.max() == 0.0 and rows[:, 5].max() == 0.0
    assert abs(d[-1] - FIELD.stop_distance) <= 1e-3
    y = rows[:, 4]
    assert abs(y[-1] - y[-10]) <= 1e-3  # at rest over the last 0.2 s


def test_along_a_wall_the_platform_slides_as_commanded():
    """(−0.15, 0.3) m/s: the component at the wall is held by the field, the one along it is not:
    the base moves along x at the commanded speed (within the 0.1 s the interface's acceleration
    limit takes to reach it) while its clearance settles at the stop distance."""
    rows = _drive_at_the_wall((-0.15, 0.3, 0.0), duration=2.5)
    t, d, f, x = rows[:, 0], rows[:, 1], rows[:, 2], rows[:, 3]
    assert d.min() >= FIELD.stop_distance - FOLLOWING and f.max() == 0.0
    late = t >= 1.0
    speed = np.polyfit(t[late], x[late], 1)[0]
    assert speed == pytest.approx(-0.15, abs=0.005)


def test_without_the_field_the_platform_drives_into_the_wall():
    """The same command, the field disabled: the platform meets the wall and pushes on it (the
    measurement of the tests above sees a contact when there is one)."""
    rows = _drive_at_the_wall((0.0, 0.3, 0.0), enabled=False, duration=1.5)
    assert rows[:, 1].min() < 0.0 and rows[:, 2].max() > 100.0
    # The scenarios' monitor reads the same force: the magnitude of the sum over the contact points
    # (one face on one face: the points' forces are parallel, so it is their magnitudes' sum).
    np.testing.assert_allclose(rows[:, 5], rows[:, 2], rtol=1e-6, atol=1e-9)


constraint = st.tuples(st.floats(0.0, 2 * math.pi), st.floats(-0.6, 0.6), st.floats(-0.6, 0.6), st.floats(0.0, 0.3))


@given(twist=st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-1.5, 1.5)),
       rows=st.lists(constraint, min_size=0, max_size=4))
@settings(max_examples=Examples(150), deadline=None)
def test_the_interface_holds_every_constraint_and_leaves_what_none_limits(twist, rows):
    """Any twist and up to four constraints (direction, closest point, limit): every constrained
    point's approach speed within its limit; a twist that meets them all is unchanged."""
    field = np.array([(math.cos(a), math.sin(a), rx, ry, limit) for a, rx, ry, limit in rows]).reshape(-1, 5)

    def approach(tx, ty, wz):
        return [(tx - wz * ry) * nx + (ty + wz * rx) * ny - limit for nx, ny, rx, ry, limit in field]

    out = _hold_field(field, *twist)
    assert all(e <= 1e-9 for e in approach(*out))
    if all(e <= 0.0 for e in approach(*twist)):
        assert out == twist
    if out[2] == twist[2] and len(field):  # the nearest translation: no point of a 1 cm/s grid that meets them is nearer
        assert math.dist(out[:2], twist[:2]) <= _nearest_on_grid(field, twist, 0.01) + 0.01


def _nearest_on_grid(field, twist, step=0.005):
    """The distance from the command's translation to the nearest point of a grid over ±1.5 m/s
    that meets every constraint at the command's yaw rate."""
    g = np.arange(-1.5, 1.5 + step / 2, step)
    x, y = np.meshgrid(g, g)
    ok = np.ones_like(x, dtype=bool)
    wz = twist[2]
    for nx, ny, rx, ry, limit in field:
        ok &= (x - wz * ry) * nx + (y + wz * rx) * ny <= limit
    return float(np.min(np.hypot(x[ok] - twist[0], y[ok] - twist[1]))) if ok.any() else math.inf


def test_backing_out_of_a_funnel_the_interface_finds_the_slow_way_out():
    """The platform nosed between the closet's side and its open door (the mission, at the drill):
    obstacles at its front-left and rear-right corners with nearly opposite normals, the command
    straight back. The way out the constraints leave (about 5 cm/s back) is taken, not a stop."""
    field = np.array([[-0.271, -0.963, -0.396, -0.291, 0.004],
                      [1.0, 0.0, 0.363, 0.142, 0.008],
                      [0.022, 1.0, 0.396, 0.291, 0.009]])
    out = _hold_field(field, -0.544, 0.09, 0.0)
    assert out[0] < -0.04 and math.dist(out[:2], (-0.544, 0.09)) <= _nearest_on_grid(field, (-0.544, 0.09, 0.0)) + 0.005


def test_an_impossible_field_in_a_scenario_is_refused_in_one_line(tmp_path, capsys):
    """plant.protective_field settings are checked when the scenario loads (ProtectiveFieldConfig.
    Validate): a stop distance beyond the slow-down distance is one line naming both, exit 2."""
    from moca_drake.app.cli import main

    path = tmp_path / "bad.yaml"
    path.write_text("scene: wall_drilling\ncontroller: coupled\nduration: 1.0\n"
                    "settings:\n  plant.protective_field.stop_distance: 0.5\ntasks: []\n")
    assert main(["run", str(path), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "slow_distance" in err[0] and "stop_distance" in err[0] and "Traceback" not in err[0]
