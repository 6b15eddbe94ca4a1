"""What the operator does, drawn in Meshcat beside the robot, live and in the HTML recording.

``TeleoperationOverlay`` is a LeafSystem that publishes, at the recording's frame rate, what the
human side of Fig. 2 measures and sets, each part of it switched on or off by ``OverlayConfig``:

- **operator**: the operator's 23-segment body (MVN's skeleton) as sticks from each segment's
  origin to its child's (or to its own end), the head a sphere; drawn behind the robot (at
  ``operator_offset`` in the base's frame, facing the robot's forward), so that a lean forward
  is seen with the base it drives. Cyan.
- **support**: on the floor under the operator, the support polygon (the hull of the heels and
  toe tips, green), its dead-zone (the polygon scaled to ``dead_zone_fraction`` of its area, pale
  green) and the CoP the estimator outputs (a yellow ball on the floor): where ΔCP comes from (Section III-A).
  The polygon is the one of the first frame (the operator stands in place); live it is redrawn
  when a foot point moves by more than 2 cm (a recording keeps the first: Meshcat records poses
  and properties, not new geometry).
- **virtual_torque**: the planar force the admittance receives (τ_vir of Eq. 16 in Locomotion,
  the whole-body controller's base torque in Manipulation), world frame, as a yellow-green
  arrow over the base's centre (at ``arrow_height``, above the robot), ``arrow_scale`` m per N
  (8 N of steady leaning 0.24 m; 60 N, the saturation, 1.8 m).
- **stiffness**: the translational stiffness the robot is given (K in the world, Eq. 17 via the
  tele-impedance), as the endpoint stiffness ellipsoid at the TCP: axes along the eigenvectors of
  K's translational 3 x 3 block, semi-axes proportional to its eigenvalues (``ellipsoid_scale`` m
  per N/m: 3000 N/m, the clamp, 0.24 m), magenta, half transparent.
- **mode**: a disc on the floor under the operator, blue-violet in Locomotion, red in Manipulation.

The overlay's objects live under ``/drake/overlay`` (beside the MeshcatVisualizer's
``/drake/moca``); ``moca_drake.analysis.visualization.FollowBase`` and ``RobotCameraView`` move both.
"""

from dataclasses import dataclass, fields
import math

import numpy as np
from pydrake.geometry import Cylinder, Meshcat, MeshcatCone, Rgba, Sphere
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem

from moca_drake.errors import InputError
from moca_drake.human.body_model import INDEX, NUM_SEGMENTS, PARENT_INDEX, SEGMENTS, BodyModel, FootPoints
from moca_drake.human.human_signal import POSE_SIZE, unpack_poses
from moca_drake.human.support_polygon import DeadZoneMeasure, MakeDeadZone

#: The overlay's root in Meshcat's scene tree.
OVERLAY_PATH = "/drake/overlay"

#: The colours, one hue each (tests/test_html_playback.py finds every part by its hue).
COLORS = {
    "operator": Rgba(0.0, 0.80, 0.90, 1.0),
    "support": Rgba(0.10, 0.75, 0.10, 1.0),
    "dead_zone": Rgba(0.35, 0.95, 0.35, 1.0),
    "cop": Rgba(1.0, 0.85, 0.0, 1.0),
    "virtual_torque": Rgba(0.55, 1.0, 0.0, 1.0),
    "stiffness": Rgba(0.90, 0.10, 0.90, 0.5),
    "locomotion": Rgba(0.40, 0.20, 1.0, 0.45),
    "manipulation": Rgba(0.95, 0.12, 0.10, 0.45),
}

PARTS = ("operator", "support", "virtual_torque", "stiffness", "mode")


