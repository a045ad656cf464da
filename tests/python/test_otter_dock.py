"""Tests of the otter_dock Python module (run by ctest as python.otter_dock, PYTHONPATH=build/python)."""
import json
import os
import subprocess

import numpy as np
import pytest

import otter_dock

SRC = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
BUILD = os.environ.get("OTTER_BUILD_DIR", os.path.join(SRC, "build"))
CASE3 = os.path.join(SRC, "configs", "case3_dvl.toml")


def random_actions(n, seed=0):
    return np.random.default_rng(seed).uniform(-1, 1, (n, 2)).astype(np.float32)


# ---- the same numbers as the C++ env ---------------------------------------------------------------
def test_observations_rewards_and_flags_equal_the_cpp_env(tmp_path):
    tool = os.path.join(BUILD, "otter_rollout")
    if not os.path.exists(tool):
        pytest.skip("otter_rollout not built")
    n, steps, seed = 48, 300, 5
    out = tmp_path / "env.csv"
    subprocess.run([tool, "env", "--config", CASE3, "--envs", str(n), "--steps", str(steps), "--seed", str(seed),
                    "--threads", "1", "--policy", "random", "--out", str(out)], check=True)
    ref = np.loadtxt(out, delimiter=",", skiprows=1)
    env = otter_dock.DockingVecEnv(config=CASE3, num_envs=n, seed=seed, threads=1)
    d = env.single_observation_space.shape[0]
    obs, _ = env.reset(seed=seed)
    rows = ref[ref[:, 0] == 0]
    np.testing.assert_array_equal(obs, rows[:, 2:2 + d].astype(np.float32))
    ended = 0
    for k in range(steps):
        obs, rew, term, trunc, info = env.step(otter_dock._core.random_actions(seed, n, k))
        rows = ref[ref[:, 0] == k + 1]
        np.testing.assert_array_equal(obs, rows[:, 2:2 + d].astype(np.float32), err_msg=f"step {k + 1}")
        np.testing.assert_array_equal(rew, rows[:, 2 + d].astype(np.float32))
        np.testing.assert_array_equal(term, rows[:, 3 + d] != 0)
        np.testing.assert_array_equal(trunc, rows[:, 4 + d] != 0)
        ended += int(term.sum() + trunc.sum())
    assert ended > 0  # autoresets were compared too


def test_true_obs_is_the_observation_of_an_exactly_measured_env():
    noisy = {"faults.enabled": True, "obs.valid_flags": True, "sim.max_steps": 120}
    exact = dict(noisy, **{"faults.enabled": False, "sensors.enabled": False})
    a = otter_dock.DockingVecEnv(config=CASE3, num_envs=40, seed=3, threads=1, overrides=noisy, true_obs=True)
    b = otter_dock.DockingVecEnv(config=CASE3, num_envs=40, seed=3, threads=1, overrides=exact)
    a.reset(seed=3)
    obs_b, _ = b.reset(seed=3)
    np.testing.assert_array_equal(a.true_obs(), obs_b)
    ended = 0
    for k in range(300):
        act = random_actions(40, k)
        obs_a, *_, info_a = a.step(act)
        obs_b, *_, info_b = b.step(act)
        np.testing.assert_array_equal(a.true_obs(), obs_b, err_msg=f"step {k}")
        if info_a:
            np.testing.assert_array_equal(info_a["_final_true_obs"], info_b["_final_obs"])
            np.testing.assert_array_equal(info_a["final_true_obs"], info_b["final_obs"])
            ended += int(info_a["_final_true_obs"].sum())
            assert "final_true_obs" not in info_b  # only with true_obs=True
        assert not np.array_equal(obs_a, a.true_obs())  # the policy's observation is measured
    assert ended > 40
    with pytest.raises(RuntimeError, match="true_obs=True"):
        b.true_obs()


def test_thread_count_changes_nothing():
    outs = []
    for threads in (1, 2):
        env = otter_dock.DockingVecEnv(config=CASE3, num_envs=512, seed=3, threads=threads, copy=True)
        env.reset()
        for k in range(200):
            obs, rew, term, trunc, _ = env.step(random_actions(512, k))
        outs.append((obs, rew, term, trunc, env.counters()))
    for a, b in zip(outs[0][:4], outs[1][:4]):
        np.testing.assert_array_equal(a, b)
    assert outs[0][4] == outs[1][4]


