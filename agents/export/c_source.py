"""Learned policies as C99 (float32, libm only, no allocation), generated from the loaded agent's parameters.

A :class:`~agents.policy.LearnedAgent` (SB3 Gaussian MLP actor, deterministic mean) becomes one :class:`CBlock`
doing what its ``predict`` does: the training-time history features (lagged action, Δ rates, leaky error integral,
fine-resolution errors, past actions; :func:`agents.features.history_features`), ``VecNormalize`` (``clip((x −
mean)/sqrt(var + ε), ±clip)``), the MLP (each output ``b_i + Σ_j W_ij x_j`` summed in ``j`` order, as
:class:`~agents.inference.MlpMeanAction`), the clip to the action bounds and the ``ScaledAction`` factor. An
asymmetric actor's privileged inputs (zero weights: the actor masks them) are left out of the program. A
:class:`~agents.residual_policy.ResidualPolicy` adds its classical base (:func:`controllers.c_source.law_block`) and
the mix ``clip(base + β·clip(residual, ±1), ±1)``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from controllers.c_source import CBlock, c_array, c_float, controller_program, law_block, program
from controllers.laws import law_of

from ..features import FINE_RATE_RATIO
from ..policy import LearnedAgent
from ..residual_policy import ResidualPolicy

TANH = """\
/* tanh in float32: the rational approximation of Eigen's ptanh_float (odd degree-13 numerator, even degree-6
   denominator, input clamped to +-7.9053111; tanh(x) = x below 4e-4). Max |error| vs exact tanh 3.5e-7 over
   [-12, 12] (docs/export.md), at a tenth of the instructions of newlib's tanhf on a Cortex-M4. */
