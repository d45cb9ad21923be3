"""Exported policies: the C of every registered policy against its Python ``predict`` (closed loop and replayed
observations), ONNX against ``predict``, plain weights loaded without torch, the Cortex-M4F budget."""

from __future__ import annotations

import ctypes
import importlib.util
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agents.export import parity
from agents.export.build import CPolicy, build_shared, compiler
from agents.export.writer import export, is_learned, trace
from quad_attitude_env.evaluation.registry import BUILTIN_POLICIES, CONTROLLER_POLICIES, LEARNED_POLICIES, make_policy

ROOT = Path(__file__).resolve().parents[1]
needs_cc = pytest.mark.skipif(compiler() is None, reason="no host C compiler (gcc) installed")


def _available(names) -> list[str]:
    from agents.policy import BUILTIN, PRETRAINED_DIR

    return [n for n in names if n not in BUILTIN or (PRETRAINED_DIR / f"{BUILTIN[n]}.zip").exists()]


REGISTERED = _available(BUILTIN_POLICIES)
LEARNED = _available(LEARNED_POLICIES)


def _slow_except(names: list[str], fast: str) -> list:
    """``names`` as parameters, all but ``fast`` under ``-m slow`` (the default run keeps one representative)."""
    return [n if n == fast else pytest.param(n, marks=pytest.mark.slow) for n in names]


@pytest.fixture(scope="module")
def policies():
    return {name: make_policy(name) for name in REGISTERED}


@pytest.fixture(scope="module")
def compiled(policies, tmp_path_factory):
    out = tmp_path_factory.mktemp("c")
    result = {}
    for name, policy in policies.items():
        c_path = [p for p in export(policy, name, "c", out) if p.suffix == ".c"][0]
        result[name] = (c_path, CPolicy(build_shared(c_path)))
    return result


@needs_cc
def test_every_registered_policy_compiles_as_strict_c99_with_the_three_entry_points(compiled):
    assert set(compiled) == set(REGISTERED) and set(CONTROLLER_POLICIES) <= set(compiled)
    for name, (c_path, cpol) in compiled.items():
        header = c_path.with_suffix(".h").read_text()
        prototypes = re.findall(r"^\w[\w\s\*]*\bqa_\w+\(.*\);$", header, flags=re.M)
        assert prototypes == [
            "size_t qa_state_size(void);",
            "void qa_reset(void *state);",
            "void qa_step(void *state, const float obs[QA_OBS_DIM], float action[QA_ACT_DIM]);",
        ], name
        source = c_path.read_text()
        assert "malloc" not in source and "double" not in source, name
        assert re.findall(r"#include <(\w+)\.h>", source) == ["math", "string"], name
        assert 0 < cpol.state_size <= 512, name


FAST_CASES = [("pid", "default", 3), ("ppn_pi", "default", 4), ("ppn_pi_tuned", "hard", 2)] + [
    (name, "default", 2) for name in LEARNED
]


@needs_cc
@pytest.mark.parametrize(("name", "scenario", "seeds"), FAST_CASES)
def test_c_flies_like_python(name, scenario, seeds, policies, compiled):
    """A representative subset of the closed-loop matrix (the whole matrix is the slow test below)."""
    r = parity.check(policies[name], compiled[name][1], scenario, range(seeds), name)
    assert r.replay_action_diff <= parity.REPLAY_TOL, r.row()
    assert r.closed_loop_ok or r.chaotic, r.row()
    assert r.passed


@needs_cc
def test_the_papers_ppn_pi_crashes_in_c_on_the_same_step(policies, compiled):
    r = parity.check(policies["ppn_pi"], compiled["ppn_pi"][1], "default", range(4), "ppn_pi", sensitivity=False)
    assert r.python_crashes == r.c_crashes == 4 and r.crash_step_gap <= parity.CRASH_STEP_TOL
    assert r.replay_action_diff <= parity.REPLAY_TOL


