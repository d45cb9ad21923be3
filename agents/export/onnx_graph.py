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

from controllers.laws import law_of
from controllers.onnx_ops import COL, Graph, State, block
from quad_attitude_env.task import OBS_DIM

from ..features import FINE_RATE_RATIO
from ..policy import LearnedAgent
from ..residual_policy import ResidualPolicy

OPSET = 17
_COL = COL
_Graph, _State, _block = Graph, State, block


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

    g = _Graph()
    obs, state = "obs", "state"
    t = g.cols(obs, _COL["time"], _COL["time"] + 1)
    started = g.cols(state, 0, 1)
    fresh = g.op("Or", g.bin("Equal", started, np.float32(0.0)), g.bin("LessOrEqual", t, np.float32(0.0)))
    st = _State(g, state)
    if isinstance(policy, ResidualPolicy):
        law = law_of(policy.base)
        if law is None or law.onnx_law is None:
            raise TypeError(f"ONNX export: the residual's base {type(policy.base).__name__} has no ONNX form "
                            "(a registered law with an onnx_law has one)")  # fmt: skip
        base = law.onnx_law(g, policy.base, obs, st, fresh)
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