# ---- zero copy and bad input -----------------------------------------------------------------------
def _addr(a):
    return a.__array_interface__["data"][0]


def test_views_are_the_envs_buffers_every_step():
    env = otter_dock.DockingVecEnv(config=CASE3, num_envs=64, seed=1, threads=1)
    obs0, _ = env.reset()
    first = [_addr(x) for x in env.step(random_actions(64))[:4]]
    assert _addr(obs0) == first[0]
    for k in range(5):
        obs, rew, term, trunc, _ = env.step(random_actions(64, k))
        assert [_addr(x) for x in (obs, rew, term, trunc)] == first
    assert not obs.flags.writeable and not rew.flags.writeable
    assert obs.dtype == np.float32 and term.dtype == np.bool_ and obs.shape == (64, env.single_observation_space.shape[0])
    with pytest.raises(ValueError):
        obs[0, 0] = 1.0
    before = obs.copy()
    env.step(random_actions(64, 99))
    assert not np.array_equal(before, obs)  # overwritten by the next step, as documented
    # copy=True: fresh arrays with the same values.
    env2 = otter_dock.DockingVecEnv(config=CASE3, num_envs=64, seed=1, threads=1, copy=True)
    o2, _ = env2.reset()
    assert _addr(o2) != _addr(env2.reset()[0])


def test_actions_of_any_float_layout_give_the_same_step():
    a32 = random_actions(64, 7)
    results = []
    for a in (a32, a32.astype(np.float64), np.asfortranarray(a32), np.repeat(a32, 2, axis=0)[::2], a32.tolist()):
        env = otter_dock.DockingVecEnv(config=CASE3, num_envs=64, seed=2, threads=1, copy=True)
        env.reset()
        results.append(env.step(a)[0])
    for r in results[1:]:
        np.testing.assert_array_equal(results[0], r)


def test_bad_actions_are_clear_errors_or_sanitised():
    env = otter_dock.DockingVecEnv(config=CASE3, num_envs=16, seed=1, threads=1)
    env.reset()
    with pytest.raises(ValueError, match=r"shape \(16, 2\)"):
        env.step(np.zeros((16, 3), np.float32))
    with pytest.raises(ValueError, match=r"shape \(16, 2\)"):
        env.step(np.zeros(32, np.float32))
    with pytest.raises(ValueError, match="float32 or float64"):
        env.step(np.zeros((16, 2), np.int64))
    bad = np.full((16, 2), np.nan, np.float32)
    bad[::2] = 1e30
    for _ in range(20):
        obs, rew, _, _, _ = env.step(bad)
    assert np.isfinite(obs).all() and np.isfinite(rew).all()
    c = env.counters()
    assert c["nonfinite_actions"] == 20 * 16 and c["clipped_actions"] == 20 * 16 and c["diverged"] == 0


def test_config_errors_name_the_key():
    with pytest.raises(otter_dock.ConfigError, match="reward.no_such_key"):
        otter_dock.DockingVecEnv(config=CASE3, num_envs=4, overrides={"reward.no_such_key": 1.0})
    with pytest.raises(ValueError, match="sim.h"):
        otter_dock.DockingVecEnv(config=CASE3, num_envs=4, overrides={"sim.h": -1.0})
    with pytest.raises(ValueError, match="num_envs"):
        otter_dock.DockingVecEnv(config=CASE3, num_envs=0)
    env = otter_dock.DockingVecEnv(config="case1", num_envs=4, overrides={"sim.propeller": "lag"})
    assert env.config_name == "case1" and 'propeller = "lag"' in env.config_toml


# ---- Gymnasium conventions -------------------------------------------------------------------------
def test_spaces_and_metadata():
    env = otter_dock.DockingVecEnv(config=CASE3, num_envs=8)
    assert env.num_envs == 8
    assert env.single_observation_space.shape == (10,) and env.observation_space.shape == (8, 10)
    assert env.single_action_space.shape == (2,) and env.action_space.shape == (8, 2)
    assert np.all(env.single_action_space.low == -1) and np.all(env.single_action_space.high == 1)
    assert env.metadata["autoreset_mode"] == otter_dock.AutoresetMode.SAME_STEP
    assert otter_dock.DockingVecEnv(config="case2", num_envs=2).single_observation_space.shape == (8,)


