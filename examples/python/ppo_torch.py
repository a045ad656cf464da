#!/usr/bin/env python3
"""PPO on otter_dock's batched docking env with PyTorch, in one file (CleanRL style).

    PYTHONPATH=build/python /usr/bin/python3 examples/python/ppo_torch.py --config case3_dvl

Trains a Gaussian MLP policy with PPO on DockingVecEnv (4096 envs stepped in C++, Gymnasium 1.x
same-step autoreset), evaluates it on a held-out `random` suite every --eval-every iterations and
on the `random` suite (seed 1, 1000 episodes, as `otter_eval --suite random`) at the end, and saves
the actor with its observation normaliser. The learner follows otter_train's defaults
(docs/training.md): 64x64 tanh actor and critic, 64 steps x 4096 envs per iteration, 4 epochs of
16 minibatches, Adam 3e-4 annealed to 0, gamma 0.99, GAE lambda 0.95, clip 0.2, observations
normalised by running mean and variance, rewards scaled by the running std of the discounted
return, truncated episodes bootstrapped from V(final observation). The entropy bonus 0.005 is
the case-3 recipe's (scripts/reproduce.sh).

Needs Debian's python3-torch (`apt-get install python3-torch`) and the module built by
scripts/build.sh. One PyTorch thread and one env thread by default (the env step is ~1 % of an
iteration; on a shared 2-core machine, PyTorch's OpenMP threads spin against the other jobs).
"""
import argparse
import json
import os
import time

import numpy as np
import torch
import torch.nn as nn

import otter_dock


def parse_args():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--config", default="case3_dvl", help="task config: a name in configs/ or a TOML path")
    p.add_argument("--set", action="append", default=[], metavar="TABLE.KEY=VALUE", help="task config override, as otter_train --set (e.g. sim.propeller=\"lag\")")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--num-envs", type=int, default=4096)
    p.add_argument("--num-steps", type=int, default=64, help="rollout length per env and iteration")
    p.add_argument("--total-steps", type=float, default=60e6, help="env steps; the lr anneals over them")
    p.add_argument("--minutes", type=float, default=0.0, help="also stop after this much wall time (0: no limit)")
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--gamma", type=float, default=0.99)
    p.add_argument("--gae-lambda", type=float, default=0.95)
    p.add_argument("--epochs", type=int, default=4)
    p.add_argument("--minibatches", type=int, default=16)
    p.add_argument("--clip", type=float, default=0.2)
    p.add_argument("--ent-coef", type=float, default=0.005)
    p.add_argument("--vf-coef", type=float, default=0.5)
    p.add_argument("--max-grad-norm", type=float, default=0.5)
    p.add_argument("--log-std-init", type=float, default=-0.5)
    p.add_argument("--torch-threads", type=int, default=1,
                   help="PyTorch threads (1: on a shared 2-core machine more threads spin against each other)")
    p.add_argument("--env-threads", type=int, default=1)
    p.add_argument("--eval-every", type=int, default=20, help="iterations between held-out evaluations (0: none)")
    p.add_argument("--eval-episodes", type=int, default=1000)
    p.add_argument("--out", default="runs/ppo_torch", help="directory for metrics.csv, evals.csv and policy.pt")
    a = p.parse_args()
    if a.num_envs < 1 or a.num_steps < 1 or a.epochs < 1 or a.minibatches < 1:
        p.error("--num-envs, --num-steps, --epochs and --minibatches must be >= 1")
    if a.total_steps < a.num_envs * a.num_steps:
        p.error(f"--total-steps {a.total_steps:g} is less than one iteration (--num-envs x --num-steps = "
                f"{a.num_envs * a.num_steps})")
    if (a.num_envs * a.num_steps) % a.minibatches:
        p.error(f"--minibatches {a.minibatches} does not divide the rollout of {a.num_envs * a.num_steps} samples")
    return a


class RunningMeanStd:
    """Running mean and variance over batches (Chan et al.'s parallel update), float64."""

    def __init__(self, shape=()):
        self.mean = torch.zeros(shape, dtype=torch.float64)
        self.var = torch.ones(shape, dtype=torch.float64)
        self.count = 1e-4

    def update(self, x):
        x = x.double()
        b_mean, b_var, b = x.mean(0), x.var(0, unbiased=False), x.shape[0]
        delta, total = b_mean - self.mean, self.count + b
        self.mean = self.mean + delta * b / total
        m2 = self.var * self.count + b_var * b + delta.square() * self.count * b / total
        self.var, self.count = m2 / total, total


class ObsNormalizer:
    def __init__(self, dim, clip=10.0):
        self.rms, self.clip = RunningMeanStd((dim,)), clip

    def __call__(self, obs, update=False):
        if update:
            self.rms.update(obs)
        z = (obs - self.rms.mean.float()) / torch.sqrt(self.rms.var.float() + 1e-8)
        return z.clamp(-self.clip, self.clip)


