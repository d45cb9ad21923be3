"""Every result number in the README and the docs pages is generated from a committed snapshot of a result file.

    .venv/bin/python scripts/docs_numbers.py --snapshot results/default   # after the command that writes it
    .venv/bin/python scripts/docs_numbers.py --write                      # re-render every marker
    .venv/bin/python scripts/docs_numbers.py --check                      # exit 1 listing every mismatch

``results/`` is not committed, so the files the pages quote are: ``docs/results/<name>/<file>`` is the part of
``results/<name>/<file>`` that the pages quote (the keys their markers read, nothing else, plus a ``_snapshot``
entry naming the command that wrote the file; a file holding a list of rows is kept whole, under ``_rows``),
written by ``--snapshot results/<name>``. Every snapshot is made by a documented command: a ```bash block of the
pages runs the command that writes ``results/<name>`` and then ``--snapshot results/<name>``
(``tests/test_doc_numbers.py``).

Markers are HTML comments, invisible on GitHub and in the mkdocs site:

``<!-- value FILE EXPR [FORMAT] -->0.383°<!-- /value -->``
    one number in prose or in a table cell. ``FILE`` is a snapshot under ``docs/results/``
    (``default/summary.json``). ``EXPR`` is a ``PATH``, ``FN(PATH)``, a number, or ``EXPR/EXPR`` (a ratio, or a
    unit change: ``PATH/1000``). A ``PATH`` is dotted keys (``summary.per_policy.pid.rmse_mean_deg.mean``; a key
    holding dots, ``rotor_loss=0.7``, is matched whole; no ``/``); ``*`` is every key or element, ``{a,b}`` the
    keys ``a`` and ``b``, ``policy=pid`` (on a list) the elements whose ``policy`` is ``pid`` (``policy=pid|indi``
    either, ``policy=pid,scenario=hard`` both), a number an index.
    ``FN`` aggregates what a wildcard or a selector of several elements selects (lists flattened): ``min``,
    ``max``, ``mean``, ``sum`` (``true`` counts 1), ``count``, ``range`` (rendered ``lo–hi``). Quote a token
    holding spaces (``"cells.+20 ms.mean"``).
    ``FORMAT`` is a Python format spec followed by a unit, ``_`` standing for a space: ``.3f°``, ``.1f_ms``,
    ``.2f×``, ``.0f_%``, ``d``. It is unit-aware: ``ms`` renders a value whose key ends in ``_s`` in
    milliseconds, ``%`` a fraction in per cent. A minus sign renders as ``−``.
``<!-- generated FILE VIEW [KEY=VALUE ...] -->`` … ``<!-- /generated -->``
    a table, the markers on lines of their own, rendered from a snapshot by a view of :data:`VIEWS`
    (``leaderboard``, ``tradeoff``, ``margins``, ``means``, ``operating_point``, and an export's ``parity`` and
    ``measure``; each names the keys it reads).
``<!-- input -->2.5 ms<!-- /input -->``
    a parameter or input that reads like a result, or a whole table of them (on lines of their own); exempt from
    the scan below. Numbers quoted from the source document are inputs too.
``<!-- record: measured at or before commit H (DATE …); result files not kept -->`` … ``<!-- /record -->``
    a historical measurement whose result files no longer exist; exempt, and its numbers counted (``--report``).

``--check`` also scans every page outside these spans, fenced blocks, inline code and link targets for numbers
that look like results: a decimal number (``0.383``, not ``30``) followed by a unit (°, ms, µs, s, ×, x, %, N·m,
dB, rad/s) or inside a ``[lo, hi]`` interval, and any decimal in a table row. Inputs are not flagged: integers
("30 ms rotor lag", "k = 3", "seeds 10000+"), and a decimal right after ``=``, ``×``, ``±``, ``≤``, ``≥``,
``<`` or ``>`` ("inertia ×0.7", "≤ 0.005 rad"); any other input is wrapped in an ``input`` span. It reports the
count per page; ``tests/test_doc_numbers.py`` requires zero on the pages converted so far.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import shlex
import sys
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
SNAPSHOTS = "docs/results"

VALUE = re.compile(r"<!-- value (?P<spec>[^>]*?) -->(?P<text>[^<]*)<!-- /value -->")
BLOCK = re.compile(r"<!-- generated (?P<spec>[^>]*?) -->\n(?P<body>.*?)<!-- /generated -->", re.S)
RECORD = re.compile(r"<!-- record: (?P<why>[^>]*?) -->(?P<body>.*?)<!-- /record -->", re.S)
INPUT = re.compile(r"<!-- input -->(?P<text>.*?)<!-- /input -->", re.S)
EXPR = re.compile(r"^(?:(?P<fn>min|max|mean|sum|count|range)\((?P<inner>.*)\)|(?P<path>.*))$")
FORMAT = re.compile(r"^(?P<spec>[+ ]?\d*(?:\.\d+)?[dfeg%]?)(?P<unit>.*)$")


def pages(root: Path = ROOT) -> list[Path]:
    """README.md and every docs page, in every folder."""
    return [root / "README.md", *sorted((root / "docs").rglob("*.md"))]


# ---- paths ------------------------------------------------------------------------------------------------------


def _steps(node: Any, tokens: list[str], i: int) -> Iterable[tuple[Any, str, int]]:
    """``(child, key, next token index)`` for the children of ``node`` that ``tokens[i:]`` starts with."""
    tok = tokens[i]
    if isinstance(node, dict):
        if tok == "*":
            yield from ((v, k, i + 1) for k, v in node.items())
            return
        if tok.startswith("{") and tok.endswith("}"):
            yield from ((node[k], k, i + 1) for k in tok[1:-1].split(",") if k in node)
            return
        for j in range(len(tokens), i, -1):  # the longest key: "rotor_loss=0.7" is one key
            key = ".".join(tokens[i:j])
            if key in node:
                yield node[key], key, j
                return
        raise KeyError(tok)
    if isinstance(node, list):
        if tok == "*":
            yield from ((v, str(n), i + 1) for n, v in enumerate(node))
        elif tok.lstrip("-").isdigit():
            yield node[int(tok)], tok, i + 1
        elif "=" in tok:  # policy=pid, policy=pid|indi, policy=pid,scenario=hard: every element that matches
            conditions = [(k, set(v.split("|"))) for k, v in (c.split("=", 1) for c in tok.split(","))]
            found = [x for x in node if isinstance(x, dict) and all(str(x.get(k)) in vs for k, vs in conditions)]
            if not found:
                raise KeyError(tok)
            yield from ((x, tok, i + 1) for x in found)
        else:
            raise KeyError(tok)
        return
    raise KeyError(tok)


def select(data: Any, path: str) -> list[tuple[Any, str]]:
    """``(value, last key)`` of every value ``path`` selects (one, without a wildcard)."""
    tokens = path.split(".") if path else []
    out: list[tuple[Any, str]] = []

    def walk(node: Any, i: int, key: str) -> None:
        if i == len(tokens):
            out.append((node, key))
            return
        for child, k, j in _steps(node, tokens, i):
            walk(child, j, k)

    walk(data, 0, "")
    return out


def project(data: Any, path: str, into: dict[str, Any]) -> None:
    """Copy the part of ``data`` that ``path`` reads into ``into`` (dicts filtered by key, lists kept whole)."""
    tokens = path.split(".") if path else []

    def walk(node: Any, out: dict[str, Any], i: int) -> None:
        if not isinstance(node, dict) or i == len(tokens):
            raise AssertionError  # handled by the caller
        for child, k, j in _steps(node, tokens, i):
            if j == len(tokens) or not isinstance(child, dict):
                out[k] = child
            else:
                walk(child, out.setdefault(k, {}), j)

    walk(data, into, 0)


# ---- values -----------------------------------------------------------------------------------------------------


def _number(x: Any, fmt: str, key: str, with_unit: bool = True) -> str:
    m = FORMAT.match(fmt)
    spec, unit = m["spec"] or "g", m["unit"].replace("_", " ")
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    if isinstance(x, bool):
        x = int(x)
    if unit.strip() == "ms" and key.endswith("_s"):
        x = 1e3 * x
    if unit.strip() == "%" and not spec.endswith("%"):
        x = 100 * x
    if spec.endswith("d"):
        x = int(round(x))
    return format(x, spec).replace("-", "−") + (unit if with_unit else "")


def _unit(fmt: str) -> str:
    return FORMAT.match(fmt)["unit"].replace("_", " ")


def evaluate(data: Any, expr: str) -> tuple[Any, str, bool]:
    """``(value, last key, is a range)`` of an ``EXPR``; a range's value is ``(lo, hi)``."""
    depth, cut = 0, None
    for n, ch in enumerate(expr):
        depth += {"(": 1, ")": -1}.get(ch, 0)
        if ch == "/" and depth == 0:
            cut = n
            break
    if cut is not None:
        a, _, _ = evaluate(data, expr[:cut])
        b, _, _ = evaluate(data, expr[cut + 1 :])
        return a / b, "", False
    if re.fullmatch(r"\d+(\.\d+)?", expr):
        return float(expr), "", False  # a constant: a unit change, as in bytes/1000
    m = EXPR.match(expr)
    if m["path"] is not None:
        found = select(data, m["path"])
        if len(found) != 1:
            raise ValueError(f"{expr} selects {len(found)} values: aggregate them with min/max/mean/sum/count/range")
        return found[0][0], found[0][1], False
    found = select(data, m["inner"])
    values = [v for v, _ in found]
    key = found[0][1] if found else ""
    flat: list[float] = []
    for v in values:
        flat.extend(v if isinstance(v, list) else [v])
    if m["fn"] == "count":
        return len(flat), "", False
    nums = [float(v) for v in flat if v is not None]
    if m["fn"] == "range":
        return (min(nums), max(nums)), key, True
    return {"min": min, "max": max, "sum": sum, "mean": lambda v: sum(v) / len(v)}[m["fn"]](nums), key, False