@needs_cc
@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["default", "hard"])
@pytest.mark.parametrize("name", REGISTERED)
def test_c_flies_like_python_on_20_seeds(name, scenario, policies, compiled):
    r = parity.check(policies[name], compiled[name][1], scenario, range(20), name)
    assert r.passed, r.row()


@pytest.mark.parametrize("name", _slow_except(LEARNED, "residual"))
def test_onnx_actions_agree_with_predict(name, policies):
    pytest.importorskip("onnxruntime")
    from agents.export.onnx_graph import OnnxPolicy, onnx_model
    from agents.export.writer import Recording
    from quad_attitude_env.rollout import rollout_batch

    policy = policies[name]
    rec = Recording(policy)
    trajs = rollout_batch(rec, seeds=range(2), scenario="hard", record="metrics")
    assert parity.replay(OnnxPolicy(onnx_model(policy, name)), rec, [len(t.time) for t in trajs]) <= 1e-5


def test_classical_policies_have_no_weights_to_export(policies, tmp_path):
    with pytest.raises(ValueError, match="classical controller exports to 'c'"):
        export(policies["pid"], "pid", "npz", tmp_path)
    assert not is_learned(policies["ppn_pi"]) and all(is_learned(policies[n]) for n in LEARNED)


@pytest.mark.parametrize("name", _slow_except(LEARNED, "ppo"))
def test_plain_weights_give_the_float64_actions_bit_for_bit(name, policies, tmp_path):
    from agents import load_agent
    from quad_attitude_env.rollout import rollout_batch

    zipped = load_agent(name, source="zip")
    assert zipped.meta == policies[name].meta
    (npz,) = [p for p in export(zipped, name, "npz", tmp_path) if p.suffix == ".npz"]
    plain = load_agent(str(npz))
    a = rollout_batch(zipped, seeds=range(2), scenario="hard", record=["action"])
    b = rollout_batch(plain, seeds=range(2), scenario="hard", record=["action"])
    for x, y in zip(a, b):
        assert np.array_equal(x.action, y.action) and len(x.time) == len(y.time)


@pytest.mark.parametrize("name", LEARNED)
def test_shipped_plain_weights_were_exported_from_the_shipped_zip(name):
    from agents.export import weights
    from agents.policy import BUILTIN, PRETRAINED_DIR

    stem = BUILTIN[name]
    cfg = PRETRAINED_DIR / f"{stem}{weights.CONFIG_SUFFIX}"
    assert cfg.exists(), f"run `python scripts/export.py --ship` ({cfg.name} is missing)"
    source = json.loads(cfg.read_text())["source"]
    assert source["sha256"] == weights.sha256(PRETRAINED_DIR / f"{stem}.zip"), "rerun scripts/export.py --ship"


def test_stale_plain_weights_are_not_used(tmp_path):
    from agents.loading import _weights_beside
    from agents.policy import BUILTIN, PRETRAINED_DIR

    if not LEARNED:
        pytest.skip("no shipped agent")
    stem = BUILTIN[LEARNED[0]]
    for suffix in (".zip", ".npz", ".policy.json"):
        shutil.copy(PRETRAINED_DIR / f"{stem}{suffix}", tmp_path / f"{stem}{suffix}")
    assert _weights_beside(tmp_path / f"{stem}.zip") == tmp_path / f"{stem}.npz"
    with open(tmp_path / f"{stem}.zip", "ab") as f:
        f.write(b"retrained")
    with pytest.warns(UserWarning, match="exported from another"):
        assert _weights_beside(tmp_path / f"{stem}.zip") is None


