"""The old import path of :mod:`quad_attitude_env.loops.empirical` (moved to the env core:
it linearizes or measures any policy, and the evaluation uses it without importing ``controllers``).
``controllers.empirical_margins`` is that very module."""

import sys

from quad_attitude_env.loops import empirical as _module

sys.modules[__name__] = _module