def render_value(spec: str, load: Callable[[str], Any]) -> str:
    """The text of a ``value`` marker."""
    words = shlex.split(spec)
    file, expr, fmt = words[0], words[1], (words[2] if len(words) > 2 else "g")
    value, key, is_range = evaluate(load(file), expr)
    if is_range:
        lo, hi = _number(value[0], fmt, key, False), _number(value[1], fmt, key)
        return hi if lo + _unit(fmt) == hi else f"{lo}–{hi}"
    return _number(value, fmt, key)


def value_reads(spec: str) -> list[tuple[str, str]]:
    words = shlex.split(spec)
    file, expr = words[0], words[1]
    parts, depth, start = [], 0, 0
    for n, ch in enumerate(expr + "/"):
        depth += {"(": 1, ")": -1}.get(ch, 0)
        if ch == "/" and depth == 0:
            parts.append(expr[start:n])
            start = n + 1
    parts = [p for p in parts if not re.fullmatch(r"\d+(\.\d+)?", p)]
    return [(file, EXPR.match(p)["inner"] or EXPR.match(p)["path"]) for p in parts]


# ---- views ------------------------------------------------------------------------------------------------------


def _policies(args: dict[str, str], names: Iterable[str]) -> list[str]:
    keep = args.get("policies")
    return list(names) if not keep else [n for n in keep.split(",") if n in set(names)]


