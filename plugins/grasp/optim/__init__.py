"""Hybrid motion and force optimisation (seed 003, sections V-VI).

Reusable solvers with generic inputs (grasp maps, Jacobians, limits) and the planners built on
them. Importing this package is cheap: clarabel, qpsolvers and rerun are imported when a solver
or a planner first runs.

- :func:`grasp_matrix`, :func:`optimize_grasp_forces`, :class:`GraspForceProblem`: grasp force
  optimisation with friction cones (``socp`` / ``qp`` / ``neurodynamic``).
- :class:`MotionQP`: the joint-limited motion QP (``clarabel`` / ``qpsolvers`` /
  ``neurodynamic``).
- :class:`ProjectionNetwork`: the recurrent projection network of eqs. (30)-(33).
- Planners ``motion-qp`` (:mod:`.motion_planner`) and ``hybrid-motion-force`` (:mod:`.hybrid`),
  on the shared arm machinery of :mod:`.arm`.
"""

from sparsectl.plugins.grasp.optim.grasp_force import (
    BIONIC_ARM_REFERENCE_GRASP,
    GraspForceProblem,
    GraspForceResult,
    bionic_arm_reference_problem,
    contact_frames,
    grasp_matrix,
    gravity_wrench,
    optimize_grasp_forces,
)
from sparsectl.plugins.grasp.optim.kinematics import (
    BIONIC_ARM_LINKS,
    BIONIC_ARM_Q0,
    bionic_arm_fk,
    bionic_arm_jacobian,
)
from sparsectl.plugins.grasp.optim.motion_qp import MotionQP, MotionStep, circle_task
from sparsectl.plugins.grasp.optim.neurodynamic import ConeSet, ProjectionNetwork

__all__ = [
    "BIONIC_ARM_REFERENCE_GRASP",
    "BIONIC_ARM_LINKS",
    "BIONIC_ARM_Q0",
    "ConeSet",
    "GraspForceProblem",
    "GraspForceResult",
    "MotionQP",
    "MotionStep",
    "ProjectionNetwork",
    "bionic_arm_fk",
    "bionic_arm_jacobian",
    "circle_task",
    "contact_frames",
    "grasp_matrix",
    "gravity_wrench",
    "optimize_grasp_forces",
    "bionic_arm_reference_problem",
]


def __getattr__(name: str) -> object:
    # the names of sparsectl 0.1 (SEED003_GRASP, ...), kept for one release with a warning
    from sparsectl.plugins.grasp.optim import grasp_force, kinematics

    for module in (grasp_force, kinematics):
        if name in module._DEPRECATED:
            return getattr(module, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
