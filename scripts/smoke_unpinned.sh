#!/usr/bin/env bash
# The package as a user installs it from an index: its wheel with the [train,tune] extras (scripts/smoke_core.sh
# checks the core alone) in a fresh venv with the latest version of every
# dependency (no constraints.txt; only torch pinned, to the local CPU build, as an unpinned torch pulls a
# multi-GB CUDA build), run from a directory outside the checkout through its console commands: the imports,
# gym.make, a 2-episode evaluation of built-in policies (the shipped gains and agents) and a 2-seed training study
# at a tiny budget (whose report needs rliable and matplotlib). Called by .ci/run after the test suite.
#
#   bash scripts/smoke_unpinned.sh              # SMOKE_KEEP=1 keeps the temp dir; SMOKE_TORCH overrides the pin
NAME=smoke_unpinned
source "$(dirname "$0")/smoke_lib.sh"
TORCH=${SMOKE_TORCH:-torch==2.13.0}

step "wheel"
copy_checkout "$WORK/src"
mkdir -p "$WORK/run"
pip_quiet "$BUILD_PY" -m pip wheel -q --no-deps -w "$WORK/dist" "$WORK/src"
WHEEL=$(ls "$WORK"/dist/quad_attitude-*.whl)
echo "$NAME: $(basename "$WHEEL")"

step "fresh venv, $TORCH, then the wheel with [train,tune] without constraints"
"$PY" -m venv "$WORK/venv"
V=$WORK/venv/bin
pip_quiet "$V/python" -m pip install -q --upgrade pip
pip_quiet "$V/python" -m pip install -q "$TORCH"
pip_quiet "$V/python" -m pip install -q "$WHEEL[train,tune]"

cd "$WORK/run"  # outside the checkout: imports the installed package
step "imports and gym.make"
"$V/python" - "$ROOT" <<'EOF'
import sys
from importlib.metadata import version
from pathlib import Path

import gymnasium as gym

import agents
import controllers
import quad_attitude_env

for module in (quad_attitude_env, controllers, agents):
    where = Path(module.__file__).resolve()
    assert Path(sys.argv[1]) not in where.parents, f"{module.__name__} imported from the checkout: {where}"
env = gym.make("QuadAttitude-v0")
obs, _ = env.reset(seed=0)
obs, *_ = env.step(env.action_space.sample())
assert obs.shape == env.observation_space.shape
names = ("numpy", "scipy", "pandas", "arch", "rliable", "control", "matplotlib", "torch", "gymnasium",
         "stable-baselines3", "numba", "optuna")
print("smoke: installed in", Path(quad_attitude_env.__file__).parents[1])
print("smoke: versions:", ", ".join(f"{n} {version(n)}" for n in names))
EOF

step "quad-attitude-evaluate: 2 episodes of 4 built-in policies"
"$V/quad-attitude-evaluate" --policies pid ppn_pi_tuned ppo residual_pid --episodes 2 --n-boot 100 --out eval
test -s eval/summary.json && test -s eval/metrics.png

step "quad-attitude-train: a 2-seed study at a tiny budget"
"$V/quad-attitude-train" --hyperparams fast --seeds 0-1 --timesteps 512 --n-envs 2 --eval-freq 0 \
  --checkpoint-freq 512 --env-kwargs '{"episode_seconds": 1}' --out study
test -s study/study.json && test -s study/learning_curves.png

step "the other commands start"
for command in quad-attitude-train-residual quad-attitude-tune quad-attitude-export; do
  "$V/$command" --help >/dev/null
done

STEP=done
echo "smoke_unpinned: OK: $(basename "$WHEEL") installed without constraints.txt ($TORCH), imported outside the" \
  "checkout, evaluated 4 built-in policies and trained a 2-seed study in $(elapsed) s"