def view_leaderboard(file: str, args: dict[str, str], load: Callable[[str], Any]) -> str:
    """A robustness or stress suite's leaderboard (``robustness.json``), as its ``robustness.md`` prints it;
    ``policies=a,b`` keeps those rows."""
    from quad_attitude_env.evaluation.robustness import leaderboard_markdown

    agg = load(file)
    keep = set(_policies(args, [e["policy"] for e in agg["leaderboard"]]))
    rows = [e for e in agg["leaderboard"] if e["policy"] in keep]
    return leaderboard_markdown({"reference": agg["reference"], "cells": agg["cells"], "leaderboard": rows})


def reads_leaderboard(file: str, args: dict[str, str], data: Any) -> list[tuple[str, str]]:
    return [(file, "reference"), (file, "leaderboard"), (file, f"cells.*.{data['reference']}.n")]


def view_tradeoff(file: str, args: dict[str, str], load: Callable[[str], Any]) -> str:
    """The delay trade-off table of ``tradeoff.json``, as its ``tradeoff.md`` prints it (``shipped=a,b`` marks
    those policies with ``*``; ``recipes=no`` leaves the training-seed studies out)."""
    from quad_attitude_env.evaluation.tradeoff import markdown

    result = dict(load(file))
    if args.get("recipes") == "no":
        result["recipes"] = {}
    result.setdefault("recipes", {})
    for row in [*result["policies"].values(), *(r for a in result["recipes"].values() for r in a["runs"].values())]:
        row.setdefault("why_not", [])
    shipped = args.get("shipped", "").split(",")
    lines = markdown(result, shipped).splitlines()
    return "\n".join(line for line in lines if line.startswith("|"))


