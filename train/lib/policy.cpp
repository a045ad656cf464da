#include "otter_rl/policy.hpp"

#include "otter_rl/fused_mlp.hpp"

#include <ATen/CPUGeneratorImpl.h>
#include <ATen/Parallel.h>
#include <Eigen/Core>

#include <cmath>
#include <stdexcept>

namespace otter::rl {
namespace {

constexpr double kHalfLog2Pi = 0.91893853320467274178;  // 0.5 log(2 pi)

// tanh with Eigen's vectorised rational approximation (error < 3e-7 against float64 tanh):
// ATen 1.13's CPU tanh kernel is ~15x slower here, and tanh dominated the update's elementwise
// work. Backward: dy/dx = 1 - y^2.
torch::Tensor fast_tanh_forward(const torch::Tensor& x) {
  auto xc = x.contiguous();
  auto y = torch::empty_like(xc);
  const float* in = xc.data_ptr<float>();
  float* out = y.data_ptr<float>();
  at::parallel_for(0, xc.numel(), 1 << 15, [&](std::int64_t b, std::int64_t e) {
    Eigen::Map<Eigen::ArrayXf>(out + b, e - b) = Eigen::Map<const Eigen::ArrayXf>(in + b, e - b).tanh();
  });
  return y;
}

// grad * (1 - y^2) in one pass (ATen 1.13's tanh_backward is 8x slower than a multiply here).
torch::Tensor fast_tanh_backward(const torch::Tensor& grad, const torch::Tensor& y) {
  auto g = grad.contiguous();
  auto out = torch::empty_like(y);
  const float* pg = g.data_ptr<float>();
  const float* py = y.data_ptr<float>();
  float* po = out.data_ptr<float>();
  at::parallel_for(0, y.numel(), 1 << 15, [&](std::int64_t b, std::int64_t e) {
    auto Y = Eigen::Map<const Eigen::ArrayXf>(py + b, e - b);
    Eigen::Map<Eigen::ArrayXf>(po + b, e - b) = Eigen::Map<const Eigen::ArrayXf>(pg + b, e - b) * (1.0f - Y * Y);
  });
  return out;
}

struct FastTanhFn : torch::autograd::Function<FastTanhFn> {
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& x) {
    auto y = fast_tanh_forward(x);
    ctx->save_for_backward({y});
    return y;
  }
  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grad) {
    return {fast_tanh_backward(grad[0], ctx->get_saved_variables()[0])};
  }
};

struct FastTanhImpl : torch::nn::Module {
  torch::Tensor forward(const torch::Tensor& x) {
    if (x.scalar_type() != torch::kFloat32) return torch::tanh(x);
    if (!torch::GradMode::is_enabled()) return fast_tanh_forward(x);
    return FastTanhFn::apply(x);
  }
};
TORCH_MODULE(FastTanh);

// The fused kernels' view of an MLP's parameters [W0, b0, W1, b1, ...] (contiguous float32).
std::vector<fused::Layer> layer_views(const std::vector<torch::Tensor>& p) {
  std::vector<fused::Layer> v;
  for (std::size_t i = 0; i + 1 < p.size(); i += 2)
    v.push_back({p[i].data_ptr<float>(), p[i + 1].data_ptr<float>(), static_cast<int>(p[i].size(1)),
                 static_cast<int>(p[i].size(0))});
  return v;
}

fused::Activation parse_act(const std::string& a) {
  return a == "relu" ? fused::Activation::relu : fused::Activation::tanh;
}

std::vector<torch::Tensor> contiguous_params(torch::nn::Sequential& net) {
  std::vector<torch::Tensor> p;
  for (auto& t : net->parameters()) p.push_back(t.contiguous());
  return p;
}

