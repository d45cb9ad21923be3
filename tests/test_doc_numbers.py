"""The numbers the README and the docs pages quote from result files cannot go stale (``scripts/docs_numbers.py``).

- every ``value`` and ``generated`` marker renders, from its committed snapshot in ``docs/results/``, to the text
  the page shows;
- every snapshot is written by a documented command: a ```bash block that writes ``results/<name>`` and then runs
  ``scripts/docs_numbers.py --snapshot results/<name>``; and every snapshot file is one the pages quote;
- no page outside :data:`STILL_TO_CONVERT` has a hand-typed result-looking number (historical ones sit in record
  blocks, inputs that read like results in ``input`` spans); a page on that list still has some, and leaves it
  when it has none. Fast: no rollouts, only the snapshots and the pages are read.
"""

from __future__ import annotations

import importlib.util
import re
import shlex
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("docs_numbers", ROOT / "scripts" / "docs_numbers.py")
dn = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(dn)

STILL_TO_CONVERT: set[str] = set()
"""Pages (by file name, wherever they sit under docs/) that still have hand-typed result numbers: none."""
FENCE = re.compile(r"^(?P<indent>[ ]*)```bash\n(?P<body>.*?)^(?P=indent)```[ ]*$", re.M | re.S)


def test_every_marker_matches_its_snapshot():
    bad, _ = dn.check(ROOT)
    assert not bad, "run `.venv/bin/python scripts/docs_numbers.py --write`, or snapshot again:\n" + "\n".join(bad)


def test_no_hand_typed_result_numbers_outside_the_pages_still_to_convert():
    found, left = [], dict.fromkeys(STILL_TO_CONVERT, 0)
    names = {p.name for p in dn.pages(ROOT)}
    for page in dn.pages(ROOT):
        typed = dn.handtyped(page.read_text())
        if page.name in STILL_TO_CONVERT:
            left[page.name] += len(typed)
            continue
        found += [f"{page.relative_to(ROOT)}:{line}: {number}" for line, number in typed]
    clean = sorted(name for name, n in left.items() if not n)
    assert not found, "generate these from a snapshot, or move them into a record block:\n" + "\n".join(found)
    assert not clean, f"converted: take {clean} off STILL_TO_CONVERT"
    assert not STILL_TO_CONVERT - names, f"no such page: {STILL_TO_CONVERT - names}"


def _commands(body: str) -> list[str]:
    text = re.sub(r"\\\n\s*", " ", body)
    return [c for c in (re.sub(r"(^|\s)#.*$", "", line).strip() for line in text.splitlines()) if c]


def test_every_snapshot_is_written_by_a_documented_command():
    made = set()
    for page in dn.pages(ROOT):
        for m in FENCE.finditer(page.read_text()):
            outs = set()
            for command in _commands(m["body"]):
                words = shlex.split(command)
                for flag in ("--out", "--json"):  # what the command writes: a directory, or a file in one
                    if flag in words:
                        out = words[words.index(flag) + 1]
                        outs.add(out.rstrip("/") if flag == "--out" else str(Path(out).parent))
                if "scripts/docs_numbers.py" in words and "--snapshot" in words:
                    target = words[words.index("--snapshot") + 1].rstrip("/")
                    if target in outs:  # the same block wrote it first
                        made.add(Path(target).name)
    snapshots = ROOT / dn.SNAPSHOTS
    names = {p.name for p in snapshots.iterdir() if p.is_dir()}
    assert names and not names - made, f"snapshots no documented command writes: {sorted(names - made)}"
    quoted = set(dn.reads(ROOT))
    files = {str(p.relative_to(snapshots)) for p in snapshots.rglob("*.json")}
    assert not files - quoted, f"snapshot files no page quotes: {sorted(files - quoted)}"


DATA = {
    "policies": {"pid": {"dm_s": 0.0267, "rmse": [0.3, 0.5]}, "ppo": {"dm_s": 0.0056, "rmse": [0.2, 0.4]}},
    "board": [{"policy": "pid", "cells": ["a", "b"]}, {"policy": "ppo", "cells": []}],
    "cells": {"rotor_loss=0.7": {"mean": -1.25}},
    "rows": [{"policy": "pid", "scenario": "default", "ok": True, "us": 3.9},
             {"policy": "pid", "scenario": "hard", "ok": False, "us": 4.1},
             {"policy": "ppo", "scenario": "hard", "ok": True, "us": 290.0}],  # fmt: skip
}


@pytest.mark.parametrize(
    "expr,fmt,text",
    [
        ("policies.pid.dm_s", ".1f_ms", "26.7 ms"),
        ("policies.pid.dm_s", ".3f", "0.027"),
        ("range(policies.*.dm_s)", ".0f_ms", "6–27 ms"),
        ("range(policies.{pid}.dm_s)", ".0f_ms", "27 ms"),
        ("mean(policies.pid.rmse)", ".2f°", "0.40°"),
        ("count(board.policy=pid.cells)", "d", "2"),
        ("cells.rotor_loss=0.7.mean", ".2f°", "−1.25°"),
        ("policies.ppo.dm_s/policies.pid.dm_s", ".2f×", "0.21×"),
        ("policies.pid.dm_s", ".0f_%", "3 %"),
        ("rows.policy=pid,scenario=hard.us", ".1f", "4.1"),
        ("max(rows.policy=pid.us)", ".1f", "4.1"),
        ("max(rows.policy=pid|ppo.us)", ".0f_µs", "290 µs"),
        ("sum(rows.*.ok)", "d", "2"),
        ("count(rows.ok=True,scenario=hard)", "d", "1"),
    ],
)
def test_value_syntax(expr, fmt, text):
    assert dn.render_value(f"x.json {shlex.quote(expr)} {fmt}", lambda _: DATA) == text


def test_the_scan_flags_results_not_inputs():
    page = "\n".join(
        [
            "The PID scores 0.383° and 4.86 ms; k = 3, a 30 ms rotor lag, seeds 10000+, inertia ×0.7, ≤ 0.005 rad.",
            "| pid | 0.383 | 30 |",
            "`0.5°` in code, <!-- input -->2.5 ms<!-- /input --> an input, version 0.68.1.",
            "<!-- record: measured at commit abc on 2026-01-01; result files not kept -->",
            "It was 0.379° then.",
            "<!-- /record -->",
        ]
    )
    assert [n for _, n in dn.handtyped(page)] == ["0.383°", "4.86 ms", "0.383"]
    assert dn.record_numbers(page) == 1
