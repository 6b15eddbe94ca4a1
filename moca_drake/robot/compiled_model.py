"""The controller plant's kinematics and dynamics compiled into one numba kernel per quantity.

The 1 kHz controllers need, at every measured state, M(q), g(q), C(q, q̇)q̇, the TCP Jacobian J_w(q)
(Eq. 15), the poses X_WE (Eq. 13) and X_WR, and for μ ẋ_d of Eq. (9)-(10) the products C(q, q̇)u
and J̇_w(q, q̇)u. Asked of the MultibodyPlant one by one from Python, they cost some 100 µs per tick
(a few µs of computation each and the rest in crossing into C++ and back, and in the scratch
contexts' bookkeeping). ``CompiledChain`` reads the rigid-body parameters of the controller plant
once, from the plant itself (its joints, their frames and axes, the bodies' spatial inertias, the
gravity field), and evaluates the same quantities with the classic recursive algorithms in
compiled code, in one call per quantity. It is not a second model: every parameter comes from the
MultibodyPlant built from the model files, and ``tests/test_compiled_model.py`` checks every output
against the plant (MultibodyPlant's own CalcMassMatrix, CalcGravityGeneralizedForces,
CalcBiasTerm, CalcJacobianSpatialVelocity, CalcPoseInWorld, CalcBiasSpatialAcceleration) to
round-off at random states.

The algorithms (Featherstone, "Rigid Body Dynamics Algorithms", Springer 2008) in world
coordinates with spatial vectors about the world origin (motion [ω; v_O], force [n_O; f]): each
joint's motion subspace S_k = [a; o × a] (revolute, axis a through o) or [0; a] (prismatic);
Ṡ_k = V_parent ×ₘ S_k; the composite-rigid-body algorithm for M; the recursive Newton-Euler
algorithm for g (q̇ = 0, base accelerating against gravity) and for C(q, w)w; C(q, q̇)u by
polarization, [b(q̇ + u) - b(q̇ - u)] / 4 (the Christoffel symbols are symmetric); J̇ u exactly from
Ṡ_k (RobotModel's is a forward difference). Bodies welded together are lumped, so the kernel
loops over the 10 joints only.
"""


import numpy as np
from pydrake.multibody.tree import BodyIndex, PrismaticJoint, RevoluteJoint

from moca_drake.plant.controller_plant import MocaControllerPlant

from moca_drake.robot.chain_kernels import (_ARMATURE, _AXIS, _COM, _IC, _MASS, _PRISMATIC, _P_MB, _P_PF, _REVOLUTE, _ROW, _R_MB, _R_PF, _cartesian_coriolis_feedforward, _coriolis_times, _jacobian_dot_times, _terms)


