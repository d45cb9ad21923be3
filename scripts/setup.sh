#!/usr/bin/env bash
# Create .venv (if missing) and install the package with its test tools, CPU-only torch pinned by constraints.txt.
# Says what it does, one line per stage; pip's progress shows during a real install, and a rerun with everything in
# place only refreshes the editable install (a few seconds, quiet).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
START=$(date +%s)
say() { echo "setup: $*"; }
EXTRAS="dev,docs"  # docs: mkdocs build --strict (tests/test_docs.py)
fresh=0
if [ ! -x .venv/bin/python ]; then
  say "creating .venv"
  "$PY" -m venv .venv
  fresh=1
fi
.venv/bin/python -m pip install -q --upgrade pip >/dev/null 2>&1 || true
# what a real install would add (nothing but the package itself when everything is in place)
missing=all
if [ "$fresh" = 0 ]; then
  report=$(mktemp)
  if .venv/bin/python -m pip install -q --dry-run --report "$report" -c constraints.txt -e ".[$EXTRAS]" \
      >/dev/null 2>&1; then
    missing=$(.venv/bin/python -c 'import json, sys
names = [i["metadata"]["name"] for i in json.load(open(sys.argv[1]))["install"]]
print(" ".join(n for n in names if n != "quad-attitude"))' "$report")
  fi
  rm -f "$report"
fi
if [ -z "$missing" ]; then
  say "the package's [$EXTRAS] dependencies are installed; refreshing the editable install"
  log=$(.venv/bin/python -m pip install -q --no-deps -c constraints.txt -e . 2>&1) || { echo "$log" >&2; exit 1; }
else
  what=""
  [ "$missing" = all ] || what=" (to add: $missing)"
  say "installing the package with [$EXTRAS] (CPU torch pinned by constraints.txt; about 2 min on a fresh" \
    "machine)$what…"
  .venv/bin/python -m pip install --progress-bar on -c constraints.txt -e ".[$EXTRAS]"
fi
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
if [ ${#APT[@]} -eq 0 ]; then
  say "system packages: present (postgresql, gcc, gcc-arm-none-eabi, libnewlib-arm-none-eabi, qemu-system-arm)"
elif [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
  say "system packages: installing ${APT[*]} (apt-get)…"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${APT[@]}" >/dev/null
else
  say "system packages: not installed (needs root: apt-get install ${APT[*]});" \
    "tests/test_postgres_tuning.py and parts of tests/test_export.py will skip" >&2
fi
say "done in $(( $(date +%s) - START )) s"
