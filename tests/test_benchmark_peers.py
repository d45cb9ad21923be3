"""scripts/benchmark.py --peers without the optional extra: one line says the section is skipped."""

from __future__ import annotations

import importlib.util
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "benchmark.py"


def _benchmark():
    spec = importlib.util.spec_from_file_location("benchmark_script", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_peers_section_skips_with_one_line_when_the_extra_is_missing(monkeypatch, capsys):
    _benchmark()  # puts the sections' package on the path
    from benchmarks import peers as section

    monkeypatch.setattr(section, "PEER_MODULES", ("no_such_peer_module_a", "no_such_peer_module_b"))
    section.peers(repeats=1, quick=True)
    lines = [line for line in capsys.readouterr().out.splitlines() if line.strip()]
    assert len(lines) == 2 and lines[0].startswith("== 8. peers")
    assert lines[1].startswith("skipped:") and "[peers]" in lines[1]


def test_every_peer_has_a_builder_and_the_extra_lists_both_packages():
    _benchmark()
    from benchmarks import peers as bench

    assert set(bench.PEER_ENV) <= set(bench.PEER_BUILDERS)
    assert {key.split("_")[0] for key in bench.PEER_BUILDERS} == {"self", *bench.PEER_MODULES}
    text = (SCRIPT.parents[1] / "pyproject.toml").read_text()
    assert 'peers = ["l2f>=2.0", "crazyflow>=0.4"]' in text
