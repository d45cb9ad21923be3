"""The old path of the layer checker, :mod:`quad_attitude_env.layers` (``python -m quad_attitude_env.layers``);
``quad_attitude_env.evaluation.imports`` is that very module."""

import sys

from .. import layers as _module

if __name__ == "__main__":
    sys.exit(_module.main())
sys.modules[__name__] = _module
