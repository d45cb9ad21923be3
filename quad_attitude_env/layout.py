"""Packed-row layouts of the kernel: one ordered list of named fields produces offsets, sizes and decoding.

A :class:`Layout` is declared once, as ``(name, size)`` pairs in row order::

    OUT = Layout("Out", [("euler", 3), ("rates", 3), ..., ("reward", 1)])

- ``OUT.at`` is a namedtuple of the fields' start offsets (``OUT.at.euler == 0``). The numba backend reads
  a global namedtuple as compile-time constants, so kernels index rows as ``out[i, OUT.at.rates + 1]``;
- ``OUT.slice("rates")``, ``OUT.size_of("rates")`` and ``OUT.width`` (the row length);
- ``OUT.views(rows)`` decodes a batch of rows ``(N, width)`` into ``{name: view}`` (size-1 fields as (N,)).

Adding a field is one line in the declaration plus the code that computes it.
"""

from __future__ import annotations

from collections import namedtuple
from collections.abc import Sequence

import numpy as np


class Layout:
    """Named, ordered fields of a packed float64 row."""

    def __init__(self, name: str, fields: Sequence[tuple[str, int]]):
        names = [f for f, _ in fields]
        if len(set(names)) != len(names):
            raise ValueError(f"layout {name}: duplicate field names in {names}")
        offsets, start = [], 0
        for field, size in fields:
            if int(size) != size or size < 1:
                raise ValueError(f"layout {name}: field {field!r} must have an integer size >= 1, got {size!r}")
            offsets.append(start)
            start += int(size)
        self.name = name
        self.fields: tuple[tuple[str, int], ...] = tuple((f, int(s)) for f, s in fields)
        self.at = namedtuple(name, names)(*offsets)
        """Start offset of each field (a namedtuple; a compile-time constant inside numba kernels)."""
        self.width = start
        """Row length."""
        self._index = {f: slice(o, o + int(s)) if s > 1 else o for (f, s), o in zip(fields, offsets)}

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(f for f, _ in self.fields)

    def size_of(self, field: str) -> int:
        return dict(self.fields)[field]

    def slice(self, field: str) -> slice:
        start = getattr(self.at, field)
        return slice(start, start + self.size_of(field))

    def views(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        """``{field: rows[..., field's columns]}``; size-1 fields drop their last axis."""
        return {f: rows[..., j] for f, j in self._index.items()}

    def pack(self, n: int, **values) -> np.ndarray:
        """A zero (n, width) float64 array with the given fields filled (each broadcast to (n, size))."""
        unknown = set(values) - set(self.names)
        if unknown:
            raise ValueError(f"layout {self.name}: unknown field(s) {sorted(unknown)}")
        out = np.zeros((n, self.width))
        for field, value in values.items():
            out[:, self.slice(field)] = np.reshape(np.asarray(value, dtype=float), (-1, self.size_of(field)))
        return out

    def __repr__(self) -> str:
        return f"Layout({self.name!r}, {list(self.fields)})"
