"""Nothing lost, nothing mixed: a corrupt suite cell, concurrent writers of one ``--out``, a killed training run."""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from script_runs import ROOT, run_script

from quad_attitude_env.evaluation import robustness as S
from quad_attitude_env.evaluation.outputs import LOCK_NAME, OutputInUse, claim
from quad_attitude_env.scenarios import make_scenario

BASE = make_scenario("default", episode_seconds=0.3)
GUST = next(a for a in S.ROBUSTNESS_AXES if a.name == "gust")


def _evaluate_module():
    spec = importlib.util.spec_from_file_location("evaluate_script", ROOT / "scripts" / "evaluate.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


# ---- the suite -----------------------------------------------------------------------------------------------
def test_a_truncated_or_foreign_cell_file_is_rerun(tmp_path):
    done = S.run_suite(["zero"], tmp_path, base=BASE, axes=(GUST,), seeds=(0, 1))
    path = tmp_path / "cells" / "gust=4.json"
    path.write_bytes(path.read_bytes()[:500])  # a copy cut short
    (tmp_path / "cells" / "gust=8.json").write_text("[1, 2]\n")  # valid JSON, not a cell
    again = S.run_suite(["zero"], tmp_path, base=BASE, axes=(GUST,), seeds=(0, 1))
    assert sorted(n for n, c in again.items() if not c["cached"]) == ["gust=4", "gust=8"]
    assert [c["rows"] for c in again.values()] == [c["rows"] for c in done.values()]
    assert json.loads(path.read_text())["rows"] == done["gust=4"]["rows"]  # rewritten whole


def test_an_error_inside_the_suite_is_reported_as_itself(tmp_path, monkeypatch, capsys):
    evaluate = _evaluate_module()

    def broken(*args, **kwargs):
        raise ValueError("cell gust=4 is broken")

    monkeypatch.setattr(S, "run_suite", broken)
    with pytest.raises(SystemExit) as exit_:
        evaluate.main(["--suite", "robustness", "--policies", "zero", "--episodes", "1", "--quiet",
                       "--out", str(tmp_path / "suite")])  # fmt: skip
    assert str(exit_.value) == "evaluate.py: error: cell gust=4 is broken"


# ---- one writer per --out ------------------------------------------------------------------------------------
HOLD = """
import sys, time
from quad_attitude_env.evaluation.outputs import claim
with claim(sys.argv[1], command="holder-of-the-lock"):
    print("held", flush=True)
    time.sleep(60)
"""


def _holder(out: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-c", HOLD, str(out)], env=env, stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_a_second_writer_is_refused_naming_the_holder_and_a_dead_holders_lock_is_taken_over(tmp_path):
    out = tmp_path / "out"
    holder = _holder(out)
    try:
        with pytest.raises(OutputInUse, match=f"pid {holder.pid} .*holder-of-the-lock"):
            with claim(out):
                pass
        proc = run_script("evaluate.py", "--policies", "zero", "--episodes", "1", "--no-plots", "--quiet",
                          "--out", str(out))  # fmt: skip
        assert proc.returncode == 2 and proc.stdout == ""
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and f"in use by pid {holder.pid}" in lines[0], proc.stderr
        assert not (out / "episodes.csv").exists()
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    assert (out / LOCK_NAME).exists()  # left behind by the killed holder: stale
    proc = run_script("evaluate.py", "--policies", "zero", "--episodes", "1", "--no-plots", "--quiet",
                      "--out", str(out))  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert (out / "episodes.csv").exists() and not (out / LOCK_NAME).exists()


@pytest.mark.slow  # ~10-20 s; the refusal itself runs by default in the lock-holder test above
def test_two_evaluations_into_one_out_never_mix(tmp_path):
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    script = str(ROOT / "scripts" / "evaluate.py")

    def start(*policies: str) -> subprocess.Popen:
        return subprocess.Popen([sys.executable, script, "--policies", *policies, "--episodes", "2", "--quiet",
                                 "--out", str(out)], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)  # fmt: skip

    first = start("pid", "pid_nominal")
    deadline = time.time() + 20
    while not (out / LOCK_NAME).exists() and time.time() < deadline and first.poll() is None:
        time.sleep(0.02)
    if first.poll() is not None:
        pytest.skip("the first run ended before the second could start")
    second = start("ppn_pi_tuned", "ppn_pi_nominal")  # while the first one writes
    assert second.wait(timeout=300) == 2, second.stderr.read()
    refused = second.stderr.read()
    assert len(refused.strip().splitlines()) == 1 and f"in use by pid {first.pid}" in refused
    assert first.wait(timeout=300) == 0, first.stderr.read()
    rows = (out / "episodes.csv").read_text().splitlines()[1:]
    assert {row.split(",")[0] for row in rows} == {"pid", "pid_nominal"}
    summary = json.loads((out / "summary.json").read_text())
    assert "ppn_pi_tuned" not in json.dumps(summary)


def test_a_refused_run_leaves_no_empty_out(tmp_path):
    out = tmp_path / "new" / "out"
    proc = run_script("evaluate.py", "--policies", "zero", "--episodes", "1", "--quiet", "--out", str(out),
                      "--disturbances", '{"gust": {"std": "x"}}')  # fmt: skip
    assert proc.returncode == 2 and "gust.std" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "new").exists()
    with pytest.raises(RuntimeError):
        with claim(out):
            raise RuntimeError("failed before writing anything")
    assert not (tmp_path / "new").exists()
    with claim(out):
        (out / "result.txt").write_text("kept")
    assert (out / "result.txt").read_text() == "kept" and not (out / LOCK_NAME).exists()


def test_lock_file_names_this_process(tmp_path):
    with claim(tmp_path, command="my command"):
        info = json.loads((tmp_path / LOCK_NAME).read_text())
        assert info["pid"] == os.getpid() and info["command"] == "my command" and info["host"]
        assert time.strptime(info["started_utc"], "%Y-%m-%dT%H:%M:%SZ")


# ---- a killed training run resumes its logs ------------------------------------------------------------------
TRAIN = ["--n-envs", "2", "--env-kwargs", '{"episode_seconds": 1}', "--eval-freq", "512", "--eval-episodes", "1",
         "--checkpoint-freq", "1024", "--no-progress", "--seed", "3"]  # fmt: skip


def _monitor_rows(path: Path) -> tuple[list[str], list[list[float]]]:
    lines = path.read_text().splitlines()
    return lines[:2], [[float(v) for v in line.split(",")] for line in lines[2:]]


def test_resume_after_kill_keeps_every_curve_row_once_and_every_logged_episode(tmp_path):
    out = tmp_path / "run"
    command = [sys.executable, str(ROOT / "scripts" / "train_ppo.py"), "--timesteps", "3072", "--out", str(out), *TRAIN]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    curve, monitor = out / "learning_curve.csv", out / "monitor" / "vec.monitor.csv"
    deadline = time.time() + 300
    try:
        while time.time() < deadline and proc.poll() is None:  # kill after row 1536: past checkpoint 1024
            if curve.exists() and any(line.startswith("1536,") for line in curve.read_text().splitlines()):
                proc.send_signal(signal.SIGKILL)
                break
            time.sleep(0.02)
    finally:
        proc.kill()
        proc.wait()
    latest = json.loads((out / "checkpoints" / "latest.json").read_text())
    if latest["num_timesteps"] != 1024:
        pytest.skip(f"the run was not killed between checkpoints 1024 and 2048 ({latest})")
    header, before = _monitor_rows(monitor)
    state = json.loads((out / "checkpoints" / latest["dir"] / "state.json").read_text())
    t_start = json.loads(header[0][1:])["t_start"]
    logged = [row for row in before if row[2] <= state["time"] - t_start]  # episodes that ended before the checkpoint
    assert logged

    proc = subprocess.run([*command, "--resume"], env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    steps = [int(line.split(",")[0]) for line in curve.read_text().splitlines()[1:]]
    assert steps == [512, 1024, 1536, 2048, 2560, 3072]  # each row once, from the run that reached it
    header_after, rows = _monitor_rows(monitor)
    assert rows[: len(logged)] == logged  # the episodes logged up to the checkpoint are all there
    assert header_after == header and not any(line.startswith("#") for line in monitor.read_text().splitlines()[1:])
    lengths = sum(r[1] for r in rows)
    assert 3072 - 2 * 2 * 100 <= lengths <= 3072  # every env step in a logged episode, but the two in flight
    times = [r[2] for r in rows]
    assert times == sorted(times)  # the times go on from the first run's start
