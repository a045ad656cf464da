"""scripts/reproduce.sh end to end with SMOKE_STEPS (the recipe with a tiny budget, as CI runs it):
training, every evaluation, the time to 95 % and the table rows, nothing recorded or shipped.
Needs the built otter_train and otter_eval (OTTER_BUILD_DIR, set by ctest); skipped without them."""
import hashlib
import json
import os
import subprocess
import tomllib

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.abspath(os.path.join(HERE, "..", ".."))
SCRIPT = os.path.join(ROOT, "scripts", "reproduce.sh")
BUILD = os.environ.get("OTTER_BUILD_DIR", "")

needs_build = pytest.mark.skipif(
    not (BUILD and os.access(os.path.join(BUILD, "otter_train"), os.X_OK)
         and os.access(os.path.join(BUILD, "otter_eval"), os.X_OK)),
    reason="needs OTTER_BUILD_DIR with otter_train and otter_eval")


def reproduce(tmp_path, *args, **env):
    e = dict(os.environ, BUILD_DIR=BUILD, OUT=str(tmp_path / "out"), THREADS="1", **env)
    return subprocess.run(["bash", SCRIPT, *args], capture_output=True, text=True, env=e, timeout=600)


def digest(path):
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


@needs_build
def test_smoke_run_trains_evaluates_and_records_nothing(tmp_path):
    shipped = os.path.join(ROOT, "models", "case3_dvl.pt")
    before = digest(shipped)
    seeds_dir = os.path.join(ROOT, "results", "seeds", "case3_dvl")
    seeds_before = sorted(os.listdir(seeds_dir))
    p = reproduce(tmp_path, "case3_dvl", "9", SMOKE_STEPS="300000")
    assert p.returncode == 0, p.stdout + p.stderr
    assert "smoke run" in p.stdout
    run = tmp_path / "out" / "case3_dvl" / "seed_9"
    # The recipe with the smoke budget: its task file and learner settings, seed 9.
    cfg = (run / "config.toml").read_text()
    assert "total_steps = 300000" in cfg
    assert "ent_coef = 0.005" in cfg
    assert "seed = 9" in cfg
    assert 'kernel = "torch"' in cfg  # the kernel the recorded seeds were trained with
    assert "reached train.total_steps" in (run / "train.log").read_text()
    for suite in ("thesis-7.2", "current-grid", "random", "random-fresh", "validation"):
        s = json.loads((run / "eval" / suite / "summary.json").read_text())
        assert s["episodes"] == {"thesis-7.2": 46, "current-grid": 270, "random": 1000,
                                 "random-fresh": 1000, "validation": 10000}[suite], suite
    # Two iterations leave no permanent checkpoint to judge the time to 95 % by.
    assert (run / "time_to_95.txt").read_text().strip() == "not reached"
    assert "| case3_dvl | current-grid | 1 |" in p.stdout  # the table rows, from the run itself
    assert digest(shipped) == before
    assert sorted(os.listdir(seeds_dir)) == seeds_before


@needs_build
def test_smoke_run_refuses_bad_budgets_and_shipping(tmp_path):
    p = reproduce(tmp_path, "case1", "1", SMOKE_STEPS="lots")
    assert p.returncode == 2 and "SMOKE_STEPS must be a positive integer" in p.stderr
    p = reproduce(tmp_path, "case1", "1", SMOKE_STEPS="1000", SHIP="best")
    assert p.returncode == 2 and "ships nothing" in p.stderr
    p = reproduce(tmp_path, "case1", "1", KERNEL="blas")
    assert p.returncode == 2 and "KERNEL must be 'torch' or 'fused'" in p.stderr
    assert not (tmp_path / "out").exists()


@needs_build
def test_off_policy_recipe_smoke_run(tmp_path):
    # An off-policy recipe: its learner, the learner's own envs, checkpoints every 10 iterations
    # (latest.pt holds the replay buffer), every evaluation of its final checkpoint.
    p = reproduce(tmp_path, "case1_td3", "3", SMOKE_STEPS="24576")
    assert p.returncode == 0, p.stdout + p.stderr
    run = tmp_path / "out" / "case1_td3" / "seed_3"
    cfg = (run / "config.toml").read_text()
    for line in ('algo = "td3"', "envs = 128", "checkpoint_every = 10", "keep_every = 10", "total_steps = 24576",
                 "seed = 3"):
        assert line in cfg, line
    assert "[td3]" in cfg and "[ppo]" not in cfg
    for suite in ("thesis-7.1", "random", "random-fresh", "validation"):
        s = json.loads((run / "eval" / suite / "summary.json").read_text())
        assert s["episodes"] == {"thesis-7.1": 5, "random": 1000, "random-fresh": 1000, "validation": 10000}[suite], suite
    assert "| case1_td3 | thesis-7.1 | 1 |" in p.stdout


