#!/usr/bin/env bash
# The light core: `pip install .` with no extras and no constraints.txt in a fresh venv must not pull torch,
# stable-baselines3, sb3-contrib, tensorboard or optuna, must stay within SMOKE_CORE_MAX_MB (du -sm of the venv),
# and runs from the checkout with that interpreter (the package imported from the venv, not the checkout): a small
# evaluation of classical and shipped learned policies, both suites small, the C export of a learned policy, and a
# training command that ends with the one-line message naming the [train] extra (exit 2). Called by .ci/run after
# scripts/smoke_unpinned.sh.
#
#   bash scripts/smoke_core.sh              # SMOKE_KEEP=1 keeps the temp dir; SMOKE_CORE_MAX_MB (default 650)
NAME=smoke_core
source "$(dirname "$0")/smoke_lib.sh"
# 650, not 500: the core measured 605 MB (python 3.11, numba 0.68): llvmlite 173 MB (numba's compiler; the
# numpy backend runs the robustness suite about 30x slower), scipy 143, numpy 73, matplotlib with fonttools and
# pillow 94 (control needs both), and pip's __pycache__ 107
MAX_MB=${SMOKE_CORE_MAX_MB:-650}
NOT_IN_CORE="torch stable-baselines3 sb3-contrib tensorboard rliable pandas optuna cmaes rl-zoo3"

step "fresh venv, pip install . (no extras, no constraints.txt)"
copy_checkout "$WORK/src"  # `pip install .` of the checkout's files, its build writing nothing into the checkout
"$PY" -m venv "$WORK/venv"
V=$WORK/venv/bin
pip_quiet "$V/python" -m pip install -q "$WORK/src"

step "nothing of the extras installed, size"
"$V/python" - $NOT_IN_CORE <<'EOF'
import sys
from importlib.metadata import PackageNotFoundError, version

present = []
for name in sys.argv[1:]:
    try:
        present.append(f"{name} {version(name)}")
    except PackageNotFoundError:
        pass
assert not present, f"the core pulled: {', '.join(present)}"
EOF
SIZE=$(du -sm "$WORK/venv" | cut -f1)
LARGEST=$(cd "$WORK"/venv/lib/python*/site-packages && du -sm -- * | sort -rn | head -5 \
  | awk '{printf "%s%s %s MB", (NR > 1 ? ", " : ""), $2, $1}')
echo "$NAME: venv $SIZE MB (limit $MAX_MB MB); largest: $LARGEST"
[ "$SIZE" -le "$MAX_MB" ] || { echo "$NAME: the core venv is $SIZE MB > $MAX_MB MB" >&2; false; }

cd "$ROOT"  # the checkout's scripts, run by the core's interpreter: sys.path[0] is scripts/, the package the venv's
OUT=$WORK/out
step "imports from the venv, without torch"
(cd "$WORK" && "$V/python" - "$ROOT") <<'EOF'
import sys
from pathlib import Path

import agents
import agents.policies
import controllers
import quad_attitude_env

for module in (quad_attitude_env, controllers, agents):
    where = Path(module.__file__).resolve()
    assert Path(sys.argv[1]) not in where.parents, f"{module.__name__} imported from the checkout: {where}"
heavy = sorted({"torch", "stable_baselines3", "sb3_contrib", "optuna"} & set(sys.modules))
assert not heavy, f"imported: {heavy}"
EOF

step "scripts/evaluate.py: 2 episodes of pid, ppn_pi_tuned, ppo, residual_pid"
"$V/python" scripts/evaluate.py --policies pid ppn_pi_tuned ppo residual_pid --episodes 2 --n-boot 50 \
  --out "$OUT/eval" --quiet
test -s "$OUT/eval/summary.json" && test -s "$OUT/eval/metrics.png"

step "scripts/evaluate.py --suite robustness, 1 episode per cell"
"$V/python" scripts/evaluate.py --policies pid ppo --suite robustness --episodes 1 --n-boot 50 --no-plots \
  --out "$OUT/robustness" --quiet
test -s "$OUT/robustness/robustness.json"

step "scripts/evaluate.py --suite stress, 2 cells"
"$V/python" scripts/evaluate.py --policies pid ppo --suite stress --stress-k 2 --episodes 1 --n-boot 50 \
  --no-plots --out "$OUT/stress" --quiet
test -s "$OUT/stress/stress.json"

step "scripts/export.py: ppo as C"
"$V/python" scripts/export.py --policy ppo --format c --out "$OUT/exports" >/dev/null
test -s "$OUT/exports/ppo.c" && test -s "$OUT/exports/ppo.h"

step "scripts/train_ppo.py names the [train] extra"
CODE=0
MESSAGE=$("$V/python" scripts/train_ppo.py --timesteps 512 --out "$OUT/train" 2>&1) || CODE=$?
echo "$NAME: $MESSAGE"
[ "$CODE" = 2 ] && [ "$(printf '%s\n' "$MESSAGE" | wc -l)" = 1 ] && [[ $MESSAGE == *"[train] extra"* ]]

STEP=done
echo "smoke_core: OK: pip install . without extras or constraints.txt: $SIZE MB, no torch; evaluated 4 policies," \
  "ran both suites, exported ppo as C and the training command named its extra, in $(elapsed) s"