// The MLP as one autograd node: forward saves the input and the hidden activations; backward
// returns every weight's and bias's gradient (none for x, which must not require grad).
struct FusedMlpFn : torch::autograd::Function<FusedMlpFn> {
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& x,
                               const std::string& act, torch::TensorList params) {
    auto xc = x.contiguous();
    std::vector<torch::Tensor> ps;
    for (const auto& t : params) ps.push_back(t.contiguous());
    const auto layers = layer_views(ps);
    const std::int64_t R = xc.size(0);
    std::vector<torch::Tensor> hs;
    std::vector<float*> hp;
    for (std::size_t l = 0; l + 1 < layers.size(); ++l) {
      hs.push_back(torch::empty({R, layers[l].out}, torch::kFloat32));
      hp.push_back(hs.back().data_ptr<float>());
    }
    auto y = torch::empty({R, layers.back().out}, torch::kFloat32);
    fused::forward(layers, parse_act(act), xc.data_ptr<float>(), R, y.data_ptr<float>(), hp.data());
    std::vector<torch::Tensor> saved{xc};
    saved.insert(saved.end(), hs.begin(), hs.end());
    saved.insert(saved.end(), ps.begin(), ps.end());
    ctx->save_for_backward(saved);
    ctx->saved_data["hidden"] = static_cast<std::int64_t>(hs.size());
    ctx->saved_data["act"] = act;
    return y;
  }
  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grad) {
    const auto saved = ctx->get_saved_variables();
    const auto nh = static_cast<std::size_t>(ctx->saved_data["hidden"].toInt());
    const torch::Tensor& xc = saved[0];
    std::vector<const float*> hp;
    for (std::size_t l = 0; l < nh; ++l) hp.push_back(saved[1 + l].data_ptr<float>());
    std::vector<torch::Tensor> ps(saved.begin() + 1 + static_cast<std::ptrdiff_t>(nh), saved.end());
    const auto layers = layer_views(ps);
    auto dY = grad[0].contiguous();
    torch::autograd::variable_list out{torch::Tensor(), torch::Tensor()};  // x, act
    std::vector<fused::LayerGrad> g;
    for (std::size_t i = 0; i + 1 < ps.size(); i += 2) {
      out.push_back(torch::empty_like(ps[i]));
      out.push_back(torch::empty_like(ps[i + 1]));
      g.push_back({out[out.size() - 2].data_ptr<float>(), out.back().data_ptr<float>()});
    }
    fused::backward(layers, parse_act(ctx->saved_data["act"].toStringRef()), xc.data_ptr<float>(), hp.data(),
                    dY.data_ptr<float>(), xc.size(0), g);
    return out;
  }
};

}  // namespace

torch::Tensor fused_mlp_forward(torch::nn::Sequential& net, const std::string& act, const torch::Tensor& x) {
  if (x.scalar_type() != torch::kFloat32 || x.dim() != 2 || x.requires_grad())
    throw std::invalid_argument("fused MLP: needs a 2-D float32 input that requires no gradient");
  auto ps = net->parameters();
  bool need_grad = false;
  for (const auto& p : ps) need_grad = need_grad || p.requires_grad();
  if (torch::GradMode::is_enabled() && need_grad) return FusedMlpFn::apply(x, act, torch::TensorList(ps));
  torch::NoGradGuard ng;
  auto xc = x.contiguous();
  const auto cps = contiguous_params(net);
  const auto layers = layer_views(cps);
  auto y = torch::empty({xc.size(0), layers.back().out}, torch::kFloat32);
  fused::forward(layers, parse_act(act), xc.data_ptr<float>(), xc.size(0), y.data_ptr<float>(), nullptr);
  return y;
}

torch::nn::Sequential make_mlp(int in, const std::vector<int>& hidden, int out, const std::string& act,
                               double out_gain, at::Generator& gen) {
  if (act != "tanh" && act != "relu")
    throw std::invalid_argument("ppo.activation must be \"tanh\" or \"relu\", got \"" + act + "\"");
  torch::nn::Sequential seq;
  auto add_linear = [&](int i, int o, double gain) {
    torch::nn::Linear lin(i, o);
    torch::NoGradGuard ng;
    orthogonal_init(lin->weight, gain, gen);
    lin->bias.zero_();
    seq->push_back(lin);
  };
  int prev = in;
  for (int h : hidden) {
    if (h <= 0) throw std::invalid_argument("hidden layer sizes must be > 0");
    add_linear(prev, h, std::sqrt(2.0));
    if (act == "tanh") seq->push_back(FastTanh());
    else seq->push_back(torch::nn::ReLU());
    prev = h;
  }
  add_linear(prev, out, out_gain);
  return seq;
}

