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


def export(policy: Any, name: str, fmt: str, out: str | Path, source: str | Path | None = None) -> list[Path]:
    """Write ``policy`` as ``fmt`` into ``out`` under ``name``; the files written. ``source`` is the model file a
    learned policy was loaded from (recorded, with its sha256, in the npz config)."""
    if fmt not in FORMATS:
        raise ValueError(f"format must be one of {FORMATS}, got {fmt!r}")
    out = Path(out)
    if fmt == "c":
        from .build import write_sources
        from .c_source import policy_program

        return list(write_sources(*policy_program(policy, name), name, out))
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
