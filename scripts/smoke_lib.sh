# The common part of the install smokes (scripts/smoke_unpinned.sh, scripts/smoke_core.sh), sourced by them after
# they set NAME (their name in the log): a temp dir ($WORK; SMOKE_KEEP=1 keeps it), the failing step named on exit,
# steps timed from the start, pip without the mirror's noise, and the checkout's files copied for a build.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
PY=${PYTHON:-python3}
BUILD_PY=$ROOT/.venv/bin/python
[ -x "$BUILD_PY" ] || BUILD_PY=$PY
WORK=$(mktemp -d "${TMPDIR:-/tmp}/quad-attitude-$NAME.XXXXXX")
if [ "${SMOKE_KEEP:-0}" = 1 ]; then echo "$NAME: keeping $WORK"; else trap 'rm -rf "$WORK"' EXIT; fi
START=$(date +%s)
STEP=start
trap 'echo "$NAME: FAILED at step \"$STEP\" after $(( $(date +%s) - START )) s" >&2' ERR
export TQDM_DISABLE=1  # no progress bars in the log

pip_quiet() {  # pip -q, without the warnings about the mirror's missing index pages
  "$@" 2>&1 | { grep -v "^WARNING: Location '.*' is ignored" || true; }
}

step() {
  STEP=$1
  echo "$NAME: [$(( $(date +%s) - START )) s] $1"
}

elapsed() {
  echo $(( $(date +%s) - START ))
}

copy_checkout() {  # the files the tests see (tracked, and new files not ignored) into $1, so a build writes nothing
  mkdir -p "$1"    # in the checkout
  (cd "$ROOT" && git ls-files -z --cached --others --exclude-standard \
    | tar --null -T - --ignore-failed-read -cf - 2>/dev/null) | tar -xf - -C "$1"
}
