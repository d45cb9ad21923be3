"""Workers of one Optuna study that ask and tell in batches: heartbeats, the trials of dead workers, one target.

Optuna's heartbeat (``RDBStorage(heartbeat_interval=…, grace_period=…)`` with a retry callback) only runs
inside ``study.optimize``; the tuner asks and tells whole batches itself, so it uses the same storage mechanism
directly:

- :class:`Heartbeat` records a heartbeat for every trial of the batch in flight every ``heartbeat_interval``
  seconds (``RDBStorage.record_heartbeat``, a thread, so it goes on during a long rollout);
- :func:`reap` runs Optuna's ``fail_stale_trials``: a RUNNING trial whose heartbeat is older than
  ``grace_period`` (its worker was killed, or lost its machine) becomes FAIL, and the storage's
  ``RetryFailedTrialCallback`` enqueues it again with the same parameters, so the next ``ask`` of any worker
  runs it; a trial whose recorded worker is a process of this host that no longer exists is failed at once;
- :func:`room` is how many trials may still be asked so that the study's COMPLETE trials reach a target over
  every worker (Optuna's ``MaxTrialsCallback`` counts the same way; RUNNING trials of live workers count as
  on their way).
"""

from __future__ import annotations

import copy
import datetime
import os
import socket
import threading
import warnings
from collections.abc import Iterable

import optuna
from optuna.storages._heartbeat import BaseHeartbeat
from optuna.trial import TrialState

from .criterion import GRACE_PERIOD_S, HEARTBEAT_INTERVAL_S

MAX_RETRY = 3
"""Times a dead worker's trial is enqueued again."""