class RewardScaler:
    """Divide rewards by the running std of the discounted return (reset at episode ends), clip."""

    def __init__(self, n, gamma, clip=10.0):
        self.rms, self.gamma, self.clip = RunningMeanStd(), gamma, clip
        self.ret = torch.zeros(n, dtype=torch.float64)

    def __call__(self, reward, done):
        self.ret = self.ret * self.gamma + reward.double()
        self.rms.update(self.ret)
        out = (reward / torch.sqrt(self.rms.var.float() + 1e-8)).clamp(-self.clip, self.clip)
        self.ret[done] = 0.0
        return out


def mlp(n_in, n_out, out_gain, hidden=(64, 64)):
    layers, prev = [], n_in
    for h in hidden:
        layers += [nn.Linear(prev, h), nn.Tanh()]
        prev = h
    layers.append(nn.Linear(prev, n_out))
    for layer in layers:
        if isinstance(layer, nn.Linear):
            nn.init.orthogonal_(layer.weight, out_gain if layer is layers[-1] else np.sqrt(2))
            nn.init.zeros_(layer.bias)
    return nn.Sequential(*layers)


class Agent(nn.Module):
    def __init__(self, obs_dim, act_dim, log_std_init):
        super().__init__()
        self.actor = mlp(obs_dim, act_dim, 0.01)
        self.critic = mlp(obs_dim, 1, 1.0)
        self.log_std = nn.Parameter(torch.full((act_dim,), log_std_init))

    def value(self, x):
        return self.critic(x).squeeze(-1)

    def dist(self, x):
        return torch.distributions.Normal(self.actor(x), self.log_std.exp())


