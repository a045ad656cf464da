// otter_dock._core: the batched DockingEnv and the evaluator for Python (pybind11). The Python
// package otter_dock (python/otter_dock/__init__.py) builds the Gymnasium-style API on top.
//
// Zero copy: obs, final_obs, reward, terminated, truncated, outcome and the reward terms are numpy
// views of the env's own buffers (fixed addresses for the env's lifetime; each view keeps the env
// alive through its base object). They are overwritten by the next step() or reset().
// step() takes an (num_envs, 2) float32 or float64 array (float32 C-contiguous: no copy), checks
// it, and runs without the GIL.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cstdint>
#include <cstring>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "otter/config.hpp"
#include "otter/docking_env.hpp"
#include "otter/eval.hpp"
#include "otter/rng.hpp"
#include "otter_rl/eval_policy.hpp"
#include "otter_rl/threads.hpp"

namespace py = pybind11;
using otter::DockingEnv;

namespace {

// The config of a Python env: task files merged in order, then "table.key=value" overrides. An
// empty list of files means the built-in defaults (case 3 with measured current).
otter::TaskConfig make_task(const std::vector<std::string>& files, const std::vector<std::string>& sets) {
  return otter::rl::resolve_config(otter::RunConfig{}, files, sets).task;
}

// A numpy view of `count` x `cols` elements at `ptr`, owned by `owner` (the env).
template <class T>
py::array view(const T* ptr, py::ssize_t rows, py::ssize_t cols, py::handle owner, bool as_bool = false) {
  std::vector<py::ssize_t> shape{rows}, strides{static_cast<py::ssize_t>(sizeof(T)) * cols};
  if (cols > 0) {
    shape.push_back(cols);
    strides.push_back(sizeof(T));
  } else {
    strides[0] = sizeof(T);
  }
  py::dtype dt = as_bool ? py::dtype("bool") : py::dtype::of<T>();
  py::array a(dt, shape, strides, ptr, owner);
  // The env owns these buffers; a caller writing into them would corrupt the next step.
  py::detail::array_proxy(a.ptr())->flags &= ~py::detail::npy_api::NPY_ARRAY_WRITEABLE_;
  return a;
}

void step(DockingEnv& env, const py::array& actions) {
  const py::ssize_t n = env.num_envs(), A = env.act_dim();
  if (actions.ndim() != 2 || actions.shape(0) != n || actions.shape(1) != A)
    throw py::value_error("actions must have shape (" + std::to_string(n) + ", " + std::to_string(A) +
                          ") (num_envs, 2), got " + std::string(py::str(actions.attr("shape"))));
  const bool f32 = actions.dtype().is(py::dtype::of<float>());
  if (!f32 && !actions.dtype().is(py::dtype::of<double>()))
    throw py::value_error("actions must be float32 or float64, got " + std::string(py::str(actions.dtype())));
  using F32 = py::array_t<float, py::array::c_style | py::array::forcecast>;
  F32 a;
  if (f32 && (actions.flags() & py::array::c_style)) a = py::reinterpret_borrow<F32>(actions);
  else a = F32::ensure(actions);  // the one copy (dtype or layout)
  if (!a) throw py::value_error("actions could not be converted to a C-contiguous float32 array");
  const float* p = a.data();
  py::gil_scoped_release release;
  env.step(p, static_cast<std::size_t>(n * A));
}

// The episodes that ended in the last step, as arrays (env order), with their records of
// collisions with the dock's body (DockingEnv::final_collisions(); dock.collision = "off" records
// none): collisions (how many began), collision_step (control step of the first, -1 without),
// collision_speed [m/s] (speed over ground), collision_x, collision_y [m] (true position) of the
// first, NaN without one; and of sensor faults (final_fault_record(), all 0 without [faults]):
// fault_events, fault_steps, (k, 4) int32, columns in the order of FAULT_KINDS.
py::dict finished(const DockingEnv& env) {
  const auto& fin = env.finished();
  const py::ssize_t k = static_cast<py::ssize_t>(fin.size());
  constexpr double nan = std::numeric_limits<double>::quiet_NaN();
  py::array_t<std::int32_t> idx(k), len(k), ncoll(k), cstep(k);
  py::array_t<std::int64_t> ep(k);
  py::array_t<double> ret(k), cspeed(k), cx(k), cy(k);
  py::array_t<bool> ok(k);
  py::array_t<std::uint8_t> out(k);
  py::array_t<std::int32_t> fev({k, static_cast<py::ssize_t>(otter::kNumFaultKinds)}),
      fst({k, static_cast<py::ssize_t>(otter::kNumFaultKinds)});
  auto fe = fev.mutable_unchecked<2>();
  auto fs = fst.mutable_unchecked<2>();
  for (py::ssize_t i = 0; i < k; ++i) {
    const auto& e = fin[static_cast<std::size_t>(i)];
    idx.mutable_at(i) = e.env;
    len.mutable_at(i) = e.length;
    ep.mutable_at(i) = e.episode;
    ret.mutable_at(i) = e.ret;
    ok.mutable_at(i) = e.success;
    out.mutable_at(i) = e.outcome;
    const otter::CollisionRecord& c = env.final_collisions(e.env);
    ncoll.mutable_at(i) = c.count;
    cstep.mutable_at(i) = c.count > 0 ? c.step : -1;
    cspeed.mutable_at(i) = c.count > 0 ? c.speed : nan;
    cx.mutable_at(i) = c.count > 0 ? c.x : nan;
    cy.mutable_at(i) = c.count > 0 ? c.y : nan;
    const otter::FaultRecord& f = env.final_fault_record(e.env);
    for (int j = 0; j < otter::kNumFaultKinds; ++j) {
      fe(i, j) = f.events[j];
      fs(i, j) = f.steps[j];
    }
  }
  py::dict d;
  d["env"] = idx;
  d["episode"] = ep;
  d["return"] = ret;
  d["length"] = len;
  d["success"] = ok;
  d["outcome"] = out;
  d["collisions"] = ncoll;
  d["collision_step"] = cstep;
  d["collision_speed"] = cspeed;
  d["collision_x"] = cx;
  d["collision_y"] = cy;
  d["fault_events"] = fev;
  d["fault_steps"] = fst;
  return d;
}

py::dict counters(const DockingEnv& env) {
  const auto& c = env.counters();
  py::dict d;
  d["nonfinite_actions"] = c.nonfinite_actions;
  d["clipped_actions"] = c.clipped_actions;
  d["diverged"] = c.diverged;
  return d;
}

// The final true states of the envs whose episode ended in the last step: (k, 12) float64 rows
// (x, y, z, phi, theta, psi, u, v, w, p, q, r), in the order of finished().
py::array final_states(const DockingEnv& env) {
  const auto& fin = env.finished();
  py::array_t<double> a({static_cast<py::ssize_t>(fin.size()), static_cast<py::ssize_t>(12)});
  auto m = a.mutable_unchecked<2>();
  for (std::size_t i = 0; i < fin.size(); ++i) {
    const auto& s = env.final_state(fin[i].env);
    for (int j = 0; j < 6; ++j) {
      m(static_cast<py::ssize_t>(i), j) = s.eta[j];
      m(static_cast<py::ssize_t>(i), 6 + j) = s.nu[j];
    }
  }
  return a;
}

// A Python callable as an evaluation policy: fn(obs) -> actions, called with an (n, obs_dim)
// float32 array of raw observations (a fresh array each call, n = the episodes still running) and
// returning anything numpy turns into (n, 2) floats in [-1, 1] (the env clips and counts the rest,
// as for any policy). Deterministic as far as fn is. The runner calls it from the calling thread,
// one batch per control step; it takes the GIL for the call only.
class CallablePolicy final : public otter::eval::Policy {
 public:
  CallablePolicy(py::object fn, std::string name, int obs_dim) : fn_(std::move(fn)), name_(std::move(name)), d_(obs_dim) {}
  std::string name() const override { return name_; }
  int obs_dim() const override { return d_; }
  void act(const float* obs, int n, float* actions, const std::uint64_t* /*keys*/) override {
    py::gil_scoped_acquire gil;
    py::array_t<float> o({static_cast<py::ssize_t>(n), static_cast<py::ssize_t>(d_)});
    std::memcpy(o.mutable_data(), obs, sizeof(float) * static_cast<std::size_t>(n) * d_);
    py::object r = fn_(o);
    using F32 = py::array_t<float, py::array::c_style | py::array::forcecast>;
    F32 a = F32::ensure(r);
    if (!a) {
      PyErr_Clear();
      throw py::value_error("policy '" + name_ + "' returned " + std::string(py::str(py::type::of(r))) +
                            ", expected an array of shape (" + std::to_string(n) + ", 2)");
    }
    if (a.ndim() != 2 || a.shape(0) != n || a.shape(1) != 2)
      throw py::value_error("policy '" + name_ + "' returned shape " + std::string(py::str(a.attr("shape"))) +
                            ", expected (" + std::to_string(n) + ", 2) (one row per observation)");
    std::memcpy(actions, a.data(), sizeof(float) * 2 * static_cast<std::size_t>(n));
  }

