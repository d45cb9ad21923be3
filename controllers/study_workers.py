"""The old path of :mod:`controllers.tuning.workers`; ``controllers.study_workers`` is that very module."""

import sys

from .tuning import workers as _module

sys.modules[__name__] = _module