def main():
    args = parse_args()
    torch.manual_seed(args.seed)
    torch.set_num_threads(args.torch_threads)
    os.makedirs(args.out, exist_ok=True)
    overrides = list(args.set)  # "table.key=value" in TOML syntax, as otter_train --set
    try:
        env = otter_dock.DockingVecEnv(config=args.config, num_envs=args.num_envs, seed=args.seed,
                                       threads=args.env_threads, overrides=overrides)
    except (otter_dock.ConfigError, OSError) as e:
        raise SystemExit(f"ppo_torch: {e}")
    n, T = env.num_envs, args.num_steps
    obs_dim, act_dim = env.single_observation_space.shape[0], env.single_action_space.shape[0]
    agent = Agent(obs_dim, act_dim, args.log_std_init)
    opt = torch.optim.Adam(agent.parameters(), lr=args.lr, eps=1e-5)
    norm, scaler = ObsNormalizer(obs_dim), RewardScaler(n, args.gamma)

    # Rollout storage; the env's observations are copied in through numpy views of these tensors.
    obs_b = torch.zeros(T, n, obs_dim)
    act_b, logp_b = torch.zeros(T, n, act_dim), torch.zeros(T, n)
    rew_b, done_b, val_b = torch.zeros(T, n), torch.zeros(T, n), torch.zeros(T, n)
    raw = torch.zeros(n, obs_dim)
    raw_np = raw.numpy()

    def greedy(o):  # the deterministic policy for evaluation: clip(mean(normalise(obs)), -1, 1)
        with torch.no_grad():
            return agent.actor(norm(torch.from_numpy(o))).clamp(-1, 1).numpy()

    def evaluate(seed):
        s = otter_dock.evaluate(greedy, "random", config=args.config, overrides=overrides, seed=seed,
                                episodes=args.eval_episodes, name="ppo_torch")
        return s["success_rate"], s["outcomes"]

    metrics = open(os.path.join(args.out, "metrics.csv"), "w")
    metrics.write("iteration,env_steps,wall_s,steps_per_s,episodes,success_rate,mean_return,mean_length\n")
    evals = open(os.path.join(args.out, "evals.csv"), "w")
    evals.write("iteration,env_steps,wall_s,suite_seed,success_rate\n")
    iterations = int(args.total_steps // (n * T))
    obs, _ = env.reset(seed=args.seed)
    np.copyto(raw_np, obs)
    next_obs = norm(raw, update=True)
    next_done = torch.zeros(n)
    t0, train_s, steps = time.time(), 0.0, 0
    print(f"ppo_torch: {env.config_name}, {n} envs x {T} steps, {iterations} iterations "
          f"({iterations * n * T / 1e6:.0f} M env steps), torch threads {args.torch_threads}", flush=True)
    for it in range(1, iterations + 1):
        ti = time.time()
        # Anneal the lr to 0 over the budget: the steps, or the minutes when they end first.
        done_frac = max((it - 1) / iterations, train_s / (60 * args.minutes) if args.minutes > 0 else 0.0)
        for g in opt.param_groups:
            g["lr"] = args.lr * max(0.0, 1.0 - done_frac)
        ended, succ, rets, lens = 0, 0, [], []
        with torch.no_grad():
            for t in range(T):
                obs_b[t], done_b[t] = next_obs, next_done
                d = agent.dist(next_obs)
                a = d.sample()
                act_b[t], logp_b[t], val_b[t] = a, d.log_prob(a).sum(-1), agent.value(next_obs)
                obs, reward, term, trunc, info = env.step(a.numpy())
                done = torch.from_numpy(term | trunc)
                r = scaler(torch.from_numpy(reward.copy()), done)
                if "final_obs" in info:
                    tr = np.flatnonzero(trunc)
                    if len(tr):  # truncated: bootstrap from the value of the final observation
                        fo = norm(torch.from_numpy(info["final_obs"][tr]))
                        r[tr] += args.gamma * agent.value(fo)
                    m = info["_episode"]
                    ended += int(m.sum())
                    succ += int(info["success"][m].sum())
                    rets.append(info["episode"]["r"][m])
                    lens.append(info["episode"]["l"][m])
                rew_b[t] = r
                np.copyto(raw_np, obs)
                next_obs, next_done = norm(raw, update=True), done.float()
            # GAE(lambda); an ended episode's successor state is the next episode's first.
            adv = torch.zeros(T, n)
            last, next_v = torch.zeros(n), agent.value(next_obs)
            for t in reversed(range(T)):
                nonterm = 1.0 - (next_done if t == T - 1 else done_b[t + 1])
                nv = next_v if t == T - 1 else val_b[t + 1]
                delta = rew_b[t] + args.gamma * nv * nonterm - val_b[t]
                last = delta + args.gamma * args.gae_lambda * nonterm * last
                adv[t] = last
            ret_b = adv + val_b

        B = n * T
        b_obs, b_act, b_logp = obs_b.reshape(B, obs_dim), act_b.reshape(B, act_dim), logp_b.reshape(B)
        b_adv, b_ret = adv.reshape(B), ret_b.reshape(B)
        mb = B // args.minibatches
        for _ in range(args.epochs):
            perm = torch.randperm(B)
            for k in range(args.minibatches):
                idx = perm[k * mb:(k + 1) * mb]
                d = agent.dist(b_obs[idx])
                ratio = (d.log_prob(b_act[idx]).sum(-1) - b_logp[idx]).exp()
                a_ = b_adv[idx]
                a_ = (a_ - a_.mean()) / (a_.std() + 1e-8)
                pg = torch.max(-a_ * ratio, -a_ * ratio.clamp(1 - args.clip, 1 + args.clip)).mean()
                v_loss = 0.5 * (agent.value(b_obs[idx]) - b_ret[idx]).square().mean()
                entropy = d.entropy().sum(-1).mean()
                loss = pg + args.vf_coef * v_loss - args.ent_coef * entropy
                opt.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm)
                opt.step()

        steps += B
        train_s += time.time() - ti
        sps = steps / train_s
        rate = succ / ended if ended else 0.0
        mean_ret = float(np.concatenate(rets).mean()) if rets else 0.0
        mean_len = float(np.concatenate(lens).mean()) if lens else 0.0
        metrics.write(f"{it},{steps},{train_s:.2f},{sps:.0f},{ended},{rate:.4f},{mean_ret:.2f},{mean_len:.1f}\n")
        metrics.flush()
        print(f"it {it:4d} | {steps / 1e6:7.2f}M steps | {sps / 1e3:6.1f}k sps | success {100 * rate:5.1f}% "
              f"({ended} ep) | ret {mean_ret:8.1f} | len {mean_len:5.0f} | {train_s / 60:5.1f} min", flush=True)
        last_it = it == iterations or (args.minutes > 0 and train_s >= 60 * args.minutes)
        if args.eval_every and (it % args.eval_every == 0 or last_it):
            rate, _ = evaluate(seed=2)  # held out: no suite draws seed 2
            evals.write(f"{it},{steps},{train_s:.2f},2,{rate:.4f}\n")
            evals.flush()
            print(f"   held-out random (seed 2): {100 * rate:.1f}% docked", flush=True)
        if last_it:
            break

    torch.save({"actor": agent.actor.state_dict(), "obs_mean": norm.rms.mean, "obs_var": norm.rms.var,
                "obs_clip": norm.clip, "config_toml": env.config_toml}, os.path.join(args.out, "policy.pt"))
    rate, outcomes = evaluate(seed=1)  # the `random` suite as otter_eval runs it
    summary = {"config": env.config_name, "env_steps": steps, "train_minutes": train_s / 60,
               "steps_per_second": steps / train_s, "random_success_rate": rate, "random_outcomes": outcomes,
               "wall_minutes": (time.time() - t0) / 60}
    with open(os.path.join(args.out, "summary.json"), "w") as f:
        json.dump(summary, f, indent=2)
    print(f"ppo_torch: {steps / 1e6:.1f} M env steps in {train_s / 60:.1f} min ({steps / train_s / 1e3:.0f}k sps); "
          f"random suite {100 * rate:.1f}% docked {outcomes}", flush=True)


if __name__ == "__main__":
    main()