def test_same_step_autoreset_infos():
    n = 256
    env = otter_dock.DockingVecEnv(config=CASE3, num_envs=n, seed=4, threads=1)
    env.reset()
    seen = 0
    for k in range(600):
        obs, rew, term, trunc, info = env.step(random_actions(n, k))
        ended = term | trunc
        terms = env.reward_terms()
        total = (terms["r_ed"] + terms["r_ed_dot"] + terms["r_epsi"] + terms["r_u"] - terms["r_n"] - terms["r_adot"]
                 - terms["r_over"] + terms["terminal"])
        np.testing.assert_allclose(total, rew, rtol=1e-5, atol=1e-4)
        if not ended.any():
            assert info == {}
            continue
        seen += int(ended.sum())
        for key in ("final_obs", "final_info", "episode", "outcome", "success"):
            np.testing.assert_array_equal(info["_" + key], ended)
        fi = info["final_info"]
        np.testing.assert_array_equal(fi["_episode"], ended)
        assert set(info["episode"]) >= {"r", "l", "t", "_r", "_l", "_t"}
        i = int(np.flatnonzero(ended)[0])
        assert not np.array_equal(info["final_obs"][i], obs[i])   # obs[i] is the next episode's first
        assert obs[i, 7] == -1.0                                   # step number n = 0 -> -1
        assert info["episode"]["l"][i] >= 1
        assert info["episode"]["t"][i] == pytest.approx(info["episode"]["l"][i] * env.control_period)
        name = otter_dock.OUTCOMES[info["outcome"][i]]
        assert name in otter_dock.OUTCOMES[1:]
        assert info["success"][i] == (name == "docked")
        assert (name == "step_limit") == bool(trunc[i])
        assert env.outcomes()[i] == info["outcome"][i]
        np.testing.assert_array_equal(info["outcome"] != 0, ended)
        idx, states = env.final_states()
        assert states.shape == (len(idx), 12) and np.isfinite(states).all()
    assert seen > 0


# ---- collision and fault records -------------------------------------------------------------------
def _run_full_ahead(overrides, n=64, seed=2, steps=1500):
    """Full ahead from the case-1 starts (heading roughly for the dock) until every env has ended
    an episode; finished()'s arrays of each env's first episode, in env order."""
    env = otter_dock.DockingVecEnv(config="case1", num_envs=n, seed=seed, threads=1, overrides=overrides)
    env.reset()
    ahead = np.ones((n, 2), np.float32)
    records, done = [], np.zeros(n, bool)
    for _ in range(steps):
        env.step(ahead)
        fin = env.finished()
        if len(fin["env"]):
            records.append(fin)
            done[fin["env"]] = True
        if done.all():
            break
    assert done.all()
    rec = {k: np.concatenate([r[k] for r in records]) for k in records[0]}
    first = np.flatnonzero(rec["episode"] == 0)
    first = first[np.argsort(rec["env"][first])]
    rec = {k: v[first] for k, v in rec.items()}
    np.testing.assert_array_equal(rec["env"], np.arange(n))
    return rec


def test_finished_reports_collisions_with_the_dock():
    rec = _run_full_ahead({"dock.collision": "report"})
    hit = rec["collisions"] > 0
    assert 5 <= hit.sum() < len(hit)  # the starts heading at the dock hit it, the others miss
    # At full ahead the hull meets the body fast, near the face (the centre about 1 m in front of
    # it, up to the body's width beside the centreline), some steps into the episode.
    assert (rec["collision_speed"][hit] > 1.0).all()
    assert (rec["collision_step"][hit] >= 1).all() and (rec["collision_step"][hit] <= rec["length"][hit]).all()
    assert (np.abs(rec["collision_x"][hit] - 1.0) < 1.2).all()
    assert (np.abs(rec["collision_y"][hit]) < 1.6 + 1.1).all()
    assert (rec["collision_step"][~hit] == -1).all() and np.isnan(rec["collision_speed"][~hit]).all()
    assert np.isnan(rec["collision_x"][~hit]).all() and np.isnan(rec["collision_y"][~hit]).all()
    # "report" changes no outcome: through the dock and out of the area.
    names = [otter_dock.OUTCOMES[o] for o in rec["outcome"][hit]]
    assert "collision" not in names
    # "fail": the first collision ends the episode, in the step recorded.
    fail = _run_full_ahead({"dock.collision": "fail"})
    fhit = fail["collisions"] > 0
    np.testing.assert_array_equal(fhit, hit)  # the same envs: "report" ran the same until the collision
    np.testing.assert_array_equal(fail["collision_step"], rec["collision_step"])
    np.testing.assert_array_equal(fail["collision_speed"][hit], rec["collision_speed"][hit])
    assert all(otter_dock.OUTCOMES[o] == "collision" for o in fail["outcome"][fhit])
    np.testing.assert_array_equal(fail["length"][fhit], fail["collision_step"][fhit])
    assert fail["collisions"][fhit].max() == 1
    # "off" (every case file's default) records nothing.
    off = _run_full_ahead({})
    assert (off["collisions"] == 0).all() and (off["collision_step"] == -1).all()
    assert off["fault_events"].shape == (len(off["env"]), 4) and (off["fault_events"] == 0).all()


