"""The PyBullet core every robot of this family shares: connection, URDF model, kinematics,
scene, the robot.

``sparsectl.plugins.robots.bullet`` was one module in sparsectl 0.1; its names still import from
here for one release (with a DeprecationWarning): use ``sparsectl.plugins.robots.bullet.client``.
"""

from sparsectl.plugins import deprecated_names

__getattr__ = deprecated_names(__name__, into="client")
