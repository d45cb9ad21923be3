"""The classical laws' policy provider (:mod:`quad_attitude_env.providers`): the built-in names of every registered
law (:mod:`controllers.laws`), registered with the evaluation through the ``quad_attitude_env.policies`` entry
point in ``pyproject.toml``. Nothing here imports the evaluation."""

from __future__ import annotations

from typing import Any

from .laws import law_of, policy_presets


class ClassicalPolicies:
    """``pid``, ``ppn_pi_tuned``, …: each registered law's ``policies`` (name → preset), built with
    ``from_env(env, preset)``."""

    kind = "classical"
    rank = 0

    def names(self) -> tuple[str, ...]:
        return tuple(policy_presets())

    def make(self, name: str, env: Any) -> Any:
        law, preset = policy_presets()[name]
        try:
            return law.build(env, preset)
        except (FileNotFoundError, KeyError) as exc:
            raise ValueError(f"policy {name!r} is not available: {exc}") from exc

    def operating_point(self, policy: Any, scenario: Any, seeds) -> dict[str, Any] | None:
        """The law's analysis of its loops in flight (``Law.operating_point``; PPN-PI's), or None."""
        law = law_of(policy)
        if law is None or law.operating_point is None:
            return None
        return law.operating_point(policy, scenario, seeds)


PROVIDER = ClassicalPolicies()
