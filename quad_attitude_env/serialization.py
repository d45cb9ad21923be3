"""JSON conversion for evaluation records: dataclasses, NumPy arrays/scalars and mappings to plain JSON values."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from typing import Any

import numpy as np


def jsonable(value: Any) -> Any:
    """``value`` as plain JSON types: dataclasses and mappings become dicts (string keys), tuples lists, NumPy
    arrays lists and NumPy scalars Python scalars; anything else unknown becomes its ``repr``."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        value = dataclasses.asdict(value)
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, str | int | float | bool) or value is None:
        return value
    return repr(value)


def _finite_or_null(v: Any) -> Any:
    if isinstance(v, float):
        return v if np.isfinite(v) else None
    if isinstance(v, dict):
        return {k: _finite_or_null(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_finite_or_null(x) for x in v]
    return v


def json_dumps(value: Any, **kwargs: Any) -> str:
    """JSON with NaN/inf written as null (strict JSON)."""
    return json.dumps(_finite_or_null(jsonable(value)), **kwargs)
