"""otter-dock's batched docking environment from Python.

    import otter_dock
    env = otter_dock.DockingVecEnv(config="configs/case3_dvl.toml", num_envs=4096, seed=0)
    obs, info = env.reset()
    obs, reward, terminated, truncated, info = env.step(actions)   # actions: (num_envs, 2)

DockingVecEnv follows Gymnasium 1.x's VectorEnv conventions with same-step autoreset
(``AutoresetMode.SAME_STEP``): when env i's episode ends in a step, ``terminated[i]`` or
``truncated[i]`` is set, ``obs[i]`` is already the first observation of its next episode, and the
ended episode's last observation is ``info["final_obs"][i]`` (mask ``info["_final_obs"]``). Its
statistics are in ``info["final_info"]`` (mask ``info["_final_info"]``) and, in the style of
Gymnasium's RecordEpisodeStatistics, ``info["episode"]`` (``r`` return, ``l`` length in steps,
``t`` simulated seconds; mask ``info["_episode"]``); ``info["success"]`` says whether it docked and
``info["outcome"]`` how it ended (uint8 codes, ``OUTCOMES[code]`` names them, 0 = running).

Zero copy: ``obs``, ``reward``, ``terminated`` and ``truncated`` are read-only numpy views of the
C++ env's own buffers, the same arrays every step, overwritten by the next ``step()``/``reset()``.
Pass ``copy=True`` to get fresh arrays instead. Actions: any float32 or float64 array of shape
``(num_envs, 2)`` in [-1, 1] (float32 and C-contiguous: no copy); values outside are clipped and
NaN/inf replaced by 0 by the env, which counts them (``counters()``).

The SB3 adapter (``SB3VecEnv``) and ``evaluate()`` (a suite run of ``otter_eval``) are below.
The task, the observation and the reward are documented in docs/docking-task.md.
"""

import enum
import json
import os

import numpy as np

from . import _core

__all__ = ["DockingVecEnv", "SB3VecEnv", "evaluate", "Box", "AutoresetMode", "REWARD_TERMS", "OUTCOMES",
           "FAULT_KINDS", "ConfigError", "CheckpointError", "EvalError", "default_config_dir"]

REWARD_TERMS = tuple(_core.REWARD_TERMS)  # "r_ed", "r_ed_dot", ..., "terminal"
OUTCOMES = tuple(_core.OUTCOMES)          # "running", "docked", "out_of_bounds", "step_limit", "diverged", "collision"
FAULT_KINDS = tuple(_core.FAULT_KINDS)    # "pos_dropout", "pos_outlier", "psi_frozen", "dvl_dropout"
ConfigError = _core.ConfigError           # subclasses of ValueError
CheckpointError = _core.CheckpointError
EvalError = _core.EvalError

try:  # Gymnasium's own types when it is installed
    from gymnasium.spaces import Box
    from gymnasium.vector import AutoresetMode
except ImportError:  # pragma: no cover - depends on the machine
    class Box:
        """A minimal stand-in for gymnasium.spaces.Box: shape, dtype, low, high."""

        def __init__(self, low, high, shape, dtype=np.float32):
            self.shape = tuple(shape)
            self.dtype = np.dtype(dtype)
            self.low = np.full(self.shape, low, dtype=self.dtype)
            self.high = np.full(self.shape, high, dtype=self.dtype)

        def contains(self, x):
            x = np.asarray(x)
            return x.shape == self.shape and bool(np.all(x >= self.low) and np.all(x <= self.high))

        def sample(self, rng=None):
            rng = rng or np.random.default_rng()
            lo = np.where(np.isfinite(self.low), self.low, -1.0)
            hi = np.where(np.isfinite(self.high), self.high, 1.0)
            return rng.uniform(lo, hi).astype(self.dtype)

        def __repr__(self):
            return f"Box({self.low.min()}, {self.high.max()}, {self.shape}, {self.dtype})"

    class AutoresetMode(enum.Enum):
        """Gymnasium 1.x's autoreset modes (this env implements SAME_STEP)."""
        NEXT_STEP = "NextStep"
        SAME_STEP = "SameStep"
        DISABLED = "Disabled"


def default_config_dir():
    """Where case names ("case3_dvl") are looked up: $OTTER_CONFIG_DIR, else the source tree's
    configs/ that this module was built from."""
    if "OTTER_CONFIG_DIR" in os.environ:
        return os.environ["OTTER_CONFIG_DIR"]
    try:
        from ._build_info import CONFIG_DIR
    except ImportError:  # pragma: no cover
        CONFIG_DIR = "configs"
    return CONFIG_DIR


