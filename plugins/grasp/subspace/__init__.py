"""The subspace planner of sparse control (seed 000) and its collaborators.

``planner`` (the plugin) composes ``fingers`` (cursor -> joint targets, on ``retarget``'s
fingertip retargeting), ``phases`` (the task state machine, on ``tasks``' definitions),
``wrist`` (the wrist's path), ``drawing`` (Rerun) and ``extras`` (the robot's and embedder's
optional members).

``sparsectl.plugins.grasp.subspace`` was one module in sparsectl 0.1; its names still import from
here for one release (with a DeprecationWarning): use ``sparsectl.plugins.grasp.subspace.planner``.
"""

from sparsectl.plugins import deprecated_names

__getattr__ = deprecated_names(__name__, into="planner")