_ROW = ("cells.*.rmse_deg", "cells.*.crashed", "cells.nominal.effort", "ratio", "hard_crashes", "delay_margin_s",
        "measured_delay_margin_s", "dominates", "dominates_linear")  # fmt: skip
_RECIPE = ("cells", "seeds", "dominating_seeds", "dominating_seeds_linear", "delay_margin_s_iqm",
           "measured_delay_margin_s_iqm", "effort_iqm", "hard_crashes")  # fmt: skip


def reads_tradeoff(file: str, args: dict[str, str], data: Any) -> list[tuple[str, str]]:
    out = [(file, "reference"), (file, "scenario"), (file, "seeds")]
    out += [(file, f"policies.*.{k}") for k in _ROW]
    if args.get("recipes") != "no" and data.get("recipes"):
        out += [(file, f"recipes.*.{k}") for k in _RECIPE]
        out += [(file, f"recipes.*.runs.*.{k}") for k in _ROW]
    return out


def view_margins(file: str, args: dict[str, str], load: Callable[[str], Any]) -> str:
    """Both margin methods, worst axis, with the delay tolerance (``margins.json``), as the second table of
    ``margins.md``; ``rmse=FILE`` takes the nominal RMSE from that ``summary.json``; ``policies=a,b`` keeps rows."""
    from quad_attitude_env.evaluation.margin_figures import tolerance_table

    margins = load(file)
    per = load(args["rmse"])["summary"]["per_policy"] if "rmse" in args else {}
    rmse = {name: s["rmse_mean_deg"]["mean"] for name, s in per.items()}
    return "\n".join(tolerance_table(margins, rmse, _policies(args, margins["empirical"])))


def reads_margins(file: str, args: dict[str, str], data: Any) -> list[tuple[str, str]]:
    names = "{" + ",".join(_policies(args, data["empirical"])) + "}"
    out = [(file, f"empirical.{names}.worst.delay_margin_s"), (file, f"worst.{names}.delay_margin_s")]
    out += [(file, f"empirical.{names}.delay_tolerance.{k}") for k in ("censored", "stable_s", "tolerance_s")]
    if "rmse" in args:
        out.append((args["rmse"], f"summary.per_policy.{names}.rmse_mean_deg.mean"))
    return out


def view_means(file: str, args: dict[str, str], load: Callable[[str], Any]) -> str:
    """Mean [95 % CI] of ``metrics=a,b`` per policy (rows) from an evaluation's ``summary.json``, with its
    ``termination_rate`` as crashes of n; ``policies=a,b`` keeps rows."""
    per = load(file)["summary"]["per_policy"]
    metrics = args.get("metrics", "rmse_mean_deg").split(",")
    lines = ["| policy | " + " | ".join(f"{m} [95 % CI]" for m in metrics) + " | crashes |",
             "|---|" + "---|" * (len(metrics) + 1)]  # fmt: skip
    for name in _policies(args, per):
        cells = []
        for m in metrics:
            s = per[name][m]
            cells.append(f"{_fmt(s['mean'])} [{_fmt(s['mean_ci'][0])}, {_fmt(s['mean_ci'][1])}]")
        n = per[name]["rmse_mean_deg"]["n"]
        crashes = round(per[name]["termination_rate"] * n)
        lines.append(f"| `{name}` | " + " | ".join(cells) + f" | {crashes}/{n} |")
    return "\n".join(lines)


def reads_means(file: str, args: dict[str, str], data: Any) -> list[tuple[str, str]]:
    names = "{" + ",".join(_policies(args, data["summary"]["per_policy"])) + "}"
    metrics = args.get("metrics", "rmse_mean_deg").split(",")
    out = [(file, f"summary.per_policy.{names}.{m}.{k}") for m in metrics for k in ("mean", "mean_ci")]
    return out + [(file, f"summary.per_policy.{names}.rmse_mean_deg.n"),
                  (file, f"summary.per_policy.{names}.termination_rate")]  # fmt: skip


