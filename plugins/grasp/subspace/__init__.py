"""The subspace planner of sparse control (seed 000): tasks, retargeting, the planner.

``sparsectl.plugins.grasp.subspace`` was one module in sparsectl 0.1; its names still import from
here for one release (with a DeprecationWarning): use ``sparsectl.plugins.grasp.subspace.planner``.
"""

from sparsectl.plugins import deprecated_names

__getattr__ = deprecated_names(__name__, into="planner")