@dataclass
class OverlayConfig:
    """Which parts TeleoperationOverlay draws (module docstring), and how."""

    operator: bool = True
    support: bool = True
    virtual_torque: bool = True
    stiffness: bool = True
    mode: bool = True
    # Publish period (s): the recording's frame rate (moca_drake.analysis.visualization.StartRecording).
    period: float = 1.0 / 32.0
    # Where the operator is drawn, in the base's frame (x forward, y left; m): behind the base, left of the
    # follow view's line of sight and clear of the walls beside the robot in the drilling scenes.
    operator_offset: tuple = (-1.3, 0.0)
    arrow_scale: float = 0.03  # m per N
    ellipsoid_scale: float = 8e-5  # m per N/m
    # Height of the arrow above the floor (m): over the robot (its camera pole ends at 1.2 m).
    arrow_height: float = 1.35

    def enabled(self) -> bool:
        return any(getattr(self, p) for p in PARTS)

    @staticmethod
    def Parse(text: str) -> "OverlayConfig":
        """``all``, ``none`` or a comma-separated list of parts (``operator,support,virtual_torque,
        stiffness,mode``); InputError names an unknown part."""
        text = text.strip()
        if text == "all":
            return OverlayConfig()
        chosen = [] if text == "none" else [p.strip() for p in text.split(",") if p.strip()]
        unknown = [p for p in chosen if p not in PARTS]
        if unknown:
            raise InputError(f"--overlay {text}: unknown part(s) {', '.join(unknown)}; the parts are "
                             f"{', '.join(PARTS)} (or all, none).")
        return OverlayConfig(**{p: p in chosen for p in PARTS})


def Legend(config: OverlayConfig) -> list:
    """What the playback's legend names: (label, colour) of each part ``config`` draws."""
    entries = {"operator": [("the operator (motion capture)", "operator")],
               "support": [("support polygon", "support"), ("its dead-zone", "dead_zone"), ("CoP", "cop")],
               "virtual_torque": [("virtual torque τ_vir (base)", "virtual_torque")],
               "stiffness": [("stiffness ellipsoid K (TCP)", "stiffness")],
               "mode": [("Locomotion", "locomotion"), ("Manipulation", "manipulation")]}
    return [(label, COLORS[color]) for part in PARTS if getattr(config, part) for label, color in entries[part]]


def StiffnessEllipsoid(K: np.ndarray, scale: float) -> tuple[RotationMatrix, np.ndarray] | None:
    """The endpoint stiffness ellipsoid of the translational stiffness ``K`` (3 x 3, symmetric):
    (rotation whose columns are K's eigenvectors, semi-axes = ``scale`` times its eigenvalues), so
    that R diag(semi-axes) Rᵀ = scale K. None if K is not finite. Eigenvalues below zero (not
    positive semi-definite, which the controllers' clamp excludes) are drawn as zero."""
    K = np.asarray(K, float)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)):
        return None
    w, V = np.linalg.eigh(0.5 * (K + K.T))
    if np.linalg.det(V) < 0.0:
        V[:, 0] = -V[:, 0]
    return RotationMatrix(V), scale * np.maximum(w, 0.0)


def ArrowPose(base_xy: np.ndarray, force_xy: np.ndarray, height: float, scale: float) -> tuple[RigidTransform, float] | None:
    """The arrow of a planar force ``force_xy`` (world, N) at the base's centre ``base_xy``: its
    pose (z along the force, at ``height``) and length ``scale`` |f|; None for a zero or
    non-finite force."""
    f = np.asarray(force_xy, float)
    norm = float(np.hypot(f[0], f[1]))
    if not math.isfinite(norm) or norm < 1e-9:
        return None
    z = np.array([f[0], f[1], 0.0]) / norm
    x = np.array([0.0, 0.0, 1.0])
    y = np.cross(z, x)
    R = RotationMatrix(np.column_stack([x, y, z]))
    return RigidTransform(R, [base_xy[0], base_xy[1], height]), scale * norm


