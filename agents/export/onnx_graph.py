"""A learned policy (its classical base included, for a residual) as one ONNX graph with its state explicit.

``(obs[N, 19], state[N, S]) -> (action[N, 3], next_state[N, S])``, float32. ``state`` is what the C keeps: a
started flag (column 0), the base controller's memory and the history features' memory; zeros start an episode,
and so does an observation whose time is ≤ 0. The graph does what ``predict`` does, op for op: the features,
``VecNormalize``, the MLP (``MatMul``/``Add``/``Tanh``/``Relu``), the action bounds and scale, the base law and the
residual mix. Built with ``onnx.helper`` from the loaded policy's arrays (no torch); run with onnxruntime.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from quad_attitude_env.task import OBS_DIM, OBS_SLICES

from ..features import FINE_RATE_RATIO
from ..policy import LearnedAgent
from ..residual_policy import ResidualPolicy

OPSET = 17
_COL = {name: s.start for name, s in OBS_SLICES.items()}


class _Graph:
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


class _State:
    """Column bookkeeping of the explicit state: each part reads its old columns and registers its new ones."""

    def __init__(self, g: _Graph, state: str):
        self.g, self.state, self.width, self.parts = g, state, 1, []

    def take(self, width: int, fresh: str) -> str:
        """The old value of the next ``width`` columns (zeros on a fresh row)."""
        old = self.g.cols(self.state, self.width, self.width + width)
        self.width += width
        return self.g.op("Where", fresh, self.g.const(np.zeros((1, width))), old)

    def put(self, value: str) -> None:
        self.parts.append(value)


def _feedforward(g: _Graph, obs: str) -> str:
    a, r = _COL["angles"], _COL["ref_rates"]
    roll, pitch = g.cols(obs, a, a + 1), g.cols(obs, a + 1, a + 2)
    sr, cr, sp, cp = g.op("Sin", roll), g.op("Cos", roll), g.op("Sin", pitch), g.op("Cos", pitch)
    dr, dp, dy = (g.cols(obs, r + k, r + k + 1) for k in range(3))
    f0 = g.op("Sub", dr, g.op("Mul", sp, dy))
    f1 = g.op("Add", g.op("Mul", cr, dp), g.op("Mul", g.op("Mul", sr, cp), dy))
    f2 = g.op("Add", g.op("Neg", g.op("Mul", sr, dp)), g.op("Mul", g.op("Mul", cr, cp), dy))
    return g.cat(f0, f1, f2)


def _pushes(g: _Graph, u: str, signal: str) -> str:
    up = g.op("And", g.bin("GreaterOrEqual", u, np.float32(1.0)), g.bin("Greater", signal, np.float32(0.0)))
    down = g.op("And", g.bin("LessOrEqual", u, np.float32(-1.0)), g.bin("Less", signal, np.float32(0.0)))
    return g.op("Or", up, down)


def _block(g: _Graph, obs: str, name: str) -> str:
    return g.cols(obs, _COL[name], _COL[name] + 3)


def _pid(g: _Graph, ctrl: Any, obs: str, st: _State, fresh: str) -> str:
    k = {n: np.asarray(v, np.float64) for n, v in ctrl._gains.items()}
    integ, wf_old = st.take(3, fresh), st.take(3, fresh)
    z1, w = _block(g, obs, "angle_error"), _block(g, obs, "rates")
    sp = g.bin("Mul", z1, k["att_p"])
    if ctrl._feedforward:
        sp = g.op("Add", sp, _feedforward(g, obs))
    sp = g.clip(sp, -k["rate_max"], k["rate_max"])
    wf_prev = g.op("Where", fresh, w, wf_old)
    wf = g.op("Add", wf_prev, g.bin("Mul", g.op("Sub", w, wf_prev), np.float32(ctrl._lpf)))
    err = g.op("Sub", sp, w)
    d = g.bin("Div", g.bin("Mul", g.op("Sub", wf, wf_prev), k["rate_d"]), np.float32(ctrl.dt))
    u = g.bin("Mul", g.op("Sub", g.op("Add", g.bin("Mul", err, k["rate_p"]), integ), d), ctrl._out_scale)
    step = g.op(
        "Where", _pushes(g, u, err), g.const(0.0), g.bin("Mul", g.bin("Mul", err, k["rate_i"]), np.float32(ctrl.dt))
    )
    st.put(g.clip(g.op("Add", integ, step), -k["i_limit"], k["i_limit"]))
    st.put(wf)
    return g.clip(u, -1.0, 1.0)


def _gamma(g: _Graph, y: str) -> str:
    y2 = g.op("Mul", y, y)
    inner = g.bin("Add", g.bin("Div", y2, np.float32(5.0)), np.float32(1.0 / 3.0))
    return g.op("Mul", y, g.bin("Add", g.op("Mul", y2, inner), np.float32(1.0)))


def _ppn_pi(g: _Graph, ctrl: Any, obs: str, st: _State, fresh: str) -> str:
    k = {n: np.asarray(v, np.float64) for n, v in ctrl._gains.items()}
    i1, i2 = st.take(3, fresh), st.take(3, fresh)
    t = g.cols(obs, _COL["time"], _COL["time"] + 1)

    def rho(i: int) -> str:
        e = g.op("Exp", g.bin("Mul", t, -k[f"l{i}"]))
        return g.bin("Add", g.bin("Mul", e, k[f"rho{i}_0"] - k[f"rho{i}_inf"]), k[f"rho{i}_inf"])

    c = k["upsilon_max"]
    g1 = _gamma(g, g.clip(g.op("Div", _block(g, obs, "angle_error"), rho(1)), -c, c))
    alpha = g.op("Add", g.bin("Mul", g1, k["lambda_p"]), g.bin("Mul", i1, k["lambda_i"]))
    if ctrl._feedforward:
        alpha = g.op("Add", alpha, _feedforward(g, obs))
    g2 = _gamma(g, g.clip(g.op("Div", g.op("Sub", alpha, _block(g, obs, "rates")), rho(2)), -c, c))
    u = g.bin("Mul", g.op("Add", g.bin("Mul", g2, k["k_p"]), g.bin("Mul", i2, k["k_i"])), ctrl._out_scale)
    if ctrl._anti_windup:
        zero = g.const(0.0)
        g1 = g.op("Where", _pushes(g, u, g1), zero, g1)
        g2 = g.op("Where", _pushes(g, u, g2), zero, g2)
    st.put(g.op("Add", i1, g.bin("Mul", g1, np.float32(ctrl.dt))))
    st.put(g.op("Add", i2, g.bin("Mul", g2, np.float32(ctrl.dt))))
    return g.clip(u, -1.0, 1.0)


def _agent(g: _Graph, agent: LearnedAgent, x_obs: str, obs: str, st: _State, fresh: str) -> str:
    net = agent.mean_action
    if type(agent) is not LearnedAgent or net is None:
        raise ValueError(f"{agent!r}: only a memoryless SB3 Gaussian MLP actor exports to ONNX")
    parts = [x_obs]
    if agent.history_alpha is not None:
        rates, prev, err = _block(g, obs, "rates"), _block(g, obs, "prev_action"), _block(g, obs, "angle_error")
        last = g.op("Where", fresh, rates, st.take(3, fresh))
        lpf_old = st.take(3, fresh)
        lpf = g.op(
            "Where",
            fresh,
            prev,
            g.op("Add", lpf_old, g.bin("Mul", g.op("Sub", prev, lpf_old), np.float32(agent.history_alpha))),
        )
        st.put(rates)
        st.put(lpf)
        if agent.delta_rates:
            parts.append(g.op("Sub", rates, last))
        parts.append(lpf)
        lam, fs, k = agent.integral_lambda, agent.fine_scale, agent.action_history
        z = None
        if lam is not None:
            z = g.op("Add", g.bin("Mul", st.take(3, fresh), np.float32(lam)), g.bin("Mul", err, np.float32(1.0 - lam)))
            st.put(z)
            parts.append(z)
        if fs is not None:
            parts.append(g.op("Tanh", g.bin("Div", err, np.float32(fs))))
            rate_err = g.op("Sub", _block(g, obs, "ref_rates"), rates)
            parts.append(g.op("Tanh", g.bin("Div", rate_err, np.float32(FINE_RATE_RATIO * fs))))
            if z is not None:
                parts.append(g.op("Tanh", g.bin("Div", z, np.float32(fs))))
        if k:
            past = g.op("Where", fresh, g.cat(*[prev] * k), st.take(3 * k, fresh))
            st.put(g.cat(prev, g.cols(past, 0, 3 * (k - 1))) if k > 1 else prev)
            parts.append(past)
    if agent.privileged_dims:
        t = g.cols(obs, _COL["time"], _COL["time"] + 1)
        parts.append(g.bin("Mul", t, np.zeros((1, agent.privileged_dims))))
    x = g.cat(*parts)
    if agent.obs_mean is not None:
        x = g.bin("Div", g.bin("Sub", x, agent.obs_mean), agent.obs_std)
        x = g.clip(x, -agent.clip_obs, agent.clip_obs)
    for wt, b, activation in net._layers:
        x = g.bin("Add", g.bin("MatMul", x, wt), b)
        if activation != "Identity":
            x = g.op(activation.replace("ReLU", "Relu"), x)
    if net.squash:  # SAC/TQC: tanh, then [-1, 1] onto the action bounds
        x = g.bin(
            "Add", g.bin("Mul", g.bin("Add", g.op("Tanh", x), np.float32(1.0)), 0.5 * (net.high - net.low)), net.low
        )
    u = g.clip(x, net.low, net.high)
    if agent.action_scale is not None:
        return g.clip(g.bin("Mul", g.clip(u, -1.0, 1.0), np.broadcast_to(agent.action_scale, (3,))), -1.0, 1.0)
    return g.clip(u, -1.0, 1.0)


def onnx_model(policy: Any, name: str = "policy"):
    """The ONNX model of a learned agent or residual policy (see the module); ``state_size`` is in its metadata."""
    from onnx import TensorProto, checker, helper

    from controllers.pid import CascadePID

    g = _Graph()
    obs, state = "obs", "state"
    t = g.cols(obs, _COL["time"], _COL["time"] + 1)
    started = g.cols(state, 0, 1)
    fresh = g.op("Or", g.bin("Equal", started, np.float32(0.0)), g.bin("LessOrEqual", t, np.float32(0.0)))
    st = _State(g, state)
    if isinstance(policy, ResidualPolicy):
        law = _pid if isinstance(policy.base, CascadePID) else _ppn_pi
        base = law(g, policy.base, obs, st, fresh)
        x_obs = g.cat(obs, base) if policy.include_base_action else obs
        res = _agent(g, policy.agent, x_obs, obs, st, fresh)
        mixed = g.op("Add", base, g.bin("Mul", g.clip(res, -1.0, 1.0), np.float32(policy.beta)))
        action = g.clip(mixed, -1.0, 1.0)
    elif isinstance(policy, LearnedAgent):
        action = _agent(g, policy, obs, obs, st, fresh)
    else:
        raise TypeError(f"ONNX export is for learned policies, got {type(policy).__name__}")
    ones = g.op("Add", g.bin("Mul", t, np.float32(0.0)), g.const(np.ones((1, 1))))
    g.nodes.append(helper.make_node("Identity", [action], ["action"]))
    g.nodes.append(helper.make_node("Concat", [ones, *st.parts], ["next_state"], axis=1))
    size = st.width
    graph = helper.make_graph(
        g.nodes,
        name,
        [
            helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["N", OBS_DIM]),
            helper.make_tensor_value_info("state", TensorProto.FLOAT, ["N", size]),
        ],
        [
            helper.make_tensor_value_info("action", TensorProto.FLOAT, ["N", 3]),
            helper.make_tensor_value_info("next_state", TensorProto.FLOAT, ["N", size]),
        ],
        initializer=g.inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="quad-attitude")
    model.ir_version = 8
    helper.set_model_props(model, {"state_size": str(size)})
    checker.check_model(model)
    return model


class OnnxPolicy:
    """An ONNX export run by onnxruntime behind ``predict``; the state is the graph's ``(n, S)`` float32 array."""

    def __init__(self, path_or_model: Any):
        import onnxruntime as ort

        data = path_or_model.SerializeToString() if hasattr(path_or_model, "SerializeToString") else str(path_or_model)
        options = ort.SessionOptions()
        options.intra_op_num_threads = 1
        self.session = ort.InferenceSession(data, options, providers=["CPUExecutionProvider"])
        self.state_size = int(self.session.get_modelmeta().custom_metadata_map["state_size"])

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        obs = np.asarray(observation, dtype=np.float32)
        single = obs.ndim == 1
        obs = obs.reshape(-1, OBS_DIM)
        n = obs.shape[0]
        if state is None or np.shape(state) != (n, self.state_size):
            state = np.zeros((n, self.state_size), np.float32)
        if episode_start is not None:
            state = np.where(np.asarray(episode_start, bool).reshape(n, 1), 0.0, state).astype(np.float32)
        action, state = self.session.run(["action", "next_state"], {"obs": obs, "state": state})
        return (action[0] if single else action), state
