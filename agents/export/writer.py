"""Writing a policy object in one of :data:`agents.export.FORMATS`, and recording the episode trace the C
measurements replay."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from . import FORMATS


def is_learned(policy: Any) -> bool:
    """True for a learned agent or a residual policy (the ones with weights, exportable to npz and ONNX)."""
    from ..policy import LearnedAgent
    from ..residual_policy import ResidualPolicy

    return isinstance(policy, LearnedAgent | ResidualPolicy)


def export(policy: Any, name: str, fmt: str, out: str | Path, source: str | Path | None = None,
           airframe: Any = None) -> list[Path]:  # fmt: skip
    """Write ``policy`` as ``fmt`` into ``out`` under ``name``; the files written. ``source`` is the model file a
    learned policy was loaded from (recorded, with its sha256, in the npz config). ``airframe`` (an
    :class:`~quad_attitude_env.airframes.Airframe`): the C header names it and defines its torque scale, the N·m
    of action 1.0 per axis (``QA_TORQUE_SCALE_ROLL/PITCH/YAW``)."""
    if fmt not in FORMATS:
        raise ValueError(f"format must be one of {FORMATS}, got {fmt!r}")
    out = Path(out)
    if fmt == "c":
        from .build import write_sources
        from .c_source import policy_program

        header, source_text = policy_program(policy, name)
        if airframe is not None:
            header = airframe_header(header, airframe)
        return list(write_sources(header, source_text, name, out))
    if not is_learned(policy):
        raise ValueError(f"{name}: format {fmt!r} is for learned policies; a classical controller exports to 'c'")
    if fmt == "npz":
        from . import weights

        return list(weights.save(policy, out, name, source))
    from .onnx_graph import onnx_model
    from .weights import _atomic_write

    model = onnx_model(policy, name)
    path = out / f"{name}.onnx"
    _atomic_write(path, lambda tmp: Path(tmp).write_bytes(model.SerializeToString()))
    return [path]


def airframe_header(header: str, airframe: Any) -> str:
    """``header`` with the airframe's name and torque scale [N·m per unit action] after its opening comment."""
    scale = [float(v) for v in airframe.params.torque_limits]
    block = (f'/* Airframe "{airframe.name}" ({airframe.description or "airframe file"}): action 1.0 commands the '
             f"torque scale [N·m] of each axis at hover thrust, roll {scale[0]:.6g}, pitch {scale[1]:.6g}, "
             f"yaw {scale[2]:.6g}. */\n"
             f'#define QA_AIRFRAME "{airframe.name}"\n'
             + "".join(f"#define QA_TORQUE_SCALE_{axis} {v:.9g}f\n"
                       for axis, v in zip(("ROLL", "PITCH", "YAW"), scale)))  # fmt: skip
    end = header.index("*/") + 3
    return header[:end] + block + header[end:]


class Recording:
    """A policy wrapper that records the observation batches it is given, the actions it returns and the
    ``episode_start`` flags (a trace for replaying through an export)."""

    def __init__(self, policy: Any):
        self.policy, self.obs, self.actions, self.starts = policy, [], [], []

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        action, state = self.policy.predict(observation, state, episode_start, deterministic)
        self.obs.append(np.array(observation, dtype=np.float32))
        self.actions.append(np.array(action, dtype=np.float64).reshape(-1, 3))
        self.starts.append(np.array(episode_start, dtype=bool).reshape(-1))
        return action, state


def trace(
    policy: Any, scenario: str = "default", seed: int = 0, steps: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(observations (T, 19) float32, actions (T, 3)) of ``policy`` flying one episode of ``scenario``."""
    from quad_attitude_env import QuadAttitudeEnv
    from quad_attitude_env.rollout import rollout

    rec = Recording(policy)
    rollout(rec, QuadAttitudeEnv(scenario), seed, record=())
    obs, act = np.concatenate(rec.obs), np.concatenate(rec.actions)
    return (obs, act) if steps is None else (obs[:steps], act[:steps])
