"""Test helper: tuning workers on one study, one of them killed with SIGKILL in its second batch, then rerun."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import optuna
from optuna.trial import TrialState

ROOT = Path(__file__).resolve().parents[1]


def _worker(url: str, study: str, out: Path, seed: int, n_trials: int, total: int) -> subprocess.Popen:
    cmd = [sys.executable, str(ROOT / "scripts" / "tune_controllers.py"), "--controller", "pid", "--storage", url,
           "--study-name", study, "--n-trials", str(n_trials), "--total-trials", str(total), "--episodes", "1",
           "--batch", "2", "--heartbeat-interval", "1", "--grace-period", "3", "--seed", str(seed),
           "--out", str(out)]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _states(url: str, study: str) -> dict[str, Any]:
    try:
        trials = optuna.load_study(storage=url, study_name=study).get_trials(deepcopy=False)
    except KeyError:  # not created yet
        return {"trials": []}
    return {"trials": trials}


def kill_one_and_rerun(url: str, study: str, out: Path, total: int = 8, timeout: float = 300) -> dict[str, Any]:
    """Workers A (no limit of its own) and B (``total // 2`` trials of its own) join ``study`` with
    ``--total-trials total``; A is killed with SIGKILL while its second batch runs; once B has finished, A's
    command is run again. Returns the trial counts per state after the kill (``killed``) and at the end
    (``final``), the trials A left RUNNING, and the final trials."""
    a = _worker(url, study, out, 0, 100, total)
    b = _worker(url, study, out, 1, total // 2, total)
    tag = f":{a.pid}"
    start = time.time()
    try:
        while time.time() - start < timeout:
            trials = _states(url, study)["trials"]
            mine = [t for t in trials if str(t.user_attrs.get("worker", "")).endswith(tag)]
            done = [t for t in mine if t.state == TrialState.COMPLETE]
            fresh = [t for t in mine if t.state == TrialState.RUNNING and "constraints" not in t.user_attrs]
            if len(done) >= 2 and fresh:  # A is in its second batch, before its margins: a second of work ahead
                a.send_signal(signal.SIGKILL)
                break
            if a.poll() is not None:
                raise AssertionError(f"worker A ended before it could be killed: {a.stdout.read()}")
            time.sleep(0.05)
        else:
            raise AssertionError("worker A never reached its second batch")
    finally:
        a.kill()
        a.wait()
    at_kill = _states(url, study)["trials"]
    killed = _count(at_kill)
    killed_running = [t.number for t in at_kill if t.state != TrialState.COMPLETE
                      and str(t.user_attrs.get("worker", "")).endswith(tag)]  # A's, RUNNING (or failed by B already)
    b_out = b.communicate(timeout=timeout)[0]
    assert b.returncode == 0, b_out
    rerun = _worker(url, study, out, 0, 100, total)
    r_out = rerun.communicate(timeout=timeout)[0]
    assert rerun.returncode == 0, r_out
    trials = _states(url, study)["trials"]
    return {"killed": killed, "killed_running": killed_running, "final": _count(trials), "trials": trials,
            "logs": (b_out, r_out)}  # fmt: skip


def _count(trials) -> dict[str, int]:
    counts: dict[str, int] = {}
    for t in trials:
        counts[t.state.name] = counts.get(t.state.name, 0) + 1
    return counts


def check_exact_total(result: dict[str, Any], total: int) -> None:
    """The rerun finished exactly ``total`` COMPLETE trials, left none RUNNING or WAITING, and every trial the
    killed worker left RUNNING failed and ran again with the same parameters."""
    final, trials = result["final"], result["trials"]
    print(f"trial states at the kill {result['killed']}, after the rerun {final}")  # shown with pytest -s
    assert final.get("COMPLETE") == total, final
    assert final.get("RUNNING", 0) == 0 and final.get("WAITING", 0) == 0, final
    assert result["killed_running"], result["killed"]
    by_number = {t.number: t for t in trials}
    complete = [t for t in trials if t.state == TrialState.COMPLETE]
    for number in result["killed_running"]:
        assert by_number[number].state == TrialState.FAIL
        assert any(t.params == by_number[number].params for t in complete), number  # retried
