"""The Leap Motion input (seed 004): frames, transport, filtering, gesture features and
network, recordings.

``sparsectl.plugins.inputs.leap`` was one module in sparsectl 0.1; its names still import from
here for one release (with a DeprecationWarning): use ``sparsectl.plugins.inputs.leap.plugin``.
"""

from sparsectl.plugins import deprecated_names

__getattr__ = deprecated_names(__name__, into="plugin")
