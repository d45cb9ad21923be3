"""The old import path of :mod:`quad_attitude_env.loops.linear` (moved to the env core:
it linearizes or measures any policy, and the evaluation uses it without importing ``controllers``).
``controllers.linear`` is that very module."""

import sys

from quad_attitude_env.loops import linear as _module

sys.modules[__name__] = _module