 private:
  py::object fn_;
  std::string name_;
  int d_;
};

// Run `suite_name` with setup's policy and config; summary.json's text.
std::string run_evaluation(otter::rl::EvalSetup& setup, const std::string& suite_name, std::uint64_t seed,
                           int episodes, int threads) {
  const otter::TaskConfig& task = setup.cfg.task;
  otter::eval::SuiteOptions so;
  so.seed = seed;
  if (episodes > 0) so.episodes = episodes;
  const otter::eval::Suite suite = otter::eval::make_suite(suite_name, so, task);
  otter::eval::check_suite(suite, task);
  setup.info.config_toml = otter::to_toml(otter::eval::suite_task_config(suite, task));
  setup.info.faults = otter::eval::suite_task_config(suite, task).faults.enabled;  // as otter_eval
  otter::eval::RunOptions ro;
  ro.seed = seed;
  ro.threads = threads;
  ro.keep_trajectories = false;
  otter::eval::RunResult r;
  {
    py::gil_scoped_release release;
    r = otter::eval::run_suite(task, suite, *setup.policy, ro);
  }
  setup.info.suite = suite.name;
  setup.info.seed = seed;
  setup.info.threads = threads;
  setup.info.command_line = "otter_dock.evaluate";
  return otter::eval::summary_json(setup.info, otter::eval::summarize(suite, r.episodes), r);
}

// A suite run of otter_eval (same policy and config resolution, same runner, same summary.json),
// returned as its JSON text.
std::string evaluate(const std::string& policy, const std::string& suite_name, const std::vector<std::string>& configs,
                     const std::vector<std::string>& sets, std::uint64_t seed, int episodes, bool stochastic,
                     int threads) {
  otter::rl::configure_threads(1);  // LibTorch one thread per op, as in otter_eval
  otter::rl::EvalSetup setup = otter::rl::prepare_evaluation(policy, configs, sets, stochastic);
  return run_evaluation(setup, suite_name, seed, episodes, threads);
}

// The same with a Python callable as the policy (config: the files and overrides, else the
// built-in defaults).
std::string evaluate_callable(py::object fn, const std::string& name, const std::string& suite_name,
                              const std::vector<std::string>& configs, const std::vector<std::string>& sets,
                              std::uint64_t seed, int episodes, int threads) {
  otter::rl::EvalSetup setup;
  setup.cfg = otter::rl::resolve_config(otter::RunConfig{}, configs, sets);
  const int d = otter::task::TaskConstants::from(setup.cfg.task).obs_dim();
  setup.policy = std::make_unique<CallablePolicy>(std::move(fn), name, d);
  setup.info.policy = name;
  setup.info.policy_kind = "python";
  setup.info.deterministic = true;
  setup.info.config_toml = otter::to_toml(setup.cfg.task);
  setup.info.config_name = setup.cfg.task.name;
  return run_evaluation(setup, suite_name, seed, episodes, threads);
}

}  // namespace

