"""The sEMG input (seed 003): sources, features, classifiers, the decoder, its evaluation and CLI.

``sparsectl.plugins.inputs.semg`` was one module in sparsectl 0.1; its names still import from
here for one release (with a DeprecationWarning): use ``sparsectl.plugins.inputs.semg.plugin``.
"""

from sparsectl.plugins import deprecated_names

__getattr__ = deprecated_names(__name__, into="plugin")