@pytest.mark.skipif(not LEARNED, reason="no shipped agent")
def test_shipped_agents_load_and_act_without_torch():
    code = (
        "import sys, numpy as np\n"
        "from agents import load_agent\n"
        f"for name in {LEARNED!r}:\n"
        "    a, _ = load_agent(name).predict(np.zeros((1, 19), np.float32), None, np.array([True]), True)\n"
        "    assert a.shape == (1, 3)\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('torch', 'stable_baselines3')))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert out.stdout.strip() == "[]"


@needs_cc
def test_c_tanh_is_within_its_documented_error(tmp_path):
    from agents.export.c_source import TANH, TANH_MAX_ERROR
    from controllers.c_source import _HELPERS

    src = tmp_path / "tanh.c"
    src.write_text(
        "#include <math.h>\n#include <stddef.h>\n" + _HELPERS + TANH
        + "void run(size_t n, const float *x, float *y) { for (size_t i = 0; i < n; ++i) y[i] = qa_tanh(x[i]); }\n"
    )  # fmt: skip
    lib = tmp_path / "libtanh.so"
    subprocess.run([compiler(), "-std=c99", "-O2", "-shared", "-fPIC", str(src), "-o", str(lib), "-lm"], check=True)
    run = ctypes.CDLL(str(lib)).run
    x = np.linspace(-12, 12, 400_001, dtype=np.float32)
    y = np.empty_like(x)
    run(ctypes.c_size_t(len(x)), x.ctypes.data_as(ctypes.c_void_p), y.ctypes.data_as(ctypes.c_void_p))
    err = np.abs(y.astype(np.float64) - np.tanh(x.astype(np.float64)))
    assert err.max() <= TANH_MAX_ERROR and err.max() > TANH_MAX_ERROR / 10


def _mcu_reason() -> str | None:
    from agents.export.mcu import missing_tools

    return missing_tools()


@pytest.mark.skipif(_mcu_reason() is not None, reason=str(_mcu_reason()))
@pytest.mark.parametrize("name", ["pid", "ppn_pi_tuned", *LEARNED[:1]])
def test_cortex_m4_budget(name, policies, compiled, tmp_path):
    from agents.export.mcu import measure

    obs, act = trace(policies[name], "default", 0, steps=50)
    r = measure(name, compiled[name][0], tmp_path, (obs, act), cycles=False)
    budget = 25_000 if is_learned(policies[name]) else 1_500
    assert 0 < r.mean_instructions <= r.max_instructions <= budget, r
    assert r.image_flash <= 64 * 1024 and r.ram <= 16 * 1024, r
    assert r.max_action_diff <= parity.REPLAY_TOL, r


def _export_main():
    import importlib.util

    spec = importlib.util.spec_from_file_location("export_script", ROOT / "scripts" / "export.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclass resolves annotations through sys.modules
    spec.loader.exec_module(module)
    return module.main


def test_cli_mistakes_are_one_line_before_any_work(tmp_path, capsys):
    main = _export_main()
    for args, expect in (
        (["--policy", "nope", "--format", "c", "--out", str(tmp_path)], "valid: ppn_pi, "),
        (["--policy", "pid", "--format", "cc", "--out", str(tmp_path)], "choose from 'c', 'onnx', 'npz'"),
        (["--policy", "pid", "--format", "onnx", "--out", str(tmp_path)], "pid export to --format c"),
        (["--policy", "pid", "--format", "c", "--out", str(tmp_path / "out"), "--seeds", "0"], "--seeds"),
    ):
        with pytest.raises(SystemExit) as exit_:
            main(args)
        err = capsys.readouterr().err
        assert exit_.value.code == 2 and len(err.strip().splitlines()) == 1 and expect in err, err
    assert list(tmp_path.iterdir()) == []


@needs_cc
def test_cli_writes_c(tmp_path):
    from script_runs import run_script

    run = run_script("export.py", "--policy", "pid", "--format", "c", "--out", str(tmp_path))
    assert run.returncode == 0, run.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == [".config.json", "pid.c", "pid.h"]
    more = run_script("export.py", "--policy", "pid", "ppn_pi", "--format", "c", "--out", str(tmp_path))
    assert more.returncode == 0, more.stderr  # one --out gathers any policies (each policy's files named after it)
    files = [".config.json", "pid.c", "pid.h", "ppn_pi.c", "ppn_pi.h"]
    assert sorted(p.name for p in tmp_path.iterdir()) == files
    other = run_script("export.py", "--policy", "pid", "--format", "c", "--airframe", "fpv5", "--out", str(tmp_path))
    assert other.returncode == 2 and "differs in: airframe" in other.stderr and "--force" in other.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == files
    help_text = run_script("export.py", "--help").stdout
    assert "--force" in help_text and "another --airframe" in " ".join(help_text.split())


@needs_cc
def test_the_documented_export_commands_share_one_out(tmp_path):
    """docs/export.md's commands, in their order, all into one exports/ (here a copy of the list at a small size:
    one learned and one classical policy, --verify at one seed): none refuses the folder the ones before it made."""
    from script_runs import run_script

    out = str(tmp_path / "exports")
    commands = [
        ["--policy", "pid", "--format", "c"],
        ["--policy", "pid", "ppo", "--format", "c"],
        *([["--policy", "ppo", "--format", "onnx"]] if importlib.util.find_spec("onnxruntime") else []),
        ["--policy", "ppo", "--format", "npz"],
        ["--policy", "pid", "--verify", "--seeds", "1", "--scenarios", "default"],
    ]
    for args in commands:
        run = run_script("export.py", *args, "--out", out)
        assert run.returncode == 0, (args, run.stderr)
    names = {p.name for p in Path(out).iterdir()}
    assert {"pid.c", "pid.h", "ppo.c", "ppo.h", "ppo.npz", "ppo.policy.json", "parity.json"} <= names
    evaluation = tmp_path / "eval"
    evaluation.mkdir()
    (evaluation / "summary.json").write_text("{}")  # another command's files: still refused
    run = run_script("export.py", "--policy", "pid", "--format", "c", "--out", str(evaluation))
    assert run.returncode == 2 and "without a recorded configuration" in run.stderr


@needs_cc
@pytest.mark.parametrize("algo", ["SAC", "TQC"])
def test_tanh_squashed_actors_export(algo, tmp_path):
    """A SAC/TQC actor (untrained, random weights): the float64 mean, C, ONNX and plain weights agree."""
    pytest.importorskip("onnxruntime")
    from agents import load_agent
    from agents.config import algo_class
    from agents.export.onnx_graph import OnnxPolicy, onnx_model
    from agents.export.writer import Recording
    from agents.policy import LearnedAgent
    from quad_attitude_env import QuadAttitudeEnv
    from quad_attitude_env.rollout import rollout_batch

    model = algo_class(algo)("MlpPolicy", QuadAttitudeEnv("default"), policy_kwargs={"net_arch": [32, 32]}, seed=0)
    agent = LearnedAgent(model, meta={"algo": algo})
    assert agent.mean_action is not None and agent.mean_action.squash
    rec = Recording(agent)
    trajs = rollout_batch(rec, seeds=range(2), scenario="default", record="metrics")
    lengths = [len(t.time) for t in trajs]
    obs = np.concatenate(rec.obs)
    theirs, _ = model.predict(obs, deterministic=True)
    assert np.abs(np.concatenate(rec.actions) - theirs).max() < 2e-6
    c_path = [p for p in export(agent, "sac", "c", tmp_path) if p.suffix == ".c"][0]
    assert parity.replay(CPolicy(build_shared(c_path)), rec, lengths) <= parity.REPLAY_TOL
    assert parity.replay(OnnxPolicy(onnx_model(agent, "sac")), rec, lengths) <= 1e-5
    (npz,) = [p for p in export(agent, "sac", "npz", tmp_path) if p.suffix == ".npz"]
    plain = load_agent(str(npz))
    assert np.array_equal(plain.predict(obs[:50], None, None, True)[0], agent.predict(obs[:50], None, None, True)[0])