PYBIND11_MODULE(_core, m) {
  m.doc() = "otter-dock's batched docking env and evaluator (use the otter_dock package)";
  py::register_exception<otter::ConfigError>(m, "ConfigError", PyExc_ValueError);
  py::register_exception<otter::rl::CheckpointError>(m, "CheckpointError", PyExc_ValueError);
  py::register_exception<otter::eval::EvalError>(m, "EvalError", PyExc_ValueError);

  py::class_<DockingEnv>(m, "Env")
      .def(py::init([](const std::vector<std::string>& files, const std::vector<std::string>& sets, int num_envs,
                       std::uint64_t seed, int threads) {
             if (num_envs < 1) throw py::value_error("num_envs must be >= 1, got " + std::to_string(num_envs));
             return std::make_unique<DockingEnv>(make_task(files, sets), num_envs, seed, threads);
           }),
           py::arg("configs"), py::arg("overrides"), py::arg("num_envs"), py::arg("seed"), py::arg("threads"))
      .def_property_readonly("num_envs", &DockingEnv::num_envs)
      .def_property_readonly("obs_dim", &DockingEnv::obs_dim)
      .def_property_readonly("act_dim", &DockingEnv::act_dim)
      .def_property_readonly("threads", &DockingEnv::threads)
      .def_property_readonly("control_period", [](const DockingEnv& e) { return e.config().sim.h; })
      .def_property_readonly("max_steps", [](const DockingEnv& e) { return e.config().sim.max_steps; })
      .def_property_readonly("config_name", [](const DockingEnv& e) { return e.config().name; })
      .def_property_readonly("config_toml", [](const DockingEnv& e) { return otter::to_toml(e.config()); })
      .def("reset", [](DockingEnv& e, std::uint64_t seed) {
             py::gil_scoped_release release;
             e.reset(seed);
           }, py::arg("seed"))
      .def("step", &step, py::arg("actions"))
      // Views (fixed addresses): build them once and keep them.
      .def("obs_view", [](py::object self) {
        const auto& e = self.cast<const DockingEnv&>();
        return view(e.obs(), e.num_envs(), e.obs_dim(), self);
      })
      .def("final_obs_view", [](py::object self) {
        const auto& e = self.cast<const DockingEnv&>();
        return view(e.final_obs(), e.num_envs(), e.obs_dim(), self);
      })
      // The observation of the true state (an asymmetric critic's input): enable first, then view
      // (enabling allocates the buffers).
      .def("enable_true_obs", [](DockingEnv& e, bool on) { e.enable_true_obs(on); }, py::arg("on"))
      .def("true_obs_view", [](py::object self) {
        const auto& e = self.cast<const DockingEnv&>();
        if (e.true_obs() == nullptr) throw py::value_error("the true-state observation is off (enable_true_obs)");
        return view(e.true_obs(), e.num_envs(), e.obs_dim(), self);
      })
      .def("final_true_obs_view", [](py::object self) {
        const auto& e = self.cast<const DockingEnv&>();
        if (e.final_true_obs() == nullptr) throw py::value_error("the true-state observation is off (enable_true_obs)");
        return view(e.final_true_obs(), e.num_envs(), e.obs_dim(), self);
      })
      .def("reward_view", [](py::object self) {
        const auto& e = self.cast<const DockingEnv&>();
        return view(e.reward(), e.num_envs(), 0, self);
      })
      .def("terminated_view", [](py::object self) {
        const auto& e = self.cast<const DockingEnv&>();
        return view(e.terminated(), e.num_envs(), 0, self, true);
      })
      .def("truncated_view", [](py::object self) {
        const auto& e = self.cast<const DockingEnv&>();
        return view(e.truncated(), e.num_envs(), 0, self, true);
      })
      .def("outcome_view", [](py::object self) {
        const auto& e = self.cast<const DockingEnv&>();
        return view(e.outcome(), e.num_envs(), 0, self);
      })
      .def("reward_term_view", [](py::object self, int term) {
        const auto& e = self.cast<const DockingEnv&>();
        if (term < 0 || term >= otter::kNumRewardTerms) throw py::index_error("reward term out of range");
        return view(e.reward_term(term), e.num_envs(), 0, self);
      })
      .def("finished", &finished)
      .def("num_finished", [](const DockingEnv& e) { return e.finished().size(); })
      .def("final_states", &final_states)
      .def("counters", &counters)
      .def("mirror", [](const DockingEnv& e) -> py::object {
        std::string why;
        const auto m = e.mirror(&why);
        if (!m) return py::make_tuple(py::none(), why);
        py::dict d;
        d["obs_index"] = m->obs_index;
        d["obs_sign"] = m->obs_sign;
        d["act_index"] = m->act_index;
        d["act_sign"] = m->act_sign;
        return py::make_tuple(d, "");
      });

  std::vector<std::string> terms, outcomes;
  for (int k = 0; k < otter::kNumRewardTerms; ++k) terms.emplace_back(otter::reward_term_name(k));
  for (int k = 0; k <= static_cast<int>(otter::kLastOutcome); ++k)
    outcomes.emplace_back(otter::to_string(static_cast<otter::Outcome>(k)));
  std::vector<std::string> fault_kinds;
  for (int k = 0; k < otter::kNumFaultKinds; ++k) fault_kinds.emplace_back(otter::fault_kind_name(k));
  m.attr("REWARD_TERMS") = terms;
  m.attr("FAULT_KINDS") = fault_kinds;
  m.attr("OUTCOMES") = outcomes;
  m.def("random_actions", [](std::uint64_t seed, int num_envs, std::uint64_t step) {
        py::array_t<float> a({static_cast<py::ssize_t>(num_envs), static_cast<py::ssize_t>(2)});
        auto m2 = a.mutable_unchecked<2>();
        for (int i = 0; i < num_envs; ++i)
          for (int j = 0; j < 2; ++j) m2(i, j) = otter::rng::random_action(seed, static_cast<std::uint64_t>(i), step, j);
        return a;
      }, py::arg("seed"), py::arg("num_envs"), py::arg("step"),
      "(num_envs, 2) float32: the actions of otter_rollout's random policy at control step `step`");
  m.def("evaluate", &evaluate, py::arg("policy"), py::arg("suite"), py::arg("configs"), py::arg("overrides"),
        py::arg("seed"), py::arg("episodes"), py::arg("stochastic"), py::arg("threads"));
  m.def("evaluate_callable", &evaluate_callable, py::arg("fn"), py::arg("name"), py::arg("suite"), py::arg("configs"),
        py::arg("overrides"), py::arg("seed"), py::arg("episodes"), py::arg("threads"));
}