def test_finished_reports_sensor_faults():
    assert otter_dock.FAULT_KINDS == ("pos_dropout", "pos_outlier", "psi_frozen", "dvl_dropout")
    rec = _run_full_ahead({"faults.enabled": True, "faults.pos_dropout_rate": 2.0, "faults.pos_outlier_prob": 0.05,
                           "faults.psi_freeze_rate": 2.0, "faults.dvl_dropout_rate": 2.0}, steps=3000)
    ev, st = rec["fault_events"], rec["fault_steps"]
    assert ev.shape == st.shape == (len(rec["env"]), 4) and ev.dtype == np.int32
    assert (ev.sum(axis=0) > 0).all()                  # every kind happened
    assert (st >= ev).all()                            # an event is active in at least one observation
    assert (st <= rec["length"][:, None] + 1).all()    # observations 0..length


def test_evaluate_returns_the_collision_and_fault_sections():
    def full_ahead(obs):
        return np.ones((obs.shape[0], 2), np.float32)

    s = otter_dock.evaluate(full_ahead, "thesis-7.1", config="case1")
    c = s["collisions"]  # recorded in every evaluation, also with dock.collision = "off"
    assert set(c) == {"episodes", "events", "speed_at_contact", "max_speed_at_contact"}
    assert 1 <= c["episodes"] <= 5 and c["events"] >= c["episodes"]  # at least (9, 0, 180°) goes straight in
    assert c["speed_at_contact"]["n"] == c["episodes"] and c["speed_at_contact"]["median"] > 1.0
    assert c["max_speed_at_contact"] >= c["speed_at_contact"]["median"]
    assert s["outcomes"]["collision"] == 0
    assert s["faults"]["enabled"] is False
    assert all(s["faults"][k] == {"events": 0, "episodes": 0} for k in otter_dock.FAULT_KINDS)
    f = otter_dock.evaluate(full_ahead, "thesis-7.1", config="case1", overrides={"dock.collision": "fail"})
    assert f["outcomes"]["collision"] == c["episodes"] and f["collisions"]["episodes"] == c["episodes"]
    # The faults section of a run with faults, as otter_eval writes it.
    g = otter_dock.evaluate("scripted", "thesis-7.2", overrides={"faults.enabled": True, "faults.pos_dropout_rate": 1.0})
    assert g["faults"]["enabled"] is True
    assert g["faults"]["pos_dropout"]["events"] > 0 and 0 < g["faults"]["pos_dropout"]["episodes"] <= 46


# ---- Stable-Baselines3 adapter ---------------------------------------------------------------------
def test_sb3_adapter_contract():
    n = 128
    venv = otter_dock.SB3VecEnv(config=CASE3, num_envs=n, seed=9, threads=1)
    assert venv.num_envs == n and venv.observation_space.shape == (10,) and venv.action_space.shape == (2,)
    venv.seed(9)
    obs = venv.reset()
    assert obs.shape == (n, 10)
    saw_terminal = False
    for k in range(600):
        venv.step_async(random_actions(n, k))
        obs, rew, dones, infos = venv.step_wait()
        assert obs.shape == (n, 10) and rew.shape == (n,) and dones.dtype == np.bool_
        assert isinstance(infos, list) and len(infos) == n
        for i in np.flatnonzero(dones):
            inf = infos[i]
            saw_terminal = True
            assert inf["terminal_observation"].shape == (10,)
            assert isinstance(inf["TimeLimit.truncated"], bool)
            assert set(inf["episode"]) == {"r", "l", "t"}
            assert inf["is_success"] == (inf["outcome"] == "docked")
        for i in np.flatnonzero(~dones):
            assert infos[i] == {}
    assert saw_terminal
    assert venv.get_attr("num_envs") == [n] * n and venv.env_is_wrapped(object) == [False] * n
    with pytest.raises(RuntimeError):
        venv.step_wait()
    venv.close()


