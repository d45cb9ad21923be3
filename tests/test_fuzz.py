"""A short fuzz (``scripts/fuzz.py``): every configuration and action mode, no exception, no non-finite value,
the reward the sum of its terms, no ``nonfinite`` end."""

from __future__ import annotations

import importlib.util
import sys

from script_runs import ROOT, run_script


def _fuzz_module():
    spec = importlib.util.spec_from_file_location("fuzz_script", ROOT / "scripts" / "fuzz.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def test_short_fuzz_of_every_configuration_and_action_mode_is_clean():
    fuzz = _fuzz_module()
    cells = fuzz.fuzz(40_000, num_envs=8)
    assert len(cells) == len(fuzz.CONFIGS) * len(fuzz.ACTION_MODES) >= 14 * 7
    bad = [(c.config, c.mode, c.first_error, c.nonfinite_values, c.reward_mismatches, c.ends) for c in cells
           if not c.clean]  # fmt: skip
    assert bad == []
    assert sum(c.steps for c in cells) >= 40_000
    spun = {c.mode for c in cells if c.ends["spin"]}
    assert {"yaw +1", "yaw -1"} <= spun  # a saturated yaw torque ends as a spin, within a few steps
    text = fuzz.table(cells)
    assert "| all |" in text and "| hard / zero |" in text


def test_fuzz_script_writes_its_table(tmp_path):
    out = tmp_path / "fuzz.md"
    proc = run_script("fuzz.py", "--steps", "3000", "--num-envs", "2", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert out.read_text() == proc.stdout.rstrip("\n") + "\n" and "nonfinite" in proc.stdout