def heartbeat_storage(
    url: str, heartbeat_interval: int = HEARTBEAT_INTERVAL_S, grace_period: int = GRACE_PERIOD_S
) -> optuna.storages.RDBStorage:
    """``RDBStorage(url)`` with heartbeats on and a dead worker's trials retried (Optuna's retry callback,
    at most :data:`MAX_RETRY` times)."""
    if int(heartbeat_interval) != heartbeat_interval or heartbeat_interval < 1:
        raise ValueError(f"heartbeat_interval must be an integer >= 1 [s], got {heartbeat_interval!r}")
    if int(grace_period) != grace_period or grace_period <= heartbeat_interval:
        raise ValueError(f"grace_period must be an integer > heartbeat_interval [s], got {grace_period!r}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        if hasattr(optuna.storages, "RetryHeartbeatStaleTrialCallback"):  # Optuna >= 4.9's names
            retry = {"heartbeat_stale_trial_callback": _Retry(optuna.storages.RetryHeartbeatStaleTrialCallback)}
        else:
            retry = {"failed_trial_callback": _Retry(optuna.storages.RetryFailedTrialCallback)}
        return optuna.storages.RDBStorage(
            url, heartbeat_interval=int(heartbeat_interval), grace_period=int(grace_period), **retry
        )


class _Retry:
    """Optuna's retry callback, enqueueing the failed trial without its dead ``worker`` attribute (so that the
    copy, once asked and until its new worker marks it, is not taken for a trial of the dead worker)."""

    def __init__(self, callback: type):
        self.callback = callback(max_retry=MAX_RETRY)

    def __call__(self, study: optuna.Study, trial: optuna.trial.FrozenTrial) -> None:
        trial = copy.deepcopy(trial)
        trial.user_attrs = {k: v for k, v in trial.user_attrs.items() if k != "worker"}
        self.callback(study, trial)


def ask(study: optuna.Study, distributions: dict, n: int, worker: str) -> list[optuna.Trial]:
    """``n`` trials asked from ``study`` (enqueued ones first), each marked with its ``worker`` (user attribute)
    at once, without Optuna's warning that a heartbeat storage is meant for ``optimize`` (:class:`Heartbeat`
    gives these trials their heartbeats)."""
    trials = []
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Heartbeat of storage is supposed to be used")
        for _ in range(n):
            trials.append(study.ask(distributions))
            trials[-1].set_user_attr("worker", worker)
    return trials


def tell(study: optuna.Study, trial: optuna.Trial, value: float) -> bool:
    """``study.tell(trial, value)``; False, and nothing told, if the trial was already finished by another
    worker: two workers of one SQLite study can both pop the same enqueued trial (SQLite has no row locks;
    optuna/optuna#4621), and the second to finish it must not fail its whole batch."""
    try:
        study.tell(trial, value)
    except ValueError:
        if not study._storage.get_trial(trial._trial_id).state.is_finished():
            raise
        return False
    return True


def heartbeat_interval(study: optuna.Study) -> int | None:
    """The study storage's heartbeat interval [s], None without heartbeats."""
    storage = study._storage  # Optuna wraps an RDBStorage in a cache that passes the heartbeat through
    if not isinstance(storage, BaseHeartbeat):
        return None
    return storage.get_heartbeat_interval()


def grace_period(study: optuna.Study) -> int | None:
    """The study storage's grace period [s] (Optuna's default: twice the interval), None without heartbeats."""
    interval = heartbeat_interval(study)
    if interval is None:
        return None
    backend = getattr(study._storage, "_backend", study._storage)
    return getattr(backend, "grace_period", None) or 2 * interval


class Heartbeat:
    """``with Heartbeat(study, trials):`` records a heartbeat of each trial now and then every interval until the
    block ends (nothing if the study's storage has no heartbeat)."""

    def __init__(self, study: optuna.Study, trials: Iterable[optuna.Trial]):
        self.study, self.storage = study, study._storage
        self.ids = [t._trial_id for t in trials]
        self.stop = threading.Event()
        self.thread: threading.Thread | None = None

    def beat(self) -> None:
        for trial_id in self.ids:
            self.storage.record_heartbeat(trial_id)

    def _run(self) -> None:
        while not self.stop.wait(heartbeat_interval(self.study)):
            self.beat()

    def __enter__(self) -> Heartbeat:
        if heartbeat_interval(self.study) is not None:
            self.beat()
            self.thread = threading.Thread(target=self._run, name="optuna-heartbeat", daemon=True)
            self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop.set()
        if self.thread is not None:
            self.thread.join()


def worker_id() -> str:
    """This process as a worker: ``host:pid`` (recorded on each trial as the ``worker`` user attribute)."""
    return f"{socket.gethostname()}:{os.getpid()}"


def _dead_here(worker: object) -> bool:
    """Whether ``worker`` (``host:pid``) is a process of this host that no longer exists."""
    host, _, pid = str(worker).rpartition(":")
    if host != socket.gethostname() or not pid.isdigit() or int(pid) == os.getpid():
        return False
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    return False


def reap(study: optuna.Study) -> int:
    """Fail the RUNNING trials of dead workers and enqueue them again; returns how many were failed.

    Dead means: no heartbeat for the storage's grace period (Optuna's ``fail_stale_trials``, any host); a
    ``worker`` attribute naming a process of this host that is gone (found at once, without the grace
    period); or no ``worker`` attribute a grace period after the trial started (its worker died between
    ``ask`` and marking it, :func:`ask`)."""
    storage = study._storage
    if heartbeat_interval(study) is None:
        return 0
    before = len(study.get_trials(deepcopy=False, states=(TrialState.FAIL,)))
    retry = (storage.get_heartbeat_stale_trial_callback() if hasattr(storage, "get_heartbeat_stale_trial_callback")
             else storage.get_failed_trial_callback())  # fmt: skip
    unmarked_before = datetime.datetime.now() - datetime.timedelta(seconds=grace_period(study))
    for trial in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        worker = trial.user_attrs.get("worker")
        if _dead_here(worker) or (worker is None and trial.datetime_start < unmarked_before):
            try:
                failed = storage.set_trial_state_values(trial._trial_id, state=TrialState.FAIL)
            except optuna.exceptions.UpdateFinishedTrialError:  # another worker failed it first
                continue
            if failed and retry is not None:
                retry(study, storage.get_trial(trial._trial_id))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        optuna.storages.fail_stale_trials(study)
    return len(study.get_trials(deepcopy=False, states=(TrialState.FAIL,))) - before


def room(study: optuna.Study, total: int) -> tuple[int, int]:
    """``(trials that may still be asked, trials RUNNING now)`` for the study's COMPLETE trials to reach
    ``total``: ``total − COMPLETE − RUNNING`` (at least 0). RUNNING trials of a dead worker count until
    :func:`reap` fails them."""
    trials = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.RUNNING))
    running = sum(t.state == TrialState.RUNNING for t in trials)
    return max(0, total - len(trials)), running
