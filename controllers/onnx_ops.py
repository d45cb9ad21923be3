"""The ONNX graph builder the classical laws write their ONNX form on (``Law.onnx_law``, :mod:`controllers.laws`).

A law's ONNX form is a function ``(g, ctrl, obs, st, fresh) -> action``: ``g`` a :class:`Graph` (nodes and float32
initializers; ``op``, ``bin``, ``clip``, ``cols``, ``const``, ``cat``), ``obs`` the name of the ``(N, 19)`` observation,
``st`` the explicit state (:class:`State`: ``take`` the law's old columns, ``put`` its new ones), ``fresh`` the
name of the ``(N, 1)`` start-of-episode flag; it returns the name of the clipped ``(N, 3)`` action. The learned
policies' graph (:mod:`agents.export.onnx_graph`) is built on the same builder. ``onnx`` is imported when a graph
is built, not with this module.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from quad_attitude_env.task import OBS_SLICES

COL = {name: s.start for name, s in OBS_SLICES.items()}
"""Observation column of the first entry of each named block."""


class Graph:
    """Nodes and float32 initializers, named in order."""

    def __init__(self):
        from onnx import helper

        self.helper, self.nodes, self.inits, self.n = helper, [], [], 0

    def _name(self, kind: str) -> str:
        self.n += 1
        return f"{kind}_{self.n}"

    def const(self, value: Any, dtype=np.float32) -> str:
        from onnx import numpy_helper

        name = self._name("c")
        self.inits.append(numpy_helper.from_array(np.asarray(value, dtype=dtype), name))
        return name

    def op(self, kind: str, *inputs: str, **attrs: Any) -> str:
        out = self._name(kind.lower())
        self.nodes.append(self.helper.make_node(kind, list(inputs), [out], **attrs))
        return out

    def cols(self, x: str, start: int, stop: int) -> str:
        i64 = np.int64
        return self.op("Slice", x, self.const([start], i64), self.const([stop], i64), self.const([1], i64))

    def clip(self, x: str, lo: Any, hi: Any) -> str:
        lo_, hi_ = (v if isinstance(v, str) else self.const(v) for v in (lo, hi))
        return self.op("Max", self.op("Min", x, hi_), lo_)

    def bin(self, kind: str, a: str, b: Any) -> str:
        return self.op(kind, a, b if isinstance(b, str) else self.const(b))

    def cat(self, *xs: str) -> str:
        return xs[0] if len(xs) == 1 else self.op("Concat", *xs, axis=1)


class State:
    """Column bookkeeping of the explicit state: each part reads its old columns and registers its new ones."""

    def __init__(self, g: Graph, state: str):
        self.g, self.state, self.width, self.parts = g, state, 1, []

    def take(self, width: int, fresh: str) -> str:
        """The old value of the next ``width`` columns (zeros on a fresh row)."""
        old = self.g.cols(self.state, self.width, self.width + width)
        self.width += width
        return self.g.op("Where", fresh, self.g.const(np.zeros((1, width))), old)

    def put(self, value: str) -> None:
        self.parts.append(value)


def feedforward(g: Graph, obs: str) -> str:
    a, r = COL["angles"], COL["ref_rates"]
    roll, pitch = g.cols(obs, a, a + 1), g.cols(obs, a + 1, a + 2)
    sr, cr, sp, cp = g.op("Sin", roll), g.op("Cos", roll), g.op("Sin", pitch), g.op("Cos", pitch)
    dr, dp, dy = (g.cols(obs, r + k, r + k + 1) for k in range(3))
    f0 = g.op("Sub", dr, g.op("Mul", sp, dy))
    f1 = g.op("Add", g.op("Mul", cr, dp), g.op("Mul", g.op("Mul", sr, cp), dy))
    f2 = g.op("Add", g.op("Neg", g.op("Mul", sr, dp)), g.op("Mul", g.op("Mul", cr, cp), dy))
    return g.cat(f0, f1, f2)


def pushes(g: Graph, u: str, signal: str) -> str:
    up = g.op("And", g.bin("GreaterOrEqual", u, np.float32(1.0)), g.bin("Greater", signal, np.float32(0.0)))
    down = g.op("And", g.bin("LessOrEqual", u, np.float32(-1.0)), g.bin("Less", signal, np.float32(0.0)))
    return g.op("Or", up, down)


def block(g: Graph, obs: str, name: str) -> str:
    return g.cols(obs, COL[name], COL[name] + 3)