static float qa_tanh(float x) {
    if (fabsf(x) < 4.0e-4f) return x;
    const float c = qa_clip(x, -7.90531110763549805f, 7.90531110763549805f);
    const float x2 = c * c;
    float p = -2.76076847742355e-16f;
    p = p * x2 + 2.00018790482477e-13f;
    p = p * x2 + -8.60467152213735e-11f;
    p = p * x2 + 5.12229709037114e-08f;
    p = p * x2 + 1.48572235717979e-05f;
    p = p * x2 + 6.37261928875436e-04f;
    p = p * x2 + 4.89352455891786e-03f;
    float q = 1.19825839466702e-06f;
    q = q * x2 + 1.18534705686654e-04f;
    q = q * x2 + 2.26843463243900e-03f;
    q = q * x2 + 4.89352518554385e-03f;
    return c * p / q;
}
"""
"""The C tanh of the exported networks and fine features."""
TANH_MAX_ERROR = 3.5e-7
"""Max |qa_tanh(x) − tanh(x)| over [−12, 12], measured (float32 evaluation, see tests/test_export.py)."""

BLOCK = 16
"""Outputs computed together in registers by a generated layer (the MLP's inner loop keeps them in FPU registers)."""


def _layer_function(name: str, n_in: int, n_out: int, weights: str, bias: str, activation: str) -> str:
    """``static void name(const float *x, float *y)``: y = act(b + W x), W stored input-major; outputs in blocks of
    :data:`BLOCK` accumulators, each output summed over the inputs in order."""
    blocks, code = [], []
    i0 = 0
    while i0 < n_out:
        width = min(BLOCK, n_out - i0)
        blocks.append((i0, width))
        i0 += width
    act = {"Identity": "{v}", "Tanh": "qa_tanh({v})", "ReLU": "({v} > 0.0f ? {v} : 0.0f)"}[activation]
    def rows(items: list[str], sep: str, indent: str) -> str:
        return f"{sep.rstrip()}\n{indent}".join(sep.join(items[k : k + 4]) for k in range(0, len(items), 4))

    for i0, width in blocks:
        acc = [f"a{k}" for k in range(width)]
        decl = rows([f"{a} = {bias}[{i0 + k}]" for k, a in enumerate(acc)], ", ", "              ")
        body = rows([f"{a} += w[{k}] * xj;" for k, a in enumerate(acc)], " ", "            ")
        stores = rows([f"y[{i0 + k}] = {act.format(v=a)};" for k, a in enumerate(acc)], " ", "        ")
        code.append(
            f"""    {{
        float {decl};
        const float *w = &{weights}[0][{i0}];
        for (int j = 0; j < {n_in}; ++j, w += {n_out}) {{
            const float xj = x[j];
            {body}
        }}
        {stores}
    }}"""
        )
    return f"static void {name}(const float *x, float *y) {{\n" + "\n".join(code) + "\n}\n"


def _history_features(agent: LearnedAgent, p: str, col: int) -> tuple[list[str], list[str], list[str], int]:
    """The C of a training-time ``HistoryFeatures``: (constants, state members, feature lines, the next free
    column of ``x``); nothing without one."""
    consts: list[str] = []
    state: list[str] = []
    feats: list[str] = []
    if agent.history_alpha is None:
        return consts, state, feats, col
    alpha, lam, fs, k = agent.history_alpha, agent.integral_lambda, agent.fine_scale, agent.action_history
    consts.append(f"static const float {p}_ALPHA = {c_float(alpha)};\n")
    state += ["    float rates[3];\n", "    float lpf[3];\n"]
    feats.append("    for (int j = 0; j < 3; ++j) {")
    feats.append("        const float r = obs[QA_RATES + j], a = obs[QA_PREV_ACTION + j];")
    feats.append("        const float last = fresh ? r : s->rates[j];")
    feats.append(f"        const float lpf = fresh ? a : s->lpf[j] + {p}_ALPHA * (a - s->lpf[j]);")
    if agent.delta_rates:
        feats.append(f"        x[{col} + j] = r - last;")
        col += 3
    feats.append(f"        x[{col} + j] = lpf;")
    feats.append("        s->rates[j] = r;\n        s->lpf[j] = lpf;\n    }")
    col += 3
    if lam is not None:
        consts.append(f"static const float {p}_LAMBDA = {c_float(lam)};\n")
        consts.append(f"static const float {p}_ONE_MINUS_LAMBDA = {c_float(1.0 - lam)};\n")
        state.append("    float z[3];\n")
        feats.append("    for (int j = 0; j < 3; ++j) {")
        feats.append(
            f"        s->z[j] = (fresh ? 0.0f : {p}_LAMBDA * s->z[j])"
            f" + {p}_ONE_MINUS_LAMBDA * obs[QA_ANGLE_ERROR + j];"
        )
        feats.append(f"        x[{col} + j] = s->z[j];\n    }}")
        col += 3
    if fs is not None:
        col = _fine_features(consts, feats, p, fs, lam is not None, col)
    if k:
        state.append(f"    float past[{3 * k}];\n")
        feats.append(f"    for (int m = 0; m < {3 * k}; ++m) {{")
        feats.append(f"        x[{col} + m] = fresh ? obs[QA_PREV_ACTION + m % 3] : s->past[m];\n    }}")
        feats.append(f"    for (int m = {3 * k - 1}; m >= 3; --m) s->past[m] = x[{col} + m - 3];")
        feats.append("    for (int j = 0; j < 3; ++j) s->past[j] = obs[QA_PREV_ACTION + j];")
        col += 3 * k
    return consts, state, feats, col


def _fine_features(consts: list[str], feats: list[str], p: str, fs: float, integral: bool, col: int) -> int:
    """The fine-resolution error features (tanh of the errors over ``fs``) appended; the next free column."""
    consts.append(f"static const float {p}_FINE = {c_float(fs)};\n")
    consts.append(f"static const float {p}_FINE_RATE = {c_float(FINE_RATE_RATIO * fs)};\n")
    feats.append("    for (int j = 0; j < 3; ++j) {")
    feats.append(f"        x[{col} + j] = qa_tanh(obs[QA_ANGLE_ERROR + j] / {p}_FINE);")
    feats.append(f"        x[{col + 3} + j] = qa_tanh((obs[QA_REF_RATES + j] - obs[QA_RATES + j]) / {p}_FINE_RATE);")
    if integral:
        feats.append(f"        x[{col + 6} + j] = qa_tanh(s->z[j] / {p}_FINE);")
    feats.append("    }")
    return col + (9 if integral else 6)


def _actor_layers(agent: LearnedAgent, n_feat: int) -> list:
    """The MLP's layers as the program computes them: the privileged inputs (masked from the actor, zero weights)
    left out. ``ValueError`` if the features do not give the network's inputs or a privileged weight is not 0."""
    net = agent.mean_action
    if n_feat + agent.privileged_dims != net.obs_dim:
        raise ValueError(
            f"{agent!r}: the features give {n_feat + agent.privileged_dims} inputs but the network takes {net.obs_dim}"
        )
    layers = list(net._layers)
    if agent.privileged_dims:  # the actor masks them: their weights are zero, so they are left out of the program
        if np.any(layers[0][0][n_feat:]):
            raise ValueError(f"{agent!r}: the privileged inputs have nonzero weights; the actor must not read them")
        layers[0] = (layers[0][0][:n_feat], *layers[0][1:])
    return layers


def _normalization(agent: LearnedAgent, p: str, n_in: int, consts: list[str]) -> str:
    """The ``VecNormalize`` line of the program (its constants appended), or "" without statistics."""
    if agent.obs_mean is None:
        return ""
    consts.append(c_array(f"{p}_OBS_MEAN", agent.obs_mean[:n_in]))
    consts.append(c_array(f"{p}_OBS_STD", agent.obs_std[:n_in]))  # sqrt(var + epsilon), in float64
    consts.append(f"static const float {p}_CLIP_OBS = {c_float(agent.clip_obs)};\n")
    return (
        f"    for (int m = 0; m < {n_in}; ++m) "
        f"x[m] = qa_clip((x[m] - {p}_OBS_MEAN[m]) / {p}_OBS_STD[m], -{p}_CLIP_OBS, {p}_CLIP_OBS);\n"
    )


def _network(layers: list, prefix: str, p: str, consts: list[str]) -> tuple[list[str], list[str], str]:
    """The layers' functions and calls (weights appended to ``consts``) and the name of the output buffer."""
    fns, calls = [], []
    for i, (wt, b, activation) in enumerate(layers):
        consts.append(c_array(f"{p}_W{i}", wt))
        consts.append(c_array(f"{p}_B{i}", b))
        d_in, d_out = wt.shape
        fns.append(_layer_function(f"{prefix}_layer{i}", d_in, d_out, f"{p}_W{i}", f"{p}_B{i}", activation))
        src, dst = ("x", "h0") if i == 0 else (f"h{(i - 1) % 2}", f"h{i % 2}")
        calls.append(f"    {prefix}_layer{i}({src}, {dst});")
    return fns, calls, f"h{(len(layers) - 1) % 2}"


def _output(agent: LearnedAgent, p: str, out: str, consts: list[str]) -> tuple[str, str, str]:
    """(squash lines, the bounded value, the final action line) of the action stage (constants appended)."""
    net = agent.mean_action
    squash, out_value = "", f"{out}[j]"
    if net.squash:  # SAC/TQC: tanh, then [-1, 1] onto the action bounds
        squash = (
            f"        const float t = qa_tanh({out}[j]);\n"
            f"        const float m = {p}_ACT_LOW[j] + 0.5f * (t + 1.0f) * ({p}_ACT_HIGH[j] - {p}_ACT_LOW[j]);\n"
        )
        out_value = "m"
    consts.append(c_array(f"{p}_ACT_LOW", net.low))
    consts.append(c_array(f"{p}_ACT_HIGH", net.high))
    if agent.action_scale is None:
        return squash, out_value, "        action[j] = qa_clip(u, -1.0f, 1.0f);"
    consts.append(c_array(f"{p}_ACTION_SCALE", np.broadcast_to(agent.action_scale, (3,))))
    final = f"        action[j] = qa_clip({p}_ACTION_SCALE[j] * qa_clip(u, -1.0f, 1.0f), -1.0f, 1.0f);"
    return squash, out_value, final


def _agent_description(agent: LearnedAgent, prefix: str, dims: str, layers: list) -> list[str]:
    net = agent.mean_action
    n_params = sum(wt.size + b.size for wt, b, _ in layers)
    return [
        f"{prefix}: MLP {dims} ({n_params} parameters), activations "
        f"{[a for _, _, a in net._layers]}{', tanh-squashed' if net.squash else ''}",
        f"  history alpha {agent.history_alpha!r}, lambda {agent.integral_lambda!r}, fine scale "
        f"{agent.fine_scale!r}, delta rates {agent.delta_rates}, past actions {agent.action_history}, "
        f"privileged inputs left out {agent.privileged_dims}",
        f"  VecNormalize {'on' if agent.obs_mean is not None else 'off'} (clip {agent.clip_obs}), action scale "
        f"{None if agent.action_scale is None else list(np.broadcast_to(agent.action_scale, (3,)))}",
    ]


def agent_block(agent: LearnedAgent, prefix: str = "agent", obs_width: int = 19) -> CBlock:
    """The :class:`CBlock` of a learned agent: ``<prefix>_step(state, fresh, obs, action)`` where ``obs`` has
    ``obs_width`` entries (the env's 19, or 22 with a residual's base action appended)."""
    net = agent.mean_action
    if net is None:
        raise ValueError(f"{agent!r}: no MLP mean action to export (an SB3 Gaussian MlpPolicy is needed)")
    p = prefix.upper()
    consts, state, feats, n_in = _history_features(agent, p, obs_width)
    layers = _actor_layers(agent, n_in)
    norm = _normalization(agent, p, n_in, consts)
    fns, calls, out = _network(layers, prefix, p, consts)
    squash, out_value, final = _output(agent, p, out, consts)
    dims = " -> ".join(map(str, (n_in, *net.dims[1:])))
    fn = f"""\
/* Learned policy: features, normalization, MLP {dims}, action bounds and scale. */
static void {prefix}_step({prefix}_state_t *s, int fresh, const float *obs, float action[3]) {{
    float x[{n_in}];
    float h0[{max(net.dims)}], h1[{max(net.dims)}];
    (void)s;
    (void)fresh;
    for (int m = 0; m < {obs_width}; ++m) x[m] = obs[m];
{chr(10).join(feats)}
{norm}{chr(10).join(calls)}
    (void)h1;
    for (int j = 0; j < 3; ++j) {{
{squash}        const float u = qa_clip({out_value}, {p}_ACT_LOW[j], {p}_ACT_HIGH[j]);
{final}
    }}
}}
"""
    desc = _agent_description(agent, prefix, dims, layers)
    return CBlock(prefix, "".join(consts), "".join(state), "".join(fns) + fn, desc, helpers=TANH)


def policy_program(policy: Any, name: str) -> tuple[str, str]:
    """(header, source) of any exportable policy object: a classical controller, a learned agent or a residual."""
    if law_of(policy) is not None:
        return controller_program(policy, name)
    if isinstance(policy, LearnedAgent):
        if type(policy) is not LearnedAgent:
            raise ValueError(f"{policy!r}: only memoryless-network agents export (no recurrent policies)")
        block = agent_block(policy, "agent")
        return program(name, [block], "    agent_step(&st->agent, fresh, obs, action);\n")
    if isinstance(policy, ResidualPolicy):
        if not isinstance(policy.agent, LearnedAgent) or type(policy.agent) is not LearnedAgent:
            raise ValueError(f"{policy!r}: the residual's agent must be a memoryless-network LearnedAgent")
        base = law_block(policy.base, "base")
        width = 22 if policy.include_base_action else 19
        agent = agent_block(policy.agent, "agent", obs_width=width)
        body = """\
    float base[3], aug[22], res[3];
    base_step(&st->base, fresh, obs, base);
    for (int m = 0; m < QA_OBS_DIM; ++m) aug[m] = obs[m];
    for (int j = 0; j < 3; ++j) aug[QA_OBS_DIM + j] = base[j];
    agent_step(&st->agent, fresh, aug, res);
    for (int j = 0; j < 3; ++j) {
        action[j] = qa_clip(base[j] + RESIDUAL_BETA * qa_clip(res[j], -1.0f, 1.0f), -1.0f, 1.0f);
    }
"""
        base.constants += f"static const float RESIDUAL_BETA = {c_float(policy.beta)};\n"
        return program(name, [base, agent], body, [f"residual: beta {policy.beta}, base action observed {width == 22}"])
    raise TypeError(f"no C export for {type(policy).__name__}")