class CompiledChain:
    """The controller plant's joints and bodies as arrays, and the compiled evaluations.

    Joint k is the plant's joint of velocity index k (base_x, base_y, base_yaw, panda_joint1..7);
    its body is the joint's child with every body welded to it.
    """

    def __init__(self, controller_plant: MocaControllerPlant):
        plant = controller_plant.plant
        context = plant.CreateDefaultContext()
        joints = sorted((plant.get_joint(i) for i in plant.GetJointIndices() if plant.get_joint(i).num_velocities() > 0),
                        key=lambda j: j.velocity_start())
        n = len(joints)
        if [j.velocity_start() for j in joints] != list(range(n)) or n != plant.num_velocities() \
                or plant.num_positions() != n:
            raise ValueError("CompiledChain: every joint needs one position and one velocity, in order.")
        child_of = {int(j.child_body().index()): k for k, j in enumerate(joints)}
        inboard = {int(plant.get_joint(i).child_body().index()): plant.get_joint(i) for i in plant.GetJointIndices()}
        world = int(plant.world_body().index())

        def cluster(body) -> int:
            """The joint whose body this body is welded to (-1: the world)."""
            while True:
                index = int(body.index())
                if index in child_of:
                    return child_of[index]
                if index == world:
                    return -1
                if index not in inboard:
                    raise ValueError(f"CompiledChain: body {body.name()!r} is free (no inboard joint).")
                body = inboard[index].parent_body()

        members = {k: [] for k in range(n)}
        for i in range(plant.num_bodies()):
            body = plant.get_body(BodyIndex(i))
            k = cluster(body)
            if k >= 0:
                members[k].append(body.index())
        reflected = {int(a.joint().index()): a.calc_reflected_inertia(context)
                     for a in (plant.get_joint_actuator(i) for i in plant.GetJointActuatorIndices())}
        self._P = np.zeros((n, _ROW))
        self._parent = np.zeros(n, dtype=np.int64)
        self._kind = np.zeros(n, dtype=np.int64)
        root_frames = [j.child_body().body_frame() for j in joints]
        for k, joint in enumerate(joints):
            j = cluster(joint.parent_body())
            if j >= k:
                raise ValueError("CompiledChain: joints are not in topological order.")
            self._parent[k] = j
            parent_frame = plant.world_frame() if j < 0 else root_frames[j]
            X_PF = joint.frame_on_parent().CalcPose(context, parent_frame)
            X_MB = root_frames[k].CalcPose(context, joint.frame_on_child())
            if isinstance(joint, RevoluteJoint):
                self._kind[k], axis = _REVOLUTE, joint.revolute_axis()
            elif isinstance(joint, PrismaticJoint):
                self._kind[k], axis = _PRISMATIC, joint.translation_axis()
            else:
                raise ValueError(f"CompiledChain: joint {joint.name()!r} is a {joint.type_name()}.")
            M = plant.CalcSpatialInertia(context, root_frames[k], members[k])
            m, com = M.get_mass(), M.get_com()
            I_Bo = M.CalcRotationalInertia().CopyToFullMatrix3()
            Ic = I_Bo - m * (com.dot(com) * np.eye(3) - np.outer(com, com)) if m > 0 else np.zeros((3, 3))
            row = self._P[k]
            row[_R_PF:_R_PF + 9] = X_PF.rotation().matrix().ravel()
            row[_P_PF:_P_PF + 3] = X_PF.translation()
            row[_AXIS:_AXIS + 3] = np.asarray(axis) / np.linalg.norm(axis)
            row[_R_MB:_R_MB + 9] = X_MB.rotation().matrix().ravel()
            row[_P_MB:_P_MB + 3] = X_MB.translation()
            row[_MASS] = m
            row[_COM:_COM + 3] = com if m > 0 else 0.0
            row[_IC:_IC + 9] = Ic.ravel()
            row[_ARMATURE] = reflected.get(int(joint.index()), 0.0)
        self._frames = np.zeros((2, 12))
        self._frame_body = np.zeros(2, dtype=np.int64)
        for f, frame in enumerate((controller_plant.ee_frame, plant.GetFrameByName("panda_link0"))):
            k = cluster(frame.body())
            X = frame.CalcPose(context, root_frames[k])
            self._frames[f, :9] = X.rotation().matrix().ravel()
            self._frames[f, 9:] = X.translation()
            self._frame_body[f] = k
        self._a0 = np.concatenate([np.zeros(3), -plant.gravity_field().gravity_vector()])
        self.num_dofs = n
        self._identity = np.eye(3)
        #: The arrays the compiled functions take, as one tuple.
        self.arrays = (self._P, self._parent, self._kind, self._frames, self._frame_body)

    def CalcTerms(self, x: np.ndarray, out: np.ndarray) -> None:
        """Fills ``out`` with the model_terms layout (controller_model.py) at the state x = (q, v)."""
        _terms(self._P, self._parent, self._kind, self._frames, self._frame_body, self._a0, x, out)

    @property
    def terms_arguments(self) -> tuple:
        """The chain's arrays as _terms_or_nan takes them before (x, out)."""
        return (self._P, self._parent, self._kind, self._frames, self._frame_body, self._a0)

    def CoriolisTimes(self, q: np.ndarray, w: np.ndarray, u: np.ndarray) -> np.ndarray:
        """C(q, w)u (n), the Christoffel-consistent Coriolis matrix at velocities w."""
        out = np.empty(self.num_dofs)
        _coriolis_times(self._P, self._parent, self._kind, q, w, u, out)
        return out

    def CartesianCoriolisFeedforward(self, q, v, J, V_d, Lambda, Minv_JT, d_adm, R=None) -> np.ndarray:
        """μ ẋ_d of Eq. (9)-(10) (see _cartesian_coriolis_feedforward): J over 10 or 7 columns,
        J̇ at velocity v, rows rotated by R (identity if None)."""
        out = np.empty(6)
        _cartesian_coriolis_feedforward(self._P, self._parent, self._kind, self._frames, self._frame_body, q, v,
                                        np.ascontiguousarray(J), V_d, Lambda, np.ascontiguousarray(Minv_JT),
                                        d_adm, self._identity if R is None else np.ascontiguousarray(R), out)
        return out

    def JacobianDotTimes(self, q: np.ndarray, v: np.ndarray, u: np.ndarray) -> np.ndarray:
        """J̇_w(q, v) u (6, rows [v; ω]) of the TCP in the world frame."""
        out = np.empty(6)
        _jacobian_dot_times(self._P, self._parent, self._kind, self._frames, self._frame_body, q, v, u, out)
        return out
