// Evaluation of docking policies (docs/docking-task.md §10), one header per part (otter/eval/): the suites, a scenario-file
// parser, a batched runner over DockingEnv that records per-step trajectories, per-episode
// metrics, a summary with a Wilson interval, and the writers of summary.json, episodes.csv and
// trajectories/ep_XXXX.csv. No LibTorch here: a policy is anything implementing `Policy`
// (train/include/otter_rl/eval_policy.hpp adapts checkpoints; ScriptedPolicy is a baseline).
//
// Conventions (documented choices):
// * Angles in files and reports are degrees; EpisodeInit and the runner use radians.
// * A trajectory of an episode of T control steps has T + 1 rows: row 0 is the initial state,
//   row k the true state after step k together with the action of step k (the policy's raw
//   output) and the propeller commands it was mapped to (after the env's sanitising: non-finite
//   -> 0, clipped to [-1, 1]). Row 0 holds the initial propeller state and no action (0).
// * Thrust smoothness: mean over k = 2..T and both propellers of |n_cmd,k - n_cmd,k-1| / h
//   [rad/s^2] (the first command is not differenced against the initial state). NaN if T < 2.
// * Saturated step: a step k in 1..T where either propeller command is at n_max or n_min.
// * Finals are the true state at the end of the episode (row T); abs(e_psi) in degrees.
// * Noise: the episodes that share a seed run in one DockingEnv seeded with it, one env per
//   episode in input order, so an episode's sensor noise depends on (seed, its position among the
//   episodes with that seed). Without a `seed` column every episode uses the run's seed.
#pragma once

#include "otter/eval/metrics.hpp"  // trajectories, per-episode metrics, summary
#include "otter/eval/policy.hpp"   // Policy, ScriptedPolicy
#include "otter/eval/report.hpp"   // summary.json, episodes.csv, trajectories, plots
#include "otter/eval/runner.hpp"   // run_suite
#include "otter/eval/suite.hpp"    // suites and scenario files