def view_operating_point(file: str, args: dict[str, str], load: Callable[[str], Any]) -> str:
    """PPN-PI at its operating point (``summary.json``), as the section of that name in ``summary.md`` prints it."""
    from quad_attitude_env.evaluation.reports import operating_point_table

    operating = load(file)["summary"]["stability_margins"]["operating_point"]
    return "\n".join(operating_point_table(operating, _policies(args, operating)))


def reads_operating_point(file: str, args: dict[str, str], data: Any) -> list[tuple[str, str]]:
    return [(file, "summary.stability_margins.operating_point")]


def _rows(args: dict[str, str], rows: list[dict]) -> list[dict]:
    keep = set(_policies(args, [r["policy"] for r in rows]))
    return [r for r in rows if r["policy"] in keep]


def view_parity(file: str, args: dict[str, str], load: Callable[[str], Any]) -> str:
    """The C-vs-Python parity table of an export's ``parity.json`` (a list of rows), as ``--verify`` prints it;
    ``policies=a,b`` keeps those rows."""
    from agents.commands.export import parity_markdown

    return parity_markdown(_rows(args, load(file)))


def reads_parity(file: str, args: dict[str, str], data: Any) -> list[tuple[str, str]]:
    from agents.commands.export import PARITY_KEYS

    return [(file, f"*.{k}") for k in PARITY_KEYS]


def view_measure(file: str, args: dict[str, str], load: Callable[[str], Any]) -> str:
    """The Cortex-M4F size and instruction table of an export's ``measure.json`` (a list of rows), as
    ``--measure`` prints it; ``policies=a,b`` keeps those rows."""
    from agents.commands.export import measure_markdown

    return measure_markdown(_rows(args, load(file)))


def reads_measure(file: str, args: dict[str, str], data: Any) -> list[tuple[str, str]]:
    from agents.commands.export import MEASURE_KEYS

    return [(file, f"*.{k}") for k in MEASURE_KEYS]


def _fmt(x: float) -> str:
    return "—" if x is None or not math.isfinite(x) else (f"{x:.3g}" if abs(x) >= 10 else f"{x:.3f}")


VIEWS: dict[str, tuple[Callable[..., str], Callable[..., list[tuple[str, str]]]]] = {
    "leaderboard": (view_leaderboard, reads_leaderboard),
    "tradeoff": (view_tradeoff, reads_tradeoff),
    "margins": (view_margins, reads_margins),
    "means": (view_means, reads_means),
    "operating_point": (view_operating_point, reads_operating_point),
    "parity": (view_parity, reads_parity),
    "measure": (view_measure, reads_measure),
}
"""View name → (render, the paths it reads). Each renders a Markdown table from one snapshot file."""


def _block_spec(spec: str) -> tuple[str, str, dict[str, str]]:
    words = shlex.split(spec)
    return words[0], words[1], dict(w.split("=", 1) for w in words[2:])


def render_block(spec: str, load: Callable[[str], Any]) -> str:
    file, view, args = _block_spec(spec)
    if view not in VIEWS:
        raise ValueError(f"unknown view {view!r} (views: {', '.join(VIEWS)})")
    return VIEWS[view][0](file, args, load)


# ---- pages ------------------------------------------------------------------------------------------------------


class Snapshots:
    """The snapshot files under ``root/docs/results``, read once each."""

    def __init__(self, root: Path = ROOT) -> None:
        self.root, self.cache = root, {}

    def __call__(self, file: str) -> Any:
        if file not in self.cache:
            path = self.root / SNAPSHOTS / file
            if not path.exists():
                raise FileNotFoundError(f"no snapshot {path.relative_to(self.root)}")
            data = json.loads(path.read_text())
            self.cache[file] = data["_rows"] if isinstance(data, dict) and "_rows" in data else data
        return self.cache[file]


def _why(e: Exception) -> str:
    if isinstance(e, KeyError):
        return f"{e} is not in the snapshot: run the command that writes its results/<name>, then --snapshot"
    return f"{type(e).__name__}: {e}"