@needs_build
def test_two_phase_recipe_smoke_run(tmp_path):
    # case3_solid: a first run with the dock solid, then a second one warm-started from its final
    # checkpoint at a fifth of the learning rate; the evaluations are of the second one's.
    p = reproduce(tmp_path, "case3_solid", "2", SMOKE_STEPS="300000")
    assert p.returncode == 0, p.stdout + p.stderr
    first = tmp_path / "out" / "case3_solid" / "seed_2.phase1"
    run = tmp_path / "out" / "case3_solid" / "seed_2"
    cfg = {}
    for d in (first, run):
        with open(d / "config.toml", "rb") as f:
            c = cfg[d] = tomllib.load(f)
        assert c["dock"]["collision"] == "fail" and c["dock"]["berth_docks"] is True, d
        assert c["current"]["speed_max"] == 0.6 and c["ppo"]["mirror"] is True, d
        assert c["ppo"]["ent_coef"] == 0.005, d
        assert c["train"]["total_steps"] == 300000 and c["train"]["seed"] == 2, d
        assert "reached train.total_steps" in (d / "train.log").read_text()
    assert cfg[first]["ppo"]["lr"] == 3e-4 and cfg[run]["ppo"]["lr"] == 1e-4
    assert cfg[run]["train"]["init_from"] == f"{first}/checkpoints/latest.pt"
    assert not (first / "eval").exists()
    for suite in ("thesis-7.2", "current-grid", "random", "random-fresh", "validation"):
        assert (run / "eval" / suite / "summary.json").exists(), suite
    assert (run / "time_to_95.txt").read_text().strip() == "not reached"
    # Run again: both phases are found finished and nothing is trained twice.
    again = reproduce(tmp_path, "case3_solid", "2", SMOKE_STEPS="300000")
    assert again.returncode == 0, again.stdout + again.stderr
    assert again.stdout.count("already trained") == 2
    assert "otter_train --config" not in again.stdout


@needs_build
@pytest.mark.skipif(bool(os.environ.get("OTTER_SANITIZE")),
                    reason="seven training phases take about 10 min under the sanitizers; the two-phase run covers the code")
def test_robust_chain_smoke_run(tmp_path):
    # case3_robust: seven phases, each warm-started from the one before, the changes cumulative
    # (case3_solid's two, then the conditions of issue #14, the flags and shaft speeds, dead
    # reckoning, u_d_near = 0.15, the navigation filter with wider current directions); every
    # suite evaluated clean, `faults` under faults, the random draws at the tables' directions.
    p = reproduce(tmp_path, "case3_robust", "4", SMOKE_STEPS="300000")
    assert p.returncode == 0, p.stdout + p.stderr
    root = tmp_path / "out" / "case3_robust"
    dirs = [root / f"seed_4.phase{k}" for k in range(1, 7)] + [root / "seed_4"]
    cfg = []
    for d in dirs:
        with open(d / "config.toml", "rb") as f:
            cfg.append(tomllib.load(f))
        assert "reached train.total_steps" in (d / "train.log").read_text(), d
    for k, c in enumerate(cfg):
        assert c["dock"]["collision"] == "fail" and c["ppo"]["mirror"] is True, k
        assert c["train"]["init_from"] == ("" if k == 0 else f"{dirs[k - 1]}/checkpoints/latest.pt"), k
        assert c["ppo"]["lr"] == (3e-4 if k == 0 else 1e-4), k
        assert c["faults"]["enabled"] is (k >= 2), k
        assert c["randomize"]["enabled"] is (k >= 2), k
        assert c["sim"]["propeller"] == ("lag" if k >= 2 else "instant"), k
        assert c["ppo"]["kernel"] == ("fused" if k >= 2 else "torch"), k
        assert c["obs"]["valid_flags"] is (k >= 3) and c["obs"]["shaft_speeds"] is (k >= 3), k
        assert c["obs"]["dead_reckoning"] is (k >= 4), k
        assert c["reward"]["u_d_near"] == (0.15 if k >= 5 else 0.2), k
        assert c["obs"]["nav_filter_tau_s"] == (0.5 if k == 6 else 0.0), k
        assert (c["current"]["dir_min_deg"], c["current"]["dir_max_deg"]) == ((105.0, 255.0) if k == 6 else (120.0, 240.0)), k
    ev = dirs[-1] / "eval"
    for suite in ("thesis-7.2", "current-grid", "faults", "random", "random-fresh", "validation"):
        c = tomllib.loads(json.loads((ev / suite / "summary.json").read_text())["config_toml"])
        assert c["faults"]["enabled"] is (suite == "faults"), suite
        assert c["randomize"]["enabled"] is False and c["current"]["model"] == "constant", suite
        assert c["sim"]["propeller"] == "lag" and c["dock"]["collision"] == "fail", suite
        assert (c["current"]["dir_min_deg"], c["current"]["dir_max_deg"]) == (120.0, 240.0), suite
    assert "| case3_robust | faults | 1 |" in p.stdout
