"""Grasp planners built on the motion QP and the grasp force optimisation (seed 003).

``motion-qp``: the arm's positioning joints follow a Cartesian target (from the config, a
closed circular path, or perception) through the joint-limited motion QP, one QP per tick.

``hybrid-motion-force``: reach the object with the motion QP, wait for a grasp decision (an
sEMG ``DecisionEvent``, or at once with ``auto_grasp``), close the hand until the fingers touch,
then hold with the optimised contact forces of the object's weight, and release on a release
decision or after the hold time.

Kinematics come from the robot in the context, which must have the PyBullet robots' API
(``forward_kinematics(link, q)`` -> 4 x 4 and ``jacobian(link, q)`` -> 6 x n in the robot's
base frame, ``base_pose()``, and ``hand_link`` or the config's ``ee_link``; checked at
validation), or with ``kinematics: built-in`` from the seed's closed-form arm model
(:mod:`.kinematics`) with the configured link lengths and base position. Commands are joint
position targets (the only actuation that :class:`~sparsectl.types.RobotCommand` carries);
finger forces are applied through a joint stiffness model, ``q_target = q_contact + tau / k``
with ``tau = J_hand^T f`` (see docs/optimisation.md).

The planners live in :mod:`.motion_planner` and :mod:`.hybrid` (their shared motion-QP machinery
in :mod:`.arm`); this module serves their sparsectl 0.1 import path for one release.
"""

from sparsectl.plugins import deprecated_names

_HYBRID = "sparsectl.plugins.grasp.optim.hybrid"
__getattr__ = deprecated_names(
    __name__,
    {
        "HybridMotionForcePlanner": f"{_HYBRID}:HybridMotionForcePlanner",
        "MotionQPPlanner": "sparsectl.plugins.grasp.optim.motion_planner:MotionQPPlanner",
        "friction_cone_strips": f"{_HYBRID}:friction_cone_strips",
    },
)