def _rendered(text: str, load: Callable[[str], Any]) -> tuple[str, list[str]]:
    """``text`` with every marker re-rendered, and the errors of the markers that could not be."""
    errors: list[str] = []

    def block(m: re.Match) -> str:
        try:
            body = render_block(m["spec"], load)
        except Exception as e:  # noqa: BLE001 - reported per marker
            errors.append(f"<!-- generated {m['spec']} -->: {_why(e)}")
            return m[0]
        return f"<!-- generated {m['spec']} -->\n\n{body}\n\n<!-- /generated -->"

    def value(m: re.Match) -> str:
        try:
            txt = render_value(m["spec"], load)
        except Exception as e:  # noqa: BLE001
            errors.append(f"<!-- value {m['spec']} -->: {_why(e)}")
            return m[0]
        return f"<!-- value {m['spec']} -->{txt}<!-- /value -->"

    return VALUE.sub(value, BLOCK.sub(block, text)), errors


def _line(text: str, pos: int) -> int:
    return text.count("\n", 0, pos) + 1


def mismatches(page: Path, load: Callable[[str], Any], root: Path = ROOT) -> list[str]:
    """Every marker of ``page`` whose text differs from its rendering, or that cannot be rendered."""
    text = page.read_text()
    rel = page.relative_to(root)
    out = []
    new, errors = _rendered(text, load)
    out += [f"{rel}: {e}" for e in errors]
    for m in BLOCK.finditer(text):
        try:
            want = render_block(m["spec"], load)
        except Exception:  # noqa: BLE001 - in errors above
            continue
        if m["body"].strip() != want.strip():
            out.append(f"{rel}:{_line(text, m.start())}: table `{m['spec']}` differs from its snapshot")
    for m in VALUE.finditer(text):
        try:
            want = render_value(m["spec"], load)
        except Exception:  # noqa: BLE001
            continue
        if m["text"] != want:
            out.append(f"{rel}:{_line(text, m.start())}: {m['text']!r} should read {want!r} ({m['spec']})")
    return out


RESULTLIKE = re.compile(
    r"(?<![\w.×=±≤≥<>/^])(?<![=×±≤≥<>] )(?P<num>\d+\.\d+)(?![\d.]*\d)(?![eE][−+-]?\d)(?:\s?[–-]\s?\d+(?:\.\d+)?)?"
    r"(?:\s?(?P<unit>°|ms\b|µs\b|s\b|×|x\b|%|N·m|dB\b|rad/s\b))?"
)
INTERVAL = re.compile(r"\[[−+-]?\d+\.\d+, [−+-]?\d+\.\d+\]")


def _mask(text: str) -> str:
    """``text`` with what the hand-typed scan skips blanked (lines kept): markers and their spans, records,
    fenced blocks, inline code, link targets, other HTML comments."""

    def blank(m: re.Match) -> str:
        return re.sub(r"[^\n]", " ", m[0])

    for pattern in (BLOCK, RECORD, VALUE, INPUT, re.compile(r"^([ ]*)```[^\n]*\n.*?^\1```[ ]*$", re.S | re.M),
                    re.compile(r"<!--.*?-->", re.S), re.compile(r"`[^`\n]*`"), re.compile(r"\]\([^)]*\)")):  # fmt: skip
        text = pattern.sub(blank, text)
    return text


def handtyped(text: str) -> list[tuple[int, str]]:
    """``(line, number)`` of every result-looking number outside the exempt spans (see the module docstring)."""
    out = []
    for i, line in enumerate(_mask(text).splitlines(), 1):
        table = line.lstrip().startswith("|")
        for m in RESULTLIKE.finditer(line):
            if m["unit"] or table or INTERVAL.search(line[max(0, m.start() - 2) : m.end() + 30]):
                out.append((i, m[0].strip()))
    return out


def record_numbers(text: str) -> int:
    """How many result-looking numbers sit inside record blocks."""
    n = 0
    for m in RECORD.finditer(text):
        for line in m["body"].splitlines():
            table = line.lstrip().startswith("|")
            n += sum(1 for x in RESULTLIKE.finditer(line) if x["unit"] or table or INTERVAL.search(line))
    return n


def generated_numbers(text: str) -> tuple[int, int]:
    """``(values, tables)``: how many value markers and generated tables a page has."""
    return len(VALUE.findall(text)), len(BLOCK.findall(text))


# ---- snapshots --------------------------------------------------------------------------------------------------


