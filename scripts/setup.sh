#!/usr/bin/env bash
# Create .venv (if missing) and install the package with its test tools, CPU-only torch pinned by constraints.txt.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip >/dev/null 2>&1 || true
.venv/bin/python -m pip install -q -c constraints.txt -e ".[dev]"
# PostgreSQL server for tests/test_postgres_tuning.py (Optuna's multi-worker storage): installed once, as root,
# from the Debian mirror; elsewhere the test skips and says why.
if ! ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq postgresql >/dev/null
  else
    echo "setup.sh: PostgreSQL server not installed (needs root: apt-get install postgresql);" \
      "tests/test_postgres_tuning.py will skip" >&2
  fi
fi