def _config_list(config):
    if config is None:
        return []
    if isinstance(config, (str, os.PathLike)):
        config = [config]
    out = []
    for c in config:
        c = os.fspath(c)
        if not os.path.exists(c) and not os.path.isabs(c):
            # "case1" or "case1.toml": a file of the source tree's configs/.
            name = c if c.endswith(".toml") else c + ".toml"
            cand = os.path.join(default_config_dir(), os.path.basename(name))
            if os.path.exists(cand):
                c = cand
        out.append(c)
    return out


def _override_list(overrides):
    """{"sim.propeller": "lag", "reward.C_ed": 2.5} -> ['sim.propeller="lag"', 'reward.C_ed=2.5']."""
    if not overrides:
        return []
    if isinstance(overrides, (list, tuple)):
        return [str(o) for o in overrides]
    out = []
    for k, v in overrides.items():
        if isinstance(v, bool):
            s = "true" if v else "false"
        elif isinstance(v, str):
            s = json.dumps(v)  # a TOML basic string
        elif isinstance(v, (list, tuple)):
            s = "[" + ", ".join(json.dumps(x) for x in v) + "]"
        else:
            s = repr(v)
        out.append(f"{k}={s}")
    return out


class DockingVecEnv:
    """N Otter docking episodes in lock-step (C++ DockingEnv), Gymnasium 1.x VectorEnv style.

    config: a task file, a list of files merged in order, or a case name ("case3_dvl"); None: the
    built-in defaults (case 3 with measured current). overrides: {"table.key": value} or
    ["table.key=value"]. threads: the env's OpenMP threads (0 = all cores; results never depend
    on it). seed: the seed of the first reset() without its own. copy: return fresh arrays from
    reset/step instead of the env's buffers. true_obs: also compute the observation of the true
    state (true_obs(), info["final_true_obs"]), for an asymmetric critic.
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}
    render_mode = None

    def __init__(self, config=None, num_envs=4096, seed=0, threads=0, overrides=None, copy=False, true_obs=False):
        self._env = _core.Env(_config_list(config), _override_list(overrides), int(num_envs), int(seed), int(threads))
        self._true_obs = self._final_true_obs = None
        if true_obs:
            self._env.enable_true_obs(True)  # before the views: enabling allocates the buffers
            self._true_obs = self._env.true_obs_view()
            self._final_true_obs = self._env.final_true_obs_view()
        self.num_envs = self._env.num_envs
        self.copy = bool(copy)
        self._seed = int(seed)
        self._resets = 0
        self._obs = self._env.obs_view()
        self._final_obs = self._env.final_obs_view()
        self._reward = self._env.reward_view()
        self._terminated = self._env.terminated_view()
        self._truncated = self._env.truncated_view()
        self._outcome = self._env.outcome_view()
        self._terms = {name: self._env.reward_term_view(k) for k, name in enumerate(REWARD_TERMS)}
        d = self._env.obs_dim
        self.single_observation_space = Box(-np.inf, np.inf, (d,), np.float32)
        self.single_action_space = Box(-1.0, 1.0, (2,), np.float32)
        self.observation_space = Box(-np.inf, np.inf, (self.num_envs, d), np.float32)
        self.action_space = Box(-1.0, 1.0, (self.num_envs, 2), np.float32)
        self.control_period = self._env.control_period  # h [s]
        self.max_steps = self._env.max_steps
        self.config_name = self._env.config_name
        self.config_toml = self._env.config_toml        # the fully resolved task config

    def _out(self, a):
        return a.copy() if self.copy else a

    def reset(self, seed=None, options=None):
        """Start every env afresh. seed=None: the constructor's seed at the first reset, then seed + k
        at the k-th. Returns (obs, info) with info = {}."""
        if seed is None:
            seed = self._seed + self._resets
        self._resets += 1
        self._env.reset(int(seed))
        return self._out(self._obs), {}

    def step(self, actions):
        """Step all envs. Returns (obs, reward, terminated, truncated, info)."""
        if not isinstance(actions, np.ndarray):
            actions = np.asarray(actions, dtype=np.float32)
        self._env.step(actions)
        info = {}
        if self._env.num_finished():  # the records' arrays only when an episode ended
            info = self._final_info(self._env.finished())
        return (self._out(self._obs), self._out(self._reward), self._out(self._terminated),
                self._out(self._truncated), info)

    def _final_info(self, fin):
        n = self.num_envs
        idx = fin["env"]
        mask = np.zeros(n, dtype=bool)
        mask[idx] = True
        final_obs = np.zeros_like(self._obs)
        final_obs[idx] = self._final_obs[idx]
        r = np.zeros(n, dtype=np.float64)
        r[idx] = fin["return"]
        length = np.zeros(n, dtype=np.int32)
        length[idx] = fin["length"]
        outcome = self._outcome.copy()  # 0 (running) where no episode ended
        success = outcome == 1
        episode = {"r": r, "l": length, "t": length * self.control_period, "_r": mask, "_l": mask, "_t": mask}
        final_info = {"episode": episode, "_episode": mask, "success": success, "_success": mask,
                      "outcome": outcome, "_outcome": mask}
        info = {"final_obs": final_obs, "_final_obs": mask, "final_info": final_info, "_final_info": mask,
                "episode": episode, "_episode": mask, "success": success, "_success": mask,
                "outcome": outcome, "_outcome": mask}
        if self._final_true_obs is not None:
            final_true = np.zeros_like(self._obs)
            final_true[idx] = self._final_true_obs[idx]
            info["final_true_obs"] = final_true
            info["_final_true_obs"] = mask
        return info

    # ---- beyond the Gymnasium API -------------------------------------------------------------
    def true_obs(self):
        """(num_envs, obs_dim) float32 view: the observation of the true state, in obs's layout with
        no sensor noise, no faults and no navigation filter (validity flags 1): an asymmetric
        critic's input. Needs DockingVecEnv(true_obs=True); the ended episodes' last ones are
        info["final_true_obs"] (mask info["_final_true_obs"])."""
        if self._true_obs is None:
            raise RuntimeError("the true-state observation is off: construct DockingVecEnv(..., true_obs=True)")
        return self._out(self._true_obs)

    def reward_terms(self):
        """Each reward term of the last step, {name: (num_envs,) float32 view}; reward is
        r_ed + r_ed_dot + r_epsi + r_u - r_n - r_adot - r_over + terminal."""
        return {k: self._out(v) for k, v in self._terms.items()}

    def outcomes(self):
        """(num_envs,) uint8 view: how each env's episode ended in the last step (index into OUTCOMES,
        0 = running)."""
        return self._out(self._outcome)

    def final_states(self):
        """True states of the episodes that ended in the last step, (k, 12) float64 rows
        (x, y, z, phi, theta, psi, u, v, w, p, q, r), with their env indices."""
        fin = self._env.finished()
        return fin["env"], self._env.final_states()

    def finished(self):
        """The episodes that ended in the last step: dict of arrays env, episode, return, length,
        success, outcome; their collisions with the dock's body (docs/docking-task.md §8, recorded
        with dock.collision = "report" or "fail", none with "off"): collisions (how many began),
        collision_step (control step of the first, -1 without), collision_speed (speed over ground
        [m/s]), collision_x, collision_y (true position [m]) of the first, NaN without one; and
        their sensor faults (§4a, 0 without [faults]): fault_events and fault_steps, (k, 4) int32
        (onsets or outliers, and the observations a fault was active in), columns in the order of
        FAULT_KINDS."""
        return self._env.finished()

    def counters(self):
        """Bad input since the last reset: nonfinite_actions, clipped_actions, diverged."""
        return self._env.counters()

    def mirror(self):
        """The task's mirror symmetry (the reflection about the dock's axis), for trainers that
        make their policies equivariant or augment their data with it (what ppo.mirror does):
        dict of numpy arrays obs_index, obs_sign, act_index, act_sign with
        mirrored_obs = obs[..., obs_index] * obs_sign (likewise actions), an involution. Raises
        ValueError naming the config key when the config is not symmetric about that axis."""
        m, why = self._env.mirror()
        if m is None:
            raise ValueError(why)
        return {"obs_index": np.asarray(m["obs_index"], dtype=np.int64),
                "obs_sign": np.asarray(m["obs_sign"], dtype=np.float32),
                "act_index": np.asarray(m["act_index"], dtype=np.int64),
                "act_sign": np.asarray(m["act_sign"], dtype=np.float32)}

    @property
    def unwrapped(self):
        return self

    def close(self):
        pass

    def __repr__(self):
        return f"DockingVecEnv(config={self.config_name!r}, num_envs={self.num_envs})"


class SB3VecEnv:
    """Stable-Baselines3's VecEnv interface over DockingVecEnv, without importing SB3: pass it where
    SB3 expects a VecEnv. As SB3 expects: reset() returns obs only; step_wait() returns (obs, rewards, dones,
    infos) with infos a list of dicts, an ended env's dict holding "terminal_observation",
    "TimeLimit.truncated", "episode" ({"r", "l", "t"}), "is_success" and "outcome". Arrays are copies.
    """

    def __init__(self, config=None, num_envs=4096, seed=0, threads=0, overrides=None, env=None):
        self.env = env if env is not None else DockingVecEnv(config, num_envs, seed, threads, overrides)
        self.num_envs = self.env.num_envs
        self.observation_space = self.env.single_observation_space
        self.action_space = self.env.single_action_space
        self.render_mode = None
        self._actions = None
        self._seed = None

    def reset(self):
        obs, _ = self.env.reset(seed=self._seed)
        self._seed = None
        return obs.copy()

    def step_async(self, actions):
        self._actions = np.asarray(actions)

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async()")
        obs, rew, term, trunc, info = self.env.step(self._actions)
        self._actions = None
        dones = term | trunc
        infos = [{} for _ in range(self.num_envs)]
        if info:
            ep = info["episode"]
            for i in np.flatnonzero(info["_final_obs"]):
                infos[i] = {"terminal_observation": info["final_obs"][i].copy(),
                            "TimeLimit.truncated": bool(trunc[i] and not term[i]),
                            "episode": {"r": float(ep["r"][i]), "l": int(ep["l"][i]), "t": float(ep["t"][i])},
                            "is_success": bool(info["success"][i]), "outcome": OUTCOMES[info["outcome"][i]]}
        return obs.copy(), rew.copy(), dones.copy(), infos

    def step(self, actions):
        self.step_async(actions)
        return self.step_wait()

    def seed(self, seed=None):
        self._seed = seed
        return [seed] * self.num_envs

    def close(self):
        self.env.close()

    def get_attr(self, attr_name, indices=None):
        return [getattr(self.env, attr_name)] * len(self._indices(indices))

    def set_attr(self, attr_name, value, indices=None):
        setattr(self.env, attr_name, value)

    def env_method(self, method_name, *args, indices=None, **kwargs):
        return [getattr(self.env, method_name)(*args, **kwargs) for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * len(self._indices(indices))

    def get_images(self):
        return [None] * self.num_envs

    def _indices(self, indices):
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, int):
            return [indices]
        return indices


def evaluate(policy, suite="random", config=None, overrides=None, seed=1, episodes=None, stochastic=False,
             threads=1, name=None):
    """Run an otter_eval suite and return its summary.json as a dict.

    policy: a checkpoint path (e.g. "models/case3_dvl.pt", its stored config is used unless
    config is given), "scripted" (the line-of-sight baseline; give its config), or a Python
    callable fn(obs) -> actions: obs an (n, obs_dim) float32 array of raw observations of the
    episodes still running, actions anything of shape (n, 2) in [-1, 1] (give its config; `name`
    labels it in the summary). suite: thesis-7.1, thesis-case2, thesis-7.2, current-grid,
    varying-current, randomized-model, faults or random. episodes: the random suite's size
    (default 1000). Same runner and numbers as `otter_eval --policy P --suite S --seed N`: the
    dict is all of summary.json (docs/evaluation.md), e.g. "outcomes", "collisions" (episodes
    with a collision with the dock's body, events, speed_at_contact, max_speed_at_contact; recorded
    in every evaluation) and "faults" (enabled, and per kind of FAULT_KINDS its events and
    episodes).
    """
    if callable(policy):
        if stochastic:
            raise ValueError("stochastic=True applies to checkpoints; a callable draws its own noise")
        label = name or getattr(policy, "__name__", type(policy).__name__)
        text = _core.evaluate_callable(policy, str(label), suite, _config_list(config), _override_list(overrides),
                                       int(seed), int(episodes or 0), int(threads))
    else:
        text = _core.evaluate(os.fspath(policy), suite, _config_list(config), _override_list(overrides), int(seed),
                              int(episodes or 0), bool(stochastic), int(threads))
    return json.loads(text)
