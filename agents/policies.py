"""The learned agents' policy provider (:mod:`quad_attitude_env.providers`): the shipped agents (``ppo``,
``residual``, … in :data:`agents.policy.BUILTIN`, the one list of their names) and saved runs by path, registered
with the evaluation through the ``quad_attitude_env.policies`` entry point in ``pyproject.toml``. Nothing here
imports the evaluation, and nothing heavy is imported until a policy is loaded."""

from __future__ import annotations

import os
from typing import Any

from .policy import BUILTIN, PRETRAINED_DIR


class LearnedPolicies:
    """The shipped agents by name, and any saved agent (run directory, ``.zip``, exported ``.npz``) by path."""

    kind = "learned"
    rank = 10
    pretrained_dir = PRETRAINED_DIR

    def names(self) -> tuple[str, ...]:
        return tuple(BUILTIN)

    def unavailable(self, name: str) -> str | None:
        """Why a shipped agent cannot load here (its model is missing, or it has no plain weights and SB3 is not
        installed), without importing SB3."""
        if self.model_path(name) is None:
            return "no shipped model in agents/pretrained/"
        from quad_attitude_env.extras import missing_modules

        from .loading import SB3_MODULES, reads_sb3_model

        if reads_sb3_model(name) and missing_modules(SB3_MODULES):
            return "no plain weights beside its SB3 model, which needs the [train] extra"
        return None

    def make(self, name: str, env: Any) -> Any:
        return self.load(name)

    def load(self, spec: str) -> Any:
        from .loading import load_agent

        try:
            return load_agent(spec)
        except (FileNotFoundError, KeyError) as exc:
            raise ValueError(f"policy {spec!r}: no saved agent found ({exc})") from exc

    def model_path(self, spec: str) -> str | None:
        """The model file a shipped name or a saved-agent path refers to, if it exists."""
        if spec in BUILTIN:
            path = os.path.join(os.fspath(PRETRAINED_DIR), f"{BUILTIN[spec]}.zip")
            return path if os.path.exists(path) else None
        if os.path.isdir(spec) and os.path.exists(os.path.join(spec, "model.zip")):
            return os.path.abspath(os.path.join(spec, "model.zip"))
        if os.path.isfile(spec):
            return os.path.abspath(spec)
        return None


PROVIDER = LearnedPolicies()
