"""Two tuning workers join one Optuna study on a real PostgreSQL server (started here, unix socket only).

Needs Debian's ``postgresql`` server binaries (``scripts/setup.sh`` installs them); skips with the reason
otherwise. The server runs as an unprivileged user (PostgreSQL refuses root): the ``postgres`` system user
when the tests run as root, else the current user. It listens on a unix socket in a temporary directory
only (``listen_addresses=''``), with trust authentication, and is stopped and deleted afterwards.
"""

from __future__ import annotations

import glob
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PORT = 54329


def _server_bin() -> Path | None:
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"))
    return Path(found[-1]).parent if found else None


def _as_server_user(cmd: list[str]) -> list[str]:
    """``cmd`` run as the server's user: ``postgres`` via runuser when we are root, else unchanged."""
    if os.geteuid() != 0:
        return cmd
    return ["runuser", "-u", "postgres", "--", *cmd]


@pytest.fixture(scope="module")
def postgres_url():
    bindir = _server_bin()
    if bindir is None:
        pytest.skip("PostgreSQL server not installed (no /usr/lib/postgresql/*/bin/initdb); run scripts/setup.sh")
    pytest.importorskip("psycopg2", reason="psycopg2 (psycopg2-binary) is needed for Optuna's PostgreSQL storage")
    if os.geteuid() == 0 and (
        shutil.which("runuser") is None or subprocess.run(["id", "postgres"], capture_output=True).returncode
    ):
        pytest.skip("running as root without a 'postgres' user to run the server as")
    root = Path(tempfile.mkdtemp(prefix="pgtest-"))
    data, sock = root / "data", root / "sock"
    sock.mkdir()
    if os.geteuid() == 0:
        shutil.chown(root, "postgres")
        shutil.chown(sock, "postgres")
    run = lambda cmd: subprocess.run(_as_server_user(cmd), check=True, capture_output=True, text=True)  # noqa: E731
    try:
        run([str(bindir / "initdb"), "-D", str(data), "-A", "trust", "-U", "tuner", "--no-sync", "-E", "UTF8"])
        opts = f"-c listen_addresses='' -k {sock} -p {PORT} -c fsync=off"
        run([str(bindir / "pg_ctl"), "-D", str(data), "-o", opts, "-l", str(root / "server.log"), "-w", "start"])
        try:
            run([str(bindir / "createdb"), "-h", str(sock), "-p", str(PORT), "-U", "tuner", "optuna"])
            yield f"postgresql+psycopg2://tuner@/optuna?host={sock}&port={PORT}"
        finally:
            run([str(bindir / "pg_ctl"), "-D", str(data), "-m", "fast", "-w", "stop"])
    finally:
        shutil.rmtree(root, ignore_errors=True)


def test_two_workers_fill_one_study(postgres_url, tmp_path):
    import optuna

    n_trials = 4
    cmd = [sys.executable, str(REPO / "scripts" / "tune_controllers.py"), "--controller", "pid", "--storage",
           postgres_url, "--study-name", "two-workers", "--n-trials", str(n_trials), "--episodes", "1",
           "--episode-seconds", "2",
           "--batch", "2", "--out", str(tmp_path)]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    workers = [
        subprocess.Popen([*cmd, "--seed", str(seed)], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        for seed in (0, 1)
    ]
    outputs = [w.communicate(timeout=600)[0].decode() for w in workers]
    assert [w.returncode for w in workers] == [0, 0], outputs
    study = optuna.load_study(storage=postgres_url, study_name="two-workers")
    trials = study.get_trials(states=(optuna.trial.TrialState.COMPLETE,))
    assert len(trials) == 2 * n_trials == len(study.trials)
    per_worker: dict[str, int] = {}
    for t in trials:
        per_worker[t.user_attrs["worker"]] = per_worker.get(t.user_attrs["worker"], 0) + 1
    assert sorted(per_worker.values()) == [n_trials, n_trials], per_worker
    assert len({t.number for t in trials}) == 2 * n_trials


def test_a_killed_worker_leaves_nothing_running_and_the_rerun_finishes_the_total(postgres_url, tmp_path):
    from tuning_runs import check_exact_total, kill_one_and_rerun

    result = kill_one_and_rerun(postgres_url, "killed-worker", tmp_path, total=8)
    check_exact_total(result, 8)
