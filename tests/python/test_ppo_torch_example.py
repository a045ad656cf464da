"""Smoke test of examples/python/ppo_torch.py (needs Debian's python3-torch; skipped without it)."""
import csv
import importlib.util
import json
import os
import subprocess
import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch")

SRC = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
EXAMPLE = os.path.join(SRC, "examples", "python", "ppo_torch.py")


def load_example():
    spec = importlib.util.spec_from_file_location("ppo_torch", EXAMPLE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_running_mean_std_equals_the_whole_sample():
    ex = load_example()
    rng = np.random.default_rng(0)
    batches = [rng.normal(3.0, 2.0, (n, 4)) for n in (1, 7, 100, 33)]
    rms = ex.RunningMeanStd((4,))
    for b in batches:
        rms.update(torch.from_numpy(b))
    x = np.concatenate(batches)
    # The prior count 1e-4 (mean 0, var 1) shifts the statistics by ~1e-6.
    np.testing.assert_allclose(rms.mean.numpy(), x.mean(0), rtol=1e-5)
    np.testing.assert_allclose(rms.var.numpy(), x.var(0), rtol=1e-5)


def test_two_iterations_write_metrics_evals_and_a_policy(tmp_path):
    out = tmp_path / "run"
    env = dict(os.environ)
    r = subprocess.run([sys.executable, EXAMPLE, "--num-envs", "64", "--num-steps", "16", "--total-steps", "2048",
                        "--minibatches", "4", "--eval-every", "1", "--eval-episodes", "8", "--torch-threads", "1",
                        "--set", "sim.max_steps=100", "--out", str(out)],
                       env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    rows = list(csv.DictReader(open(out / "metrics.csv")))
    assert [int(x["iteration"]) for x in rows] == [1, 2]
    assert int(rows[-1]["env_steps"]) == 2048
    evals = list(csv.DictReader(open(out / "evals.csv")))
    assert len(evals) == 2 and all(0.0 <= float(e["success_rate"]) <= 1.0 for e in evals)
    s = json.load(open(out / "summary.json"))
    assert s["env_steps"] == 2048 and sum(s["random_outcomes"].values()) == 8
    p = torch.load(out / "policy.pt")
    assert set(p) >= {"actor", "obs_mean", "obs_var", "obs_clip", "config_toml"}
    assert "max_steps = 100" in p["config_toml"]


def test_bad_override_names_the_key():
    r = subprocess.run([sys.executable, EXAMPLE, "--set", "sim.no_such_key=1"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode != 0 and "sim.no_such_key" in r.stderr


def test_a_budget_below_one_iteration_is_refused():
    r = subprocess.run([sys.executable, EXAMPLE, "--total-steps", "1"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "less than one iteration" in r.stderr