def reads(root: Path = ROOT, full: Callable[[str], Any] | None = None) -> dict[str, list[str]]:
    """Snapshot file → the paths the pages' markers read of it (views asked with the full file, ``full``)."""
    out: dict[str, list[str]] = {}
    for page in pages(root):
        text = page.read_text()
        for m in VALUE.finditer(text):
            for file, path in value_reads(m["spec"]):
                out.setdefault(file, []).append(path)
        for m in BLOCK.finditer(text):
            file, view, args = _block_spec(m["spec"])
            data = full(file) if full else Snapshots(root)(file)
            for f, path in VIEWS[view][1](file, args, data):
                out.setdefault(f, []).append(path)
    return out


def _dump(x: Any, indent: str = "") -> str:
    """JSON with one key per line and every list on one line (small, and readable in a diff)."""
    if isinstance(x, dict) and x:
        inner = indent + " "
        items = [f"{inner}{json.dumps(k, ensure_ascii=False)}: {_dump(v, inner)}" for k, v in x.items()]
        return "{\n" + ",\n".join(items) + "\n" + indent + "}"
    return json.dumps(x, ensure_ascii=False)


def snapshot(results: str, root: Path = ROOT, cwd: Path | None = None) -> list[Path]:
    """Write ``docs/results/<name>/<file>`` (under ``cwd``) for every file of ``results/<name>`` the pages quote:
    only the keys they read, and a ``_snapshot`` entry with the command that wrote the result file."""
    cwd = cwd or Path.cwd()
    src = cwd / results
    name = src.name
    cache: dict[str, Any] = {}

    def full(file: str) -> Any:
        if file not in cache:
            path = cwd / "results" / file if not file.startswith(name + "/") else src / file[len(name) + 1 :]
            cache[file] = json.loads(path.read_text()) if path.exists() else Snapshots(root)(file)
        return cache[file]

    written = []
    for file, paths in sorted(reads(root, full).items()):
        if not file.startswith(name + "/"):
            continue
        data = full(file)
        out: dict[str, Any] = {}
        if isinstance(data, list):  # a table of rows (export's measure.json, parity.json): kept whole
            out["_rows"] = data
        else:
            for path in sorted(set(paths)):
                project(data, path, out)
        conf = data.get("configuration", {}) if isinstance(data, dict) else {}
        out["_snapshot"] = {"of": f"results/{file}", "argv": conf.get("argv"), "git": conf.get("git")}
        dest = cwd / SNAPSHOTS / file
        dest.parent.mkdir(parents=True, exist_ok=True)
        dest.write_text(_dump(out) + "\n")
        written.append(dest)
    if not written:
        raise SystemExit(f"no page quotes a file of {results}")
    return written


# ---- command line -----------------------------------------------------------------------------------------------


def check(root: Path = ROOT) -> tuple[list[str], dict[str, int]]:
    """``(mismatches, hand-typed count per page)``."""
    load = Snapshots(root)
    bad, typed = [], {}
    for page in pages(root):
        bad += mismatches(page, load, root)
        n = len(handtyped(page.read_text()))
        if n:
            typed[str(page.relative_to(root))] = n
    return bad, typed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--write", action="store_true", help="re-render every marker of every page")
    group.add_argument("--check", action="store_true", help="exit 1 if a marker differs from its snapshot")
    group.add_argument("--snapshot", metavar="RESULTS_DIR", help="snapshot the files of RESULTS_DIR the pages quote")
    group.add_argument("--report", action="store_true", help="per page: generated, records, hand-typed numbers")
    args = parser.parse_args(argv)
    if args.snapshot:
        for path in snapshot(args.snapshot):
            print(f"wrote {path}")
        return 0
    if args.write:
        load = Snapshots()
        failed = []
        for page in pages():
            text = page.read_text()
            new, errors = _rendered(text, load)
            failed += [f"{page.relative_to(ROOT)}: {e}" for e in errors]
            if new != text:
                page.write_text(new)
                print(f"rewrote {page.relative_to(ROOT)}")
        print("\n".join(failed), file=sys.stderr)
        return 1 if failed else 0
    if args.report:
        for page in pages():
            text = page.read_text()
            values, tables = generated_numbers(text)
            rec, typed = record_numbers(text), len(handtyped(text))
            if values or tables or rec or typed:
                print(f"{page.relative_to(ROOT)}: {values} values, {tables} tables generated; "
                      f"{rec} numbers in records; {typed} hand-typed")  # fmt: skip
        return 0
    bad, typed = check()
    for line in bad:
        print(line)
    for page, n in typed.items():
        print(f"{page}: {n} hand-typed result-looking numbers")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
