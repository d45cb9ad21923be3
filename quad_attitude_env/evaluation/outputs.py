"""Output directories: one writer per ``--out``.

Every script that writes an ``--out`` directory (``evaluate.py``, ``tune_controllers.py``, ``train_ppo.py``,
``train_residual.py``) holds :func:`claim` on it while it works. The claim is a lock file ``OUT/.lock`` with an
exclusive ``flock`` on it and the holder written inside (pid, host, command, start time):

- a second writer into the same directory is refused at once with :class:`OutputInUse`, whose message (one line)
  names the holding process;
- the kernel drops the ``flock`` when its process ends, however it ends (``kill -9`` included), so the lock of a
  dead process is stale and the next writer takes it over without anyone deleting files;
- a directory the claim created and that is still empty when the claim ends (a run that failed before writing
  anything) is removed again, so a failed run leaves no empty ``--out`` behind.

>>> with claim("results/default"):  # doctest: +SKIP
...     write_results("results/default")
"""

from __future__ import annotations

import fcntl
import json
import os
import shlex
import socket
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

LOCK_NAME = ".lock"
"""The lock file inside a claimed directory."""


class OutputInUse(RuntimeError):
    """Another live process holds the directory; the message names it (pid, host, command, start)."""


def _holder(path: Path) -> str:
    try:
        info = json.loads(path.read_text())
        return (f"pid {info['pid']} on {info['host']} since {info['started_utc']} "
                f"({info['command']})")  # fmt: skip
    except (OSError, ValueError, KeyError, TypeError):
        return "another process"


def _acquire(lock: Path, out: Path) -> int:
    """The fd of ``lock`` with an exclusive flock held on it, the file being the one at ``lock`` now."""
    while True:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise OutputInUse(f"{out} is in use by {_holder(lock)}; wait for it or choose another --out") from None
        try:
            same = os.stat(lock).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            return fd
        os.close(fd)  # the previous holder removed the file between our open and our flock: take the new one


@contextmanager
def claim(out: str | os.PathLike, command: str | None = None) -> Iterator[Path]:
    """Hold ``out`` (created if missing) as its only writer for the ``with`` block; yields it as a ``Path``.

    Raises :class:`OutputInUse` if a live process holds it. ``command`` is recorded in the lock (default: this
    process's command line). On exit the lock is removed, and ``out`` too if this claim created it and it is
    empty."""
    out = Path(out)
    created = _missing(out)
    out.mkdir(parents=True, exist_ok=True)
    lock = out / LOCK_NAME
    try:
        fd = _acquire(lock, out)
    except BaseException:
        _remove_if_empty(out, created)
        raise
    try:
        info = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "command": command or shlex.join([os.path.basename(sys.executable), *sys.argv]),
            "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        }
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(info) + "\n").encode(), 0)
        yield out
    finally:
        try:
            os.unlink(lock)
        except FileNotFoundError:
            pass
        os.close(fd)
        _remove_if_empty(out, created)


def _missing(path: Path) -> list[Path]:
    """``path`` and its ancestors that do not exist yet, deepest first."""
    missing = []
    while not path.exists() and path != path.parent:
        missing.append(path)
        path = path.parent
    return missing


def _remove_if_empty(out: Path, created: list[Path]) -> None:
    """Remove the directories of ``created`` (deepest first) while they are empty."""
    for path in created:
        try:
            path.rmdir()
        except OSError:  # not empty (or already gone)
            return