# ---- evaluation from Python ------------------------------------------------------------------------
def test_evaluate_scripted_docks_table_71():
    s = otter_dock.evaluate("scripted", "thesis-7.1", config="case1")
    assert s["suite"] == "thesis-7.1" and s["episodes"] == 5
    assert s["outcomes"]["docked"] == 5 and s["policy_kind"] == "scripted"


def test_evaluate_equals_otter_eval(tmp_path):
    model = os.path.join(SRC, "models", "case3_dvl.pt")
    tool = os.path.join(BUILD, "otter_eval")
    if not (os.path.exists(model) and os.path.exists(tool)):
        pytest.skip("no shipped policy or otter_eval")
    py = otter_dock.evaluate(model, "random", episodes=200, seed=3)
    subprocess.run([tool, "--policy", model, "--suite", "random", "--episodes", "200", "--seed", "3", "--threads", "1",
                    "--no-plots", "--no-trajectories", "--out", str(tmp_path)], check=True, capture_output=True)
    cli = json.load(open(tmp_path / "summary.json"))
    for k in ("wall_s", "command"):
        py.pop(k)
        cli.pop(k)
    assert py == cli
    with pytest.raises(otter_dock.CheckpointError):
        otter_dock.evaluate(str(tmp_path / "missing.pt"), "random")
    with pytest.raises(otter_dock.EvalError):
        otter_dock.evaluate("scripted", "no-such-suite")


def test_evaluate_a_python_callable():
    seen = []

    def full_ahead(obs):
        seen.append((obs.shape, obs.dtype))
        return np.ones((obs.shape[0], 2))  # float64: converted

    s = otter_dock.evaluate(full_ahead, "thesis-7.1", config="case1")
    assert s["policy"] == "full_ahead" and s["policy_kind"] == "python" and s["episodes"] == 5
    # Straight on at full thrust from x0 >= 5 m, heading for the dock: nothing stops at the dock.
    assert s["outcomes"]["docked"] == 0 and sum(s["outcomes"].values()) == 5
    d = otter_dock.DockingVecEnv(config="case1", num_envs=1).single_observation_space.shape[0]
    assert seen[0] == ((5, d), np.float32)
    assert all(shape[1] == d and 1 <= shape[0] <= 5 for shape, _ in seen)
    assert seen[-1][0][0] < 5  # the batch shrinks as episodes end
    # Deterministic: the same callable gives the same summary.
    again = otter_dock.evaluate(full_ahead, "thesis-7.1", config="case1")
    for k in ("wall_s",):
        s.pop(k)
        again.pop(k)
    assert s == again


def test_evaluate_callable_errors():
    with pytest.raises(ValueError, match=r"returned shape \(5,\), expected \(5, 2\)"):
        otter_dock.evaluate(lambda obs: np.zeros(obs.shape[0]), "thesis-7.1", config="case1", name="flat")
    with pytest.raises(ValueError, match="expected an array of shape"):
        otter_dock.evaluate(lambda obs: "ahead", "thesis-7.1", config="case1")

    class Boom(RuntimeError):
        pass

    def boom(obs):
        raise Boom("policy failed")

    with pytest.raises(Boom, match="policy failed"):
        otter_dock.evaluate(boom, "thesis-7.1", config="case1")
    with pytest.raises(ValueError, match="stochastic"):
        otter_dock.evaluate(boom, "thesis-7.1", config="case1", stochastic=True)


def test_mirror_of_the_task_and_its_refusal():
    env = otter_dock.DockingVecEnv(config=CASE3, num_envs=8, seed=0)
    m = env.mirror()
    assert m["obs_index"].shape == (env._env.obs_dim,)
    assert list(m["act_index"]) == [1, 0]
    # an involution: mirroring twice gives the observation back
    obs = env.reset(seed=1)[0]
    twice = (obs[:, m["obs_index"]] * m["obs_sign"])[:, m["obs_index"]] * m["obs_sign"]
    np.testing.assert_array_equal(twice, obs)
    # y~ (row 1) is negated, x~ (row 0) kept
    assert m["obs_sign"][0] == 1 and m["obs_sign"][1] == -1
    asym = otter_dock.DockingVecEnv(config=CASE3, num_envs=8, seed=0, overrides={"world.y_d": 0.5})
    with pytest.raises(ValueError, match="world.y_d"):
        asym.mirror()
