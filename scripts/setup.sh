#!/usr/bin/env bash
# Create .venv (if missing) and install the package with its test tools, CPU-only torch pinned by constraints.txt.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip >/dev/null 2>&1 || true
.venv/bin/python -m pip install -q -c constraints.txt -e ".[dev,docs]"  # docs: mkdocs build --strict (tests/test_docs.py)
# System packages, installed once as root from the Debian mirror (one apt-get update); elsewhere the tests that need
# them skip and say why:
# - PostgreSQL server: tests/test_postgres_tuning.py (Optuna's multi-worker storage);
# - gcc: the host build of the exported C policies (tests/test_export.py, scripts/export.py --verify);
# - gcc-arm-none-eabi, libnewlib-arm-none-eabi, qemu-system-arm: their Cortex-M4F build, size and instruction
#   count (scripts/export.py --measure).
APT=()
ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1 || APT+=(postgresql)
command -v gcc >/dev/null 2>&1 || APT+=(gcc)
command -v arm-none-eabi-gcc >/dev/null 2>&1 || APT+=(gcc-arm-none-eabi)
[ -e /usr/lib/arm-none-eabi/lib/libm.a ] || APT+=(libnewlib-arm-none-eabi)
command -v qemu-system-arm >/dev/null 2>&1 || APT+=(qemu-system-arm)
if [ ${#APT[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${APT[@]}" >/dev/null
  else
    echo "setup.sh: not installed (needs root: apt-get install ${APT[*]});" \
      "tests/test_postgres_tuning.py and parts of tests/test_export.py will skip" >&2
  fi
fi
