"""tools/seed_table.py: the per-seed records reproduce.sh keeps, the shipping choice and the table rows."""
import json
import os
import subprocess
import sys

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
TOOL = os.path.join(HERE, "..", "..", "tools", "seed_table.py")


def run(*args, check=True):
    p = subprocess.run([sys.executable, TOOL, *args], capture_output=True, text=True)
    if check:
        assert p.returncode == 0, p.stderr
    return p


def fake_run(root, seed, docked, episodes=1000, validation=None, wall=600.0):
    """A reproduce.sh seed directory: metrics.csv, eval/<suite>/summary.json, curve/, time_to_95.txt."""
    d = os.path.join(root, f"seed_{seed}")
    with_suite = {"random": docked}
    if validation is not None:
        with_suite["validation"] = validation
    for suite, k in with_suite.items():
        n = 10000 if suite == "validation" else episodes
        os.makedirs(os.path.join(d, "eval", suite))
        with open(os.path.join(d, "eval", suite, "summary.json"), "w") as f:
            json.dump({"episodes": n, "success_rate": k / n, "outcomes": {"docked": k}}, f)
    with open(os.path.join(d, "metrics.csv"), "w") as f:
        f.write("iteration,global_step,wall_s,sps\n")
        f.write("20,5242880,%.1f,1\n" % (wall / 10))
        f.write("40,10485760,%.1f,1\n" % wall)
    os.makedirs(os.path.join(d, "curve", "iter_20"))
    with open(os.path.join(d, "curve", "iter_20", "summary.json"), "w") as f:
        json.dump({"episodes": 1000, "outcomes": {"docked": 960}}, f)
    with open(os.path.join(d, "time_to_95.txt"), "w") as f:
        f.write("%.1f s, 5242880 env steps, iteration 20\n" % (wall / 10))
    with open(os.path.join(d, "config.toml"), "w") as f:
        f.write("[train]\nseed = %d\n" % seed)
    return d


def test_record_keeps_the_small_results_and_the_learning_curve(tmp_path):
    run_dir = fake_run(str(tmp_path / "runs"), 3, 990, validation=9950, wall=1200.0)
    dst = str(tmp_path / "results" / "case3_dvl" / "seed_3")
    run("--record", run_dir, dst)
    assert sorted(os.listdir(dst)) == ["config.toml", "curve.csv", "eval", "run.json", "time_to_95.txt"]
    assert sorted(os.listdir(os.path.join(dst, "eval"))) == ["random", "validation"]
    r = json.load(open(os.path.join(dst, "run.json")))
    assert r["global_step"] == 10485760 and r["wall_s"] == 1200.0
    assert r["env_steps_per_s"] == pytest.approx(10485760 / 1200.0)
    lines = open(os.path.join(dst, "curve.csv")).read().splitlines()
    assert lines == ["iteration,global_step,wall_s,docked,episodes", "20,5242880,120.0,960,1000"]


def test_record_refuses_a_run_without_evaluations(tmp_path):
    empty = tmp_path / "seed_1"
    empty.mkdir()
    p = run("--record", str(empty), str(tmp_path / "dst"), check=False)
    assert p.returncode == 1 and "summary.json" in p.stderr
    assert not (tmp_path / "dst").exists()


def test_best_is_the_most_validation_episodes_docked_ties_to_the_lower_seed(tmp_path):
    root = str(tmp_path / "case3_dvl")
    fake_run(root, 1, 999, validation=9900)
    fake_run(root, 2, 900, validation=9990)   # worse on `random`, best on validation: chosen
    fake_run(root, 4, 1000, validation=9990)  # a tie with seed 2: the lower seed wins
    assert run("--best", "validation", root).stdout.strip() == "2"
    p = run("--best", "thesis-7.2", root, check=False)
    assert p.returncode == 1 and "thesis-7.2" in p.stderr


def test_rows_name_the_worst_seed_with_its_wilson_interval_and_leave_out_validation(tmp_path):
    root = tmp_path / "case3_dvl"
    fake_run(str(root), 1, 998, validation=9990)
    fake_run(str(root), 2, 982, validation=9900)
    # A recorded seed (the shape the repository keeps) reads like a run directory.
    run("--record", fake_run(str(tmp_path / "runs"), 5, 1000, wall=900.0), str(root / "seed_5"))
    out = run(str(root), "--header").stdout
    rows = [l for l in out.splitlines() if l.startswith("| case3_dvl")]
    assert len(rows) == 1, out  # `random` only: validation is the shipping choice, not a result
    assert "| 3 | 99.3 % | seed 2: 982/1000 (98.2 %) | 97.2-98.9 % | 1: 998/1000, 2: 982/1000, 5: 1000/1000 |" in rows[0]
    assert "3 runs, 10 M env steps each, training wall time 10.0-15.0 min" in out
    assert "median 1.0 min over 3 seeds" in out


def test_transcribed_figures_of_a_lost_run_are_marked_and_counted(tmp_path):
    root = tmp_path / "case3_dvl"
    fake_run(str(root), 1, 998)
    lost = root / "seed_2"
    lost.mkdir()
    (lost / "transcribed.json").write_text(json.dumps({
        "source": "README of an earlier commit",
        "docked": {"random": [982, 1000]},
        "time_to_95_min": 4.2, "time_to_95_env_steps_millions": 26}))
    out = run(str(root)).stdout
    row = next(l for l in out.splitlines() if l.startswith("| case3_dvl | random |"))
    assert "| 2 | 99.0 % | seed 2: 982/1000 (98.2 %) |" in row and "1: 998/1000, 2*: 982/1000 |" in row
    assert "* seeds 2: figures of a run whose directory was lost" in out
    # seed 1: 60 s and 5.2 M env steps (its time_to_95.txt), seed 2: 4.2 min and 26 M (transcribed)
    assert "median 2.6 min over 2 seeds (1.0 min, 4.2 min); in env steps median 16 M (5 M, 26 M)" in out


def test_a_rerun_replaces_the_old_record_whole_and_keeps_the_shipping_note(tmp_path):
    root = tmp_path / "case3_dvl"
    lost = root / "seed_2"
    (lost / "eval" / "thesis-7.2").mkdir(parents=True)  # a suite the rerun does not evaluate
    (lost / "eval" / "thesis-7.2" / "summary.json").write_text(json.dumps({"episodes": 46, "outcomes": {"docked": 40}}))
    (lost / "transcribed.json").write_text(json.dumps({"docked": {"random": [982, 1000]}}))
    (lost / "SOURCE").write_text("models/case3_dvl.pt before the rerun\n")
    run("--record", fake_run(str(tmp_path / "runs"), 2, 995), str(lost))
    assert sorted(os.listdir(lost)) == ["SOURCE", "config.toml", "curve.csv", "eval", "run.json", "time_to_95.txt"]
    assert os.listdir(lost / "eval") == ["random"]
    out = run(str(root)).stdout
    row = next(l for l in out.splitlines() if l.startswith("| case3_dvl | random |"))
    assert "| 1 | 99.5 % |" in row and "2: 995/1000 |" in row  # counted once, not marked transcribed
    assert "transcribed" not in out
