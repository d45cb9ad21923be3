"""Output directories: one writer per ``--out``, one configuration per ``--out``, and default output
directories that follow from what ran.

**Nothing overwritten.** Each command's default ``--out`` follows from its configuration (:func:`default_out`):
the command's documented default run gets its documented directory (``results/default`` for
``scripts/evaluate.py``), any other configuration ``<that directory>-<slug>-<hash>``, e.g.
``results/default-pid-disturbances-3f9a1c2e``, where the slug names what differs and the hash is
:func:`config_digest` of the whole configuration. A claimed directory records its configuration in
``OUT/.config.json``; :func:`claim` with ``config`` refuses (:class:`OutputMismatch`, one line) a directory that
holds the results of a different configuration, or files written without a recorded configuration, unless
``force``. A rerun of the same configuration into its own directory is allowed (it rewrites the same results,
and the suites resume from it).

**One writer.** Every script that writes an ``--out`` directory (``evaluate.py``, ``tune_controllers.py``,
``train_ppo.py``, ``train_residual.py``, ``export.py``) holds :func:`claim` on it while it works. The claim is a
lock file ``OUT/.lock`` with an exclusive ``flock`` on it and the holder written inside (pid, host, command,
start time):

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
import hashlib
import json
import os
import re
import shlex
import socket
import sys
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

LOCK_NAME = ".lock"
"""The lock file inside a claimed directory."""
CONFIG_NAME = ".config.json"
"""The configuration record inside a claimed directory (``{"digest", "config"}``)."""


class OutputInUse(RuntimeError):
    """Another live process holds the directory; the message names it (pid, host, command, start)."""


class OutputMismatch(RuntimeError):
    """The directory holds results of a different configuration (or unrecorded files); the message (one line)
    names what differs and the way out (another ``--out``, or ``--force``)."""


def _canonical(config: Mapping[str, Any]) -> str:
    from ..serialization import json_dumps, jsonable

    return json_dumps(jsonable(dict(config)), sort_keys=True)


def config_digest(config: Mapping[str, Any]) -> str:
    """The short hash (8 hex digits of SHA-256 over canonical JSON) of a configuration."""
    return hashlib.sha256(_canonical(config).encode()).hexdigest()[:8]


def _slug_part(key: str, value: Any) -> str:
    if key == "policies" and isinstance(value, list | tuple):
        names = [os.path.basename(os.path.normpath(str(v))) or str(v) for v in value]
        return "+".join(names[:3]) + (f"+{len(names) - 3}" if len(names) > 3 else "")
    if isinstance(value, bool) or value is None or isinstance(value, dict | list | tuple):
        return key
    if isinstance(value, str):
        return value
    return f"{key}{value}"


def _differing(a: Mapping[str, Any], b: Mapping[str, Any], keys) -> list[str]:
    """The ``keys`` whose values differ between two configurations (as canonical JSON; a missing key is None)."""
    return [k for k in keys if _canonical({k: a.get(k)}) != _canonical({k: b.get(k)})]


def default_out(base: str | os.PathLike, config: Mapping[str, Any], defaults: Mapping[str, Any] | None = None) -> str:
    """The default ``--out`` of a command: ``base`` itself when ``config`` equals the command's ``defaults``
    (its documented default run), else ``<base>-<slug>-<hash>``: the slug names the keys that differ from
    ``defaults`` (policies and other names as they are, numbers after their key, e.g. ``pid+ppo-episodes5``),
    the hash is :func:`config_digest` of ``config``."""
    base = os.fspath(base)
    defaults = dict(defaults or {})
    differ = _differing(config, defaults, config)
    if defaults and not differ:
        return base
    slug = ""
    for part in (re.sub(r"[^A-Za-z0-9_.+=]+", "_", _slug_part(k, config[k])).strip("_") for k in differ):
        if len(slug) + len(part) + 1 > 48:  # whole parts only; the hash tells the rest apart
            break
        slug = f"{slug}-{part}" if slug else part
    return "-".join(part for part in (base, slug, config_digest(config)) if part)


def _recorded(out: Path) -> dict[str, Any] | None:
    try:
        data = json.loads((out / CONFIG_NAME).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and "digest" in data else None


def check_config(
    out: str | os.PathLike, config: Mapping[str, Any], force: bool = False, ignore: tuple[str, ...] = ()
) -> None:
    """:class:`OutputMismatch` unless ``out`` is missing, empty, or holds results of ``config`` (or ``force``);
    the keys ``ignore`` are left out of the comparison (a resumed training run may extend its budget)."""
    out = Path(out)
    if force or not out.is_dir():
        return
    recorded = _recorded(out)
    if recorded is None:
        files = [p.name for p in out.iterdir() if p.name not in (LOCK_NAME, CONFIG_NAME)]
        if files:
            raise OutputMismatch(
                f"{out} holds files without a recorded configuration ({', '.join(sorted(files)[:3])}"
                f"{', ...' if len(files) > 3 else ''}); choose another --out, or --force to write into it"
            )
        return
    if recorded["digest"] == config_digest(config):
        return
    old = recorded.get("config", {})
    keys = sorted((set(old) | set(config)) - set(ignore))
    differ = _differing(old, config, keys)
    if ignore and not differ:
        return
    raise OutputMismatch(
        f"{out} holds results of a different configuration (differs in: {', '.join(differ) or 'digest'}); "
        "choose another --out (or omit it: the default follows from the configuration), or --force to replace them"
    )


def _write_config(out: Path, config: Mapping[str, Any]) -> None:
    from ..provenance import atomic_write
    from ..serialization import json_dumps, jsonable

    record = {"digest": config_digest(config), "config": jsonable(dict(config))}
    atomic_write(out / CONFIG_NAME, json_dumps(record, indent=1, sort_keys=True) + "\n")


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
def claim(
    out: str | os.PathLike,
    command: str | None = None,
    config: Mapping[str, Any] | None = None,
    force: bool = False,
    ignore: tuple[str, ...] = (),
) -> Iterator[Path]:
    """Hold ``out`` (created if missing) as its only writer for the ``with`` block; yields it as a ``Path``.

    Raises :class:`OutputInUse` if a live process holds it. ``command`` is recorded in the lock (default: this
    process's command line). With ``config``, :func:`check_config` runs under the lock (``force`` skips it,
    ``ignore`` as there) and the configuration is recorded in ``OUT/.config.json``. On exit the lock is removed,
    and ``out`` too if this claim created it and nothing but the configuration record is in it."""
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
        if config is not None:
            check_config(out, config, force, ignore)
            _write_config(out, config)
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
    """Remove the directories of ``created`` (deepest first) while they are empty (a configuration record
    alone counts as empty)."""
    if created and {p.name for p in out.iterdir()} == {CONFIG_NAME}:
        (out / CONFIG_NAME).unlink()
    for path in created:
        try:
            path.rmdir()
        except OSError:  # not empty (or already gone)
            return