void orthogonal_init(torch::Tensor& w, double gain, at::Generator& gen) {
  const auto rows = w.size(0), cols = w.numel() / rows;
  auto flat = at::normal(0.0, 1.0, {rows, cols}, gen, torch::kFloat64);
  if (rows < cols) flat = flat.t();
  auto [q, r] = torch::linalg_qr(flat);
  q = q * torch::sign(torch::diagonal(r, 0));  // make the decomposition unique
  if (rows < cols) q = q.t();
  w.copy_((q * gain).reshape(w.sizes()));
}

ActorCriticImpl::ActorCriticImpl(const NetSpec& spec, std::uint64_t init_seed) : spec_(spec) {
  if (spec.obs_dim <= 0 || spec.act_dim <= 0) throw std::invalid_argument("obs_dim and act_dim must be > 0");
  auto gen = at::make_generator<at::CPUGeneratorImpl>(init_seed);
  actor = register_module("actor", make_mlp(spec.obs_dim, spec.actor_hidden, spec.act_dim, spec.activation, 0.01, gen));
  critic = register_module("critic", make_mlp(spec.obs_dim, spec.critic_hidden, 1, spec.activation, 1.0, gen));
  log_std = register_parameter("log_std", torch::full({spec.act_dim}, spec.log_std_init, torch::kFloat32));
  actor_fused_ = spec.fused && fused::supported(spec.actor_hidden, spec.activation);
  critic_fused_ = spec.fused && fused::supported(spec.critic_hidden, spec.activation);
  if (spec.mirror) {
    const std::string p = otter::mirror_problem(*spec.mirror, spec.obs_dim, spec.act_dim);
    if (!p.empty()) throw std::invalid_argument("invalid mirror: " + p);
    auto idx = [](const std::vector<int>& v) {
      return torch::tensor(std::vector<std::int64_t>(v.begin(), v.end()), torch::kInt64);
    };
    obs_index_ = idx(spec.mirror->obs_index);
    act_index_ = idx(spec.mirror->act_index);
    obs_sign_ = torch::tensor(spec.mirror->obs_sign, torch::kFloat32);
    act_sign_ = torch::tensor(spec.mirror->act_sign, torch::kFloat32);
  }
}

torch::Tensor ActorCriticImpl::mirror_obs(const torch::Tensor& obs) const {
  return obs.index_select(1, obs_index_) * obs_sign_;
}

torch::Tensor ActorCriticImpl::run(torch::nn::Sequential& net, bool fused, const torch::Tensor& x) {
  if (fused && x.scalar_type() == torch::kFloat32 && x.dim() == 2 && !x.requires_grad())
    return fused_mlp_forward(net, spec_.activation, x);
  return net->forward(x);
}

// With a mirror, one pass over [obs; S obs] (2B rows), then the average of f(o) and S f(S o).
torch::Tensor ActorCriticImpl::action_mean(const torch::Tensor& obs) {
  if (!spec_.mirror) return run(actor, actor_fused_, obs);
  const auto B = obs.size(0);
  auto both = run(actor, actor_fused_, torch::cat({obs, mirror_obs(obs)}, 0));
  auto mirrored = both.narrow(0, B, B).index_select(1, act_index_) * act_sign_;
  return 0.5 * (both.narrow(0, 0, B) + mirrored);
}

torch::Tensor ActorCriticImpl::value(const torch::Tensor& obs) {
  if (!spec_.mirror) return run(critic, critic_fused_, obs).squeeze(-1);
  const auto B = obs.size(0);
  auto both = run(critic, critic_fused_, torch::cat({obs, mirror_obs(obs)}, 0)).squeeze(-1);
  return 0.5 * (both.narrow(0, 0, B) + both.narrow(0, B, B));
}

torch::Tensor ActorCriticImpl::policy_log_std() const {
  if (!spec_.mirror) return log_std;
  return 0.5 * (log_std + log_std.index_select(0, act_index_));
}

torch::Tensor gaussian_log_prob(const torch::Tensor& a, const torch::Tensor& mean, const torch::Tensor& log_std) {
  auto z = (a - mean) * torch::exp(-log_std);
  return (-0.5 * z * z).sum(-1) - (log_std.sum() + kHalfLog2Pi * static_cast<double>(log_std.numel()));
}

torch::Tensor gaussian_entropy(const torch::Tensor& log_std) {
  return (log_std + (0.5 + kHalfLog2Pi)).sum();
}

}  // namespace otter::rl