def _bones(p0: np.ndarray, p1: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poses of cylinders (z their axis) from each p0 to each p1 ((n, 3) each), in one numpy pass:
    rotations (n, 3, 3) with z along p1 - p0, their midpoints (n, 3), and which are long enough
    (above 1 mm) to have a direction."""
    d = p1 - p0
    n = np.linalg.norm(d, axis=1)
    ok = n > 1e-6
    z = d / np.where(ok, n, 1.0)[:, None]
    # x: square to z, from the world x (or y when z is near x).
    a = np.zeros_like(z)
    near_x = np.abs(z[:, 0]) >= 0.9
    a[~near_x, 0] = 1.0
    a[near_x, 1] = 1.0
    x = a - z * np.einsum("ij,ij->i", a, z)[:, None]
    x /= np.linalg.norm(x, axis=1)[:, None]
    y = np.stack([z[:, 1] * x[:, 2] - z[:, 2] * x[:, 1], z[:, 2] * x[:, 0] - z[:, 0] * x[:, 2],
                  z[:, 0] * x[:, 1] - z[:, 1] * x[:, 0]], axis=1)
    R = np.stack([x, y, z], axis=2)
    return R, 0.5 * (p0 + p1), ok


def _bone(p0: np.ndarray, p1: np.ndarray) -> RigidTransform | None:
    """The pose of a cylinder (z its axis) from p0 to p1: at the midpoint, z along p1 - p0."""
    R, c, ok = _bones(np.asarray(p0, float)[None], np.asarray(p1, float)[None])
    return RigidTransform(RotationMatrix(R[0]), c[0]) if ok[0] else None


class TeleoperationOverlay(LeafSystem):
    """Draws the operator, the support polygon with its dead-zone and the CoP, the virtual torque,
    the stiffness ellipsoid and the mode in Meshcat (module docstring). Every input is optional
    except those of the parts drawn; a part whose input is not finite is hidden for that frame.

    .. pydrake_system::

        name: TeleoperationOverlay
        input_ports:
        - segment_poses
        - cop_estimated
        - virtual_torque
        - base_pose
        - ee_pose
        - stiffness
        - mode
    """

    def __init__(self, meshcat: Meshcat, body: BodyModel, config: OverlayConfig | None = None,
                 dead_zone_fraction: float = 0.5, dead_zone_measure: DeadZoneMeasure = DeadZoneMeasure.kArea):
        super().__init__()
        self._meshcat = meshcat
        self._body = body
        self._config = config or OverlayConfig()
        self._fraction, self._measure = dead_zone_fraction, dead_zone_measure
        self._poses = self.DeclareVectorInputPort("segment_poses", POSE_SIZE)
        self._cop = self.DeclareVectorInputPort("cop_estimated", 2)
        self._force = self.DeclareVectorInputPort("virtual_torque", 3)  # (fx, fy, τz), world
        self._base = self.DeclareVectorInputPort("base_pose", 3)  # (x, y, ψ), world
        self._ee = self.DeclareVectorInputPort("ee_pose", 7)  # TCP (x, y, z, qw, qx, qy, qz), world
        self._stiffness = self.DeclareVectorInputPort("stiffness", 36)  # 6 x 6 row-major, world
        self._mode = self.DeclareVectorInputPort("mode", 1)
        self.DeclarePeriodicPublishEvent(self._config.period, 0.0, self._publish)
        self.DeclareInitializationPublishEvent(self._publish)
        # The operator's reference, fixed at the first good frame: the capture frame's point under
        # the pelvis and the stance's heading, mapped onto operator_offset in the base frame.
        self._reference = None
        self._created = False
        self._polygon_points = None
        self._mode_shown = None
        self._visible = {}

    @property
    def config(self) -> OverlayConfig:
        return self._config

    # --- drawing -------------------------------------------------------------------------------
    def _create(self, positions, R):
        m, c = self._meshcat, self._config
        root = OVERLAY_PATH
        m.Delete(root)
        if c.operator:
            self._ends = {}
            for i in range(NUM_SEGMENTS):
                j = PARENT_INDEX[i]
                # A stick from the parent's origin to this segment's (the skeleton's bones), and
                # one to the end of each segment that has no child on its axis (hands, head, toes).
                if j >= 0:
                    length = float(np.linalg.norm(positions[i] - positions[j]))
                    if length > 1e-3:
                        m.SetObject(f"{root}/operator/bone_{SEGMENTS[i]}", Cylinder(0.018, length), COLORS["operator"])
                if SEGMENTS[i] in ("RightHand", "LeftHand", "RightToe", "LeftToe"):
                    end = self._body.distal_offset(i)
                    self._ends[i] = end
                    m.SetObject(f"{root}/operator/end_{SEGMENTS[i]}", Cylinder(0.018, float(np.linalg.norm(end))),
                                COLORS["operator"])
            m.SetObject(f"{root}/operator/head", Sphere(0.1), COLORS["operator"])
            self._bone_paths = ([f"{root}/operator/bone_{SEGMENTS[i]}" for i in range(1, NUM_SEGMENTS)]
                                + [f"{root}/operator/end_{SEGMENTS[i]}" for i in self._ends])
        if c.support:
            m.SetObject(f"{root}/operator/cop", Sphere(0.05), COLORS["cop"])
        if c.mode:
            for mode in ("locomotion", "manipulation"):
                m.SetObject(f"{root}/operator/mode_{mode}", Cylinder(0.4, 0.004), COLORS[mode])
        if c.virtual_torque:
            m.SetObject(f"{root}/virtual_torque/shaft/body", Cylinder(0.02, 1.0), COLORS["virtual_torque"])
            m.SetObject(f"{root}/virtual_torque/head", MeshcatCone(0.12, 0.06, 0.06), COLORS["virtual_torque"])
        if c.stiffness:
            m.SetObject(f"{root}/stiffness/ellipsoid", Sphere(1.0), COLORS["stiffness"])
        self._created = True

    def _draw_polygon(self, foot_points):
        """The support polygon and its dead-zone as thin rods on the floor (WebGL draws lines one
        pixel wide), in the capture frame under the operator."""
        zone = MakeDeadZone(foot_points, self._fraction, self._measure)
        for name, poly, radius in (("support", zone.support, 0.012), ("dead_zone", zone.zone, 0.008)):
            path = f"{OVERLAY_PATH}/operator/{name}"
            self._meshcat.Delete(path)
            for k in range(len(poly)):
                p0 = np.array([poly[k][0], poly[k][1], 0.01])
                p1 = np.array([poly[(k + 1) % len(poly)][0], poly[(k + 1) % len(poly)][1], 0.01])
                X = _bone(p0, p1)
                if X is None:
                    continue
                self._meshcat.SetObject(f"{path}/edge_{k}", Cylinder(radius, float(np.linalg.norm(p1 - p0))),
                                        COLORS[name])
                self._meshcat.SetTransform(f"{path}/edge_{k}", X)
        self._polygon_points = np.array(foot_points, float)

    def _set_visible(self, path, visible, t):
        if self._visible.get(path) != visible:
            self._meshcat.SetProperty(path, "visible", visible, t)
            self._visible[path] = visible

    def _publish(self, context):
        c, m, t = self._config, self._meshcat, context.get_time()
        if not c.enabled():
            return
        unpacked = unpack_poses(self._poses.Eval(context)) if self._poses.HasValue(context) else None
        base = self._base.Eval(context) if self._base.HasValue(context) else np.zeros(3)
        if unpacked is not None:
            positions, R = unpacked
            feet = FootPoints(self._body, positions, R)
            if self._reference is None:
                zone = MakeDeadZone(feet, self._fraction, self._measure)
                heading = math.atan2(zone.forward[1], zone.forward[0])
                self._reference = RigidTransform(RotationMatrix.MakeZRotation(heading),
                                                 [positions[0, 0], positions[0, 1], 0.0]).inverse()
                self._zone_centroid = zone.centroid  # where the mode's disc lies
            if not self._created:
                self._create(positions, R)
            if c.support and (self._polygon_points is None or np.max(np.abs(feet - self._polygon_points)) > 0.02):
                self._draw_polygon(feet)
        if not self._created:
            return
        # The operator's frame: the capture frame moved to operator_offset beside the base.
        X_WB = RigidTransform(RotationMatrix.MakeZRotation(base[2]), [base[0], base[1], 0.0])
        X_BO = RigidTransform([c.operator_offset[0], c.operator_offset[1], 0.0])
        root = OVERLAY_PATH
        if self._reference is not None:
            m.SetTransform(f"{root}/operator", X_WB @ X_BO @ self._reference, t)
        if c.operator and unpacked is not None:
            # Every bone (parent to child) and every end stick (a leaf segment to its end) at once.
            ends = list(self._ends)
            p0 = np.vstack([positions[PARENT_INDEX[1:]], positions[ends]])
            p1 = np.vstack([positions[1:], positions[ends] + np.einsum("ijk,ik->ij", R[ends],
                                                                       np.array([self._ends[i] for i in ends]))])
            Rb, centres, ok = _bones(p0, p1)
            for k, path in enumerate(self._bone_paths):
                if ok[k]:
                    m.SetTransform(path, RigidTransform(RotationMatrix(Rb[k]), centres[k]), t)
            head = INDEX["Head"]
            m.SetTransform(f"{root}/operator/head", RigidTransform(positions[head] + R[head] @ self._body.distal_offset(head)
                                                                    * 0.5), t)
        if c.support and self._cop.HasValue(context):
            cop = self._cop.Eval(context)
            ok = bool(np.all(np.isfinite(cop)))
            self._set_visible(f"{root}/operator/cop", ok, t)
            if ok:
                m.SetTransform(f"{root}/operator/cop", RigidTransform([cop[0], cop[1], 0.05]), t)
        if c.mode and self._mode.HasValue(context) and self._reference is not None:
            manipulation = bool(self._mode.Eval(context)[0] > 0.5)
            centre = self._zone_centroid
            for name, shown in (("locomotion", not manipulation), ("manipulation", manipulation)):
                path = f"{root}/operator/mode_{name}"
                if self._mode_shown is None:
                    m.SetTransform(path, RigidTransform([centre[0], centre[1], 0.002]), t)
                self._set_visible(path, shown, t)
            self._mode_shown = manipulation
        if c.virtual_torque and self._force.HasValue(context):
            arrow = ArrowPose(base[:2], self._force.Eval(context)[:2], c.arrow_height, c.arrow_scale)
            self._set_visible(f"{root}/virtual_torque", arrow is not None, t)
            if arrow is not None:
                X, length = arrow
                m.SetTransform(f"{root}/virtual_torque", X, t)
                m.SetTransform(f"{root}/virtual_torque/shaft", RigidTransform([0.0, 0.0, 0.5 * length]), t)
                m.SetProperty(f"{root}/virtual_torque/shaft/body", "scale", [1.0, 1.0, max(length, 1e-3)], t)
                # MeshcatCone's apex is at its origin, opening along +z: turned to point along the force.
                m.SetTransform(f"{root}/virtual_torque/head",
                               RigidTransform(RotationMatrix.MakeXRotation(math.pi), [0.0, 0.0, length + 0.12]), t)
        if c.stiffness and self._stiffness.HasValue(context) and self._ee.HasValue(context):
            K = np.asarray(self._stiffness.Eval(context)).reshape(6, 6)[:3, :3]
            ee = self._ee.Eval(context)
            ellipsoid = StiffnessEllipsoid(K, c.ellipsoid_scale)
            ok = ellipsoid is not None and bool(np.all(np.isfinite(ee)))
            self._set_visible(f"{root}/stiffness", ok, t)
            if ok:
                Rk, axes = ellipsoid
                m.SetTransform(f"{root}/stiffness", RigidTransform(Rk, ee[:3]), t)
                m.SetProperty(f"{root}/stiffness/ellipsoid", "scale", [float(max(a, 1e-4)) for a in axes], t)


def AddTeleoperationOverlay(builder, systems: dict, meshcat: Meshcat, body: BodyModel, poses,
                            config: OverlayConfig | None = None, dead_zone_fraction: float = 0.5):
    """Adds a TeleoperationOverlay named "overlay", wired to the loop's systems (by the names
    MakeTeleoperationDiagram gives them) and to ``poses`` (the segment poses the human side uses)."""
    overlay = builder.AddNamedSystem("overlay", TeleoperationOverlay(meshcat, body, config, dead_zone_fraction))
    builder.Connect(poses, overlay.GetInputPort("segment_poses"))
    wiring = (("cop_estimator", "cop_estimated", "cop_estimated"),
              ("virtual_torque_switch", None, "virtual_torque"),
              ("base_state_split", 0, "base_pose"),
              ("tcp_pose", "ee_pose", "ee_pose"),
              ("robot_tick", "ee_pose", "ee_pose"),  # the fused robot side's, in place of tcp_pose's
              ("base_to_world", "stiffness_in_world", "stiffness"),
              ("mode_switch", "mode", "mode"),
              ("gamepad", "mode", "mode"))  # the gamepad's mode in place of the mode switch's
    for name, port, sink in wiring:
        system = systems.get(name)
        if system is None:
            continue
        source = (system.get_output_port() if port is None else
                  system.get_output_port(port) if isinstance(port, int) else system.GetOutputPort(port))
        builder.Connect(source, overlay.GetInputPort(sink))
    return overlay


__all__ = ["OverlayConfig", "TeleoperationOverlay", "AddTeleoperationOverlay", "StiffnessEllipsoid", "ArrowPose",
           "OVERLAY_PATH", "COLORS", "PARTS"]
assert set(PARTS) <= {f.name for f in fields(OverlayConfig)}
