// otter_policy (embedded/), without LibTorch: the binary format's round trip and every way a file
// can be wrong, the generated header's numbers, act() against a float64 evaluation of the same
// network, observe()'s wrapping and clamping, non-finite inputs, moves. The comparison with
// LibTorch's actor and with the env's observations is tests/rl/test_export.cpp.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <string>
#include <vector>

#include "otter_policy.h"
#include "otter_policy_writer.h"
#include "test_util.hpp"

using namespace otter_policy;
namespace fs = std::filesystem;

namespace {

constexpr double kPi = 3.14159265358979323846;

struct Lcg {
  std::uint64_t s;
  double next() {  // uniform in [-1, 1)
    s = s * 6364136223846793005ull + 1442695040888963407ull;
    return static_cast<double>(s >> 11) * 0x1.0p-52 - 1.0;
  }
};

// A made-up policy: obs_dim 10 (x2) or 8, the given hidden sizes and activation, weights ~ U(-a, a)
// with a = 1.5 / sqrt(fan_in), case-3-like observation constants.
PolicyData make_policy(std::vector<std::uint32_t> hidden, Activation act, bool x2 = true, std::uint64_t seed = 1) {
  PolicyData p;
  Lcg g{seed};
  p.obs_dim = x2 ? 10 : 8;
  p.hidden = std::move(hidden);
  p.activation = act;
  p.norm_obs = true;
  p.obs_clip = 10.0;
  p.norm_eps = 1e-8;
  for (std::uint32_t i = 0; i < p.obs_dim; ++i) {
    p.norm_mean.push_back(0.3 * g.next());
    p.norm_var.push_back(0.01 + 0.2 * (g.next() + 1.0));
  }
  std::vector<std::uint32_t> w{p.obs_dim};
  w.insert(w.end(), p.hidden.begin(), p.hidden.end());
  w.push_back(2);
  for (std::size_t l = 0; l + 1 < w.size(); ++l) {
    const double a = 1.5 / std::sqrt(static_cast<double>(w[l]));
    p.weight.emplace_back(static_cast<std::size_t>(w[l]) * w[l + 1]);
    p.bias.emplace_back(w[l + 1]);
    for (float& x : p.weight.back()) x = static_cast<float>(a * g.next());
    for (float& x : p.bias.back()) x = static_cast<float>(0.1 * g.next());
  }
  ObsConstants& c = p.obs;
  c.control_period_s = 0.05;
  c.max_steps = 3000;
  c.measured_current = x2;
  c.x_d = 0.5;
  c.y_d = -0.25;
  c.psi_d = kPi;
  c.inv_pos = 0.1;
  c.inv_u = 0.5;
  c.inv_v = 1.0;
  c.inv_r = 1.0;
  c.inv_e_d = 0.1;
  c.inv_current_speed = 2.0;
  c.current_dir_center = kPi;
  c.inv_current_dir = 1.0 / (60.0 * kPi / 180.0);
  p.action = {103.931, -101.737};
  p.global_step = 123456789;
  p.config_name = "made_up";
  p.source = "test_otter_policy";
  return p;
}

// act() of the same network in float64 (std::tanh), from the same float32 parameters.
void reference_act(const PolicyData& p, const float* obs, double* out) {
  std::vector<double> x(obs, obs + p.obs_dim);
  for (std::uint32_t i = 0; i < p.obs_dim; ++i) {
    const double z = (static_cast<double>(static_cast<float>(x[i])) - static_cast<float>(p.norm_mean[i])) *
                     static_cast<float>(1.0 / std::sqrt(p.norm_var[i] + p.norm_eps));
    x[i] = std::max(-p.obs_clip, std::min(p.obs_clip, z));
  }
  for (std::size_t l = 0; l < p.weight.size(); ++l) {
    const std::size_t out = p.bias[l].size(), in = x.size();
    std::vector<double> y(out);
    for (std::size_t o = 0; o < out; ++o) {
      double s = p.bias[l][o];
      for (std::size_t i = 0; i < in; ++i) s += static_cast<double>(p.weight[l][i * out + o]) * x[i];
      y[o] = l + 1 < p.weight.size() ? (p.activation == Activation::tanh ? std::tanh(s) : std::max(0.0, s)) : s;
    }
    x = y;
  }
  for (int j = 0; j < 2; ++j) out[j] = std::max(-1.0, std::min(1.0, x[j]));
}

std::vector<float> random_obs(int n, int dim, std::uint64_t seed, double scale) {
  Lcg g{seed};
  std::vector<float> o(static_cast<std::size_t>(n) * dim);
  for (float& v : o) v = static_cast<float>(scale * g.next());
  return o;
}

Policy load_ok(const std::vector<unsigned char>& bytes) {
  Policy p;
  Error err;
  EXPECT_EQ(p.load_bytes(bytes.data(), bytes.size(), &err, "test.bin"), Status::ok) << err.message;
  return p;
}

// Load `bytes` expecting `want`; returns the message.
std::string load_fails(const std::vector<unsigned char>& bytes, Status want) {
  Policy p;
  Error err;
  const Status s = p.load_bytes(bytes.data(), bytes.size(), &err, "bad.bin");
  EXPECT_EQ(s, want) << status_name(s) << ": " << err.message;
  EXPECT_EQ(err.status, want);
  EXPECT_FALSE(p.loaded());
  EXPECT_EQ(std::string(err.message).rfind("bad.bin: ", 0), 0u) << err.message;
  return err.message;
}

void put_u32(std::vector<unsigned char>& b, std::size_t at, std::uint32_t v) {
  for (int i = 0; i < 4; ++i) b[at + i] = static_cast<unsigned char>(v >> (8 * i));
}
void reseal(std::vector<unsigned char>& b) {  // recompute the checksum after an edit
  const std::uint64_t h = fnv1a64(b.data(), b.size() - 8);
  for (int i = 0; i < 8; ++i) b[b.size() - 8 + i] = static_cast<unsigned char>(h >> (8 * i));
}

}  // namespace

TEST(OtterPolicy, BinaryRoundTripKeepsEverything) {
  const PolicyData d = make_policy({64, 64}, Activation::tanh);
  const std::vector<unsigned char> bytes = encode_binary(d);
  // Header fields at their documented offsets (docs/export.md).
  EXPECT_EQ(std::memcmp(bytes.data(), "OTTERPOL", 8), 0);
  EXPECT_EQ(bytes[8], kFormatVersion);
  EXPECT_EQ(bytes[12] | bytes[13] << 8 | bytes[14] << 16 | bytes[15] << 24, static_cast<int>(bytes.size()));
  const std::size_t weights = (10 * 64 + 64) + (64 * 64 + 64) + (64 * 2 + 2);
  EXPECT_EQ(bytes.size(), 36 + 2 * 4 + 16 + 2 * 10 * 8 + 4 * weights + 8 + 4 + 11 * 8 + 16 + 8 + 4 + 7 + 4 + 17 + 8);
  const Policy p = load_ok(bytes);
  EXPECT_TRUE(p.loaded());
  EXPECT_EQ(p.obs_dim(), 10);
  EXPECT_EQ(p.act_dim(), 2);
  EXPECT_EQ(p.num_hidden(), 2);
  EXPECT_EQ(p.hidden(0), 64);
  EXPECT_EQ(p.hidden(1), 64);
  EXPECT_EQ(p.activation(), Activation::tanh);
  EXPECT_TRUE(p.norm_obs());
  EXPECT_TRUE(p.measured_current());
  EXPECT_EQ(p.control_period_s(), 0.05);
  EXPECT_EQ(p.max_steps(), 3000);
  EXPECT_EQ(p.n_max(), 103.931);
  EXPECT_EQ(p.n_min(), -101.737);
  EXPECT_EQ(p.current_dir_center(), kPi);
  EXPECT_EQ(p.global_step(), 123456789);
  EXPECT_STREQ(p.config_name(), "made_up");
  EXPECT_STREQ(p.source(), "test_otter_policy");
  // The same policy from its view (a header's path): bit-identical actions.
  Policy v;
  Error err;
  ASSERT_EQ(v.load_view(d.view(), &err), Status::ok) << err.message;
  const auto obs = random_obs(2000, 10, 7, 3.0);
  for (int k = 0; k < 2000; ++k) {
    float a[2], b[2];
    ASSERT_EQ(p.act(&obs[k * 10], a), Status::ok);
    ASSERT_EQ(v.act(&obs[k * 10], b), Status::ok);
    ASSERT_EQ(std::memcmp(a, b, sizeof a), 0) << k;
  }
}

TEST(OtterPolicy, FileOnDiskLoadsAndAMissingFileIsNamed) {
  const fs::path dir = otter::test_util::fresh_temp_dir("otter_policy", "file");
  const auto bytes = encode_binary(make_policy({16}, Activation::relu, false));
  {
    std::ofstream f(dir / "p.bin", std::ios::binary);
    f.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
  }
  Policy p;
  Error err;
  ASSERT_EQ(p.load_file((dir / "p.bin").c_str(), &err), Status::ok) << err.message;
  EXPECT_EQ(p.obs_dim(), 8);
  EXPECT_FALSE(p.measured_current());
  EXPECT_EQ(p.activation(), Activation::relu);
  const std::string missing = (dir / "missing.bin").string();
  EXPECT_EQ(p.load_file(missing.c_str(), &err), Status::io_error);
  EXPECT_FALSE(p.loaded());
  EXPECT_NE(std::string(err.message).find(missing + ": cannot open: No such file"), std::string::npos) << err.message;
  // A directory is not a policy either, and a null error pointer is allowed.
  EXPECT_NE(p.load_file(dir.c_str(), nullptr), Status::ok);
  fs::remove_all(dir);
}

TEST(OtterPolicy, ActMatchesAFloat64EvaluationOfTheSameNetwork) {
  // tanh and relu, one to four hidden layers, observations within and far outside the clip.
  const std::vector<std::pair<std::vector<std::uint32_t>, Activation>> nets = {
      {{64, 64}, Activation::tanh}, {{400, 300}, Activation::tanh}, {{7}, Activation::tanh},
      {{32, 16, 8, 4}, Activation::relu}, {{64, 64}, Activation::relu}};
  for (const auto& [hidden, act] : nets) {
    const PolicyData d = make_policy(hidden, act, true, hidden.size() * 31 + static_cast<int>(act));
    const Policy p = load_ok(encode_binary(d));
    double worst = 0;
    for (double scale : {0.5, 3.0, 1e3}) {
      const auto obs = random_obs(1000, 10, 11, scale);
      for (int k = 0; k < 1000; ++k) {
        float a[2];
        double r[2];
        ASSERT_EQ(p.act(&obs[k * 10], a), Status::ok);
        reference_act(d, &obs[k * 10], r);
        for (int j = 0; j < 2; ++j) {
          EXPECT_GE(a[j], -1.0f);
          EXPECT_LE(a[j], 1.0f);
          worst = std::max(worst, std::abs(a[j] - r[j]));
        }
      }
    }
    EXPECT_LT(worst, 1e-5) << hidden.size() << " hidden layers";
  }
}

TEST(OtterPolicy, WithoutNormalisationTheObservationGoesInAsItIs) {
  PolicyData d = make_policy({16, 16}, Activation::tanh);
  d.norm_obs = false;
  d.norm_mean.assign(10, 5.0);  // ignored
  const Policy p = load_ok(encode_binary(d));
  EXPECT_FALSE(p.norm_obs());
  PolicyData identity = d;
  identity.norm_obs = true;
  identity.norm_mean.assign(10, 0.0);
  identity.norm_var.assign(10, 1.0);
  identity.norm_eps = 0.0;
  identity.obs_clip = 1e30;
  const Policy q = load_ok(encode_binary(identity));
  const auto obs = random_obs(500, 10, 3, 5.0);
  for (int k = 0; k < 500; ++k) {
    float a[2], b[2];
    p.act(&obs[k * 10], a);
    q.act(&obs[k * 10], b);
    ASSERT_EQ(std::memcmp(a, b, sizeof a), 0);
  }
}

TEST(OtterPolicy, GeneratedHeaderHoldsTheExactNumbers) {
  const PolicyData d = make_policy({8}, Activation::tanh);
  const std::string h = header_source(d, "my_policy", "my_policy.h");
  EXPECT_NE(h.find("namespace my_policy {"), std::string::npos);
  EXPECT_NE(h.find("#include \"otter_policy.h\""), std::string::npos);
  EXPECT_NE(h.find("static const float kWeight0[80] = {"), std::string::npos);
  EXPECT_NE(h.find("static const double kNormVar[10] = {"), std::string::npos);
  EXPECT_NE(h.find("v.activation = otter_policy::Activation::tanh;"), std::string::npos);
  EXPECT_NE(h.find("v.config_name = \"made_up\";"), std::string::npos);
  // Every literal of kWeight1 and kNormMean reads back as the same bits.
  auto numbers = [&h](const std::string& name) {
    std::vector<double> v;
    std::size_t at = h.find(name + "[");
    at = h.find('{', at) + 1;
    const std::size_t end = h.find('}', at);
    const std::string body = h.substr(at, end - at);
    const char* p = body.c_str();
    for (;;) {
      char* e = nullptr;
      const double x = std::strtod(p, &e);
      if (e == p) break;
      v.push_back(x);
      p = e;
      while (*p == 'f' || *p == ',' || *p == ' ' || *p == '\n') ++p;
    }
    return v;
  };
  const auto w1 = numbers("kWeight1");
  ASSERT_EQ(w1.size(), d.weight[1].size());
  for (std::size_t i = 0; i < w1.size(); ++i) EXPECT_EQ(static_cast<float>(w1[i]), d.weight[1][i]) << i;
  const auto m = numbers("kNormMean");
  ASSERT_EQ(m.size(), 10u);
  for (std::size_t i = 0; i < m.size(); ++i) EXPECT_EQ(m[i], d.norm_mean[i]) << i;
  EXPECT_EQ(identifier("case3-dvl"), "case3_dvl");
  EXPECT_EQ(identifier("3x"), "_3x");
  EXPECT_EQ(identifier(""), "policy");
}

TEST(OtterPolicy, WrongMagicVersionSizeAndChecksumAreNamed) {
  const auto good = encode_binary(make_policy({64, 64}, Activation::tanh));
  // Not a policy: a LibTorch checkpoint starts with a zip header; a text file with text.
  std::vector<unsigned char> zip(good);
  zip[0] = 'P', zip[1] = 'K', zip[2] = 3, zip[3] = 4;
  EXPECT_NE(load_fails(zip, Status::bad_magic).find("not an otter policy file"), std::string::npos);
  const std::string text = "[sim]\nh = 0.05\nmax_steps = 3000\n";
  load_fails(std::vector<unsigned char>(text.begin(), text.end()), Status::bad_magic);
  // Another format version.
  std::vector<unsigned char> v2(good);
  put_u32(v2, 8, 2);
  reseal(v2);
  EXPECT_NE(load_fails(v2, Status::bad_version).find("format version 2, this library reads version 1"),
            std::string::npos);
  // Truncated at every length, and one byte too many.
  for (std::size_t n = 0; n < good.size(); ++n) {
    Policy p;
    Error err;
    const Status s = p.load_bytes(good.data(), n, &err, "cut.bin");
    ASSERT_EQ(s, Status::bad_size) << n << ": " << err.message;
    ASSERT_FALSE(p.loaded());
    if (n >= 24) {
      ASSERT_NE(std::string(err.message).find("(truncated)"), std::string::npos) << err.message;
    }
  }
  std::vector<unsigned char> longer(good);
  longer.push_back(0);
  EXPECT_NE(load_fails(longer, Status::bad_size).find("trailing bytes"), std::string::npos);
  // One flipped bit anywhere after the size field: the checksum catches it.
  for (std::size_t at = 16; at < good.size(); at += 7) {
    std::vector<unsigned char> bad(good);
    bad[at] ^= 0x10;
    Policy p;
    Error err;
    ASSERT_EQ(p.load_bytes(bad.data(), bad.size(), &err, "flip.bin"), Status::bad_checksum) << at;
    ASSERT_NE(std::string(err.message).find("checksum mismatch"), std::string::npos);
  }
}

TEST(OtterPolicy, ImpossibleLayoutsAreRejectedWithTheirField) {
  auto expect_layout = [](PolicyData d, const std::string& says) {
    const std::string msg = load_fails(encode_binary(d), Status::bad_layout);
    EXPECT_NE(msg.find(says), std::string::npos) << msg;
    Policy v;  // the view path checks the same
    Error err;
    EXPECT_EQ(v.load_view(d.view(), &err), Status::bad_layout);
  };
  const PolicyData base = make_policy({64, 64}, Activation::tanh);
  PolicyData d = base;
  d.obs.measured_current = false;  // 10 entries but x1
  expect_layout(d, "obs_dim is 10, the x1 observation has 8 entries");
  d = base;
  d.activation = static_cast<Activation>(7);
  expect_layout(d, "activation code 7");
  d = base;
  d.weight[1][5] = std::numeric_limits<float>::quiet_NaN();
  expect_layout(d, "layer 1 has a non-finite weight");
  d = base;
  d.norm_var[3] = -1.0;
  expect_layout(d, "normaliser entry 3");
  d = base;
  d.action.n_min = 5.0;
  expect_layout(d, "propeller limits");
  d = base;
  d.obs.control_period_s = 0.0;
  expect_layout(d, "control period");
  d = base;
  d.obs_clip = 0.0;
  expect_layout(d, "obs_clip");
  // Sizes the library does not run: checked before any allocation.
  d = make_policy({kMaxWidth + 1}, Activation::tanh);
  expect_layout(d, "hidden layer 0 has width 513, this library runs 1 to 512");
  std::vector<unsigned char> b = encode_binary(base);
  put_u32(b, 24, kMaxHiddenLayers + 1);  // num_hidden
  reseal(b);
  EXPECT_NE(load_fails(b, Status::bad_layout).find("9 hidden layers"), std::string::npos);
  b = encode_binary(base);
  put_u32(b, 20, 3);  // act_dim
  reseal(b);
  EXPECT_NE(load_fails(b, Status::bad_layout).find("act_dim is 3"), std::string::npos);
  b = encode_binary(base);
  put_u32(b, 36, 400);  // first hidden width: more weights than the file holds
  reseal(b);
  EXPECT_NE(load_fails(b, Status::bad_size).find("inconsistent dimensions"), std::string::npos);
}

TEST(OtterPolicy, NonFiniteInputsStopThePropellers) {
  const Policy p = load_ok(encode_binary(make_policy({64, 64}, Activation::tanh)));
  float obs[10] = {0.5f, 0.1f, 0.0f, 0.5f, 0.0f, 0.0f, 0.5f, -1.0f, 0.2f, 0.0f};
  float a[2];
  ASSERT_EQ(p.act(obs, a), Status::ok);
  for (float bad : {std::numeric_limits<float>::quiet_NaN(), std::numeric_limits<float>::infinity()}) {
    obs[4] = bad;
    EXPECT_EQ(p.act(obs, a), Status::nonfinite_input);
    EXPECT_EQ(a[0], 0.0f);
    EXPECT_EQ(a[1], 0.0f);
  }
  Measurement m;
  m.x = 5;
  m.psi = kPi;
  m.u = std::nan("");
  PropellerCommand cmd{1.0f, 1.0f};
  EXPECT_EQ(p.control(m, cmd), Status::nonfinite_input);
  EXPECT_EQ(cmd.left, 0.0f);
  EXPECT_EQ(cmd.right, 0.0f);
  // propellers(): the env's sanitising (non-finite -> 0, clip) and mapping.
  const float acts[] = {1.0f, -1.0f, 0.5f, -0.5f, 7.0f, -3.0f, std::nanf(""), 0.0f};
  const PropellerCommand c1 = p.propellers(acts), c2 = p.propellers(acts + 2), c3 = p.propellers(acts + 4),
                         c4 = p.propellers(acts + 6);
  EXPECT_EQ(c1.left, 103.931f);
  EXPECT_EQ(c1.right, -101.737f);
  EXPECT_EQ(c2.left, 0.5f * 103.931f);
  EXPECT_EQ(c2.right, 0.5f * -101.737f);
  EXPECT_EQ(c3.left, 103.931f);
  EXPECT_EQ(c3.right, -101.737f);
  EXPECT_EQ(c4.left, 0.0f);
  EXPECT_EQ(c4.right, 0.0f);
}

TEST(OtterPolicy, ObservationWrapsAnglesAndClampsTheStep) {
  const PolicyData d = make_policy({8}, Activation::tanh);
  const Policy p = load_ok(encode_binary(d));
  Measurement m;
  m.x = 6.5;
  m.y = 2.75;
  m.psi = kPi - 0.3;
  m.u = 1.0;
  m.v = 0.1;
  m.r = -0.05;
  m.current_speed = 0.25;
  m.current_dir = 190.0 * kPi / 180.0;
  m.step = 300;
  float o[10];
  p.observe(m, o);
  EXPECT_FLOAT_EQ(o[0], 0.6f);    // (6.5 - 0.5) / 10
  EXPECT_FLOAT_EQ(o[1], 0.3f);    // (2.75 + 0.25) / 10
  EXPECT_NEAR(o[2], 0.3 / kPi, 1e-6);  // psi rounded to float first
  EXPECT_FLOAT_EQ(o[3], 0.5f);
  EXPECT_FLOAT_EQ(o[4], 0.1f);
  EXPECT_FLOAT_EQ(o[5], -0.05f);
  EXPECT_FLOAT_EQ(o[6], std::sqrt(0.36f + 0.09f));
  EXPECT_EQ(o[7], static_cast<float>(2.0 * 300 / 3000 - 1.0));
  EXPECT_FLOAT_EQ(o[8], 0.5f);
  EXPECT_FLOAT_EQ(o[9], 10.0f / 60.0f);
  // Heading and current direction a turn away, or on the other side of +-pi: the same entries.
  float w[10];
  Measurement m2 = m;
  m2.psi += 4 * kPi;
  m2.current_dir -= 2 * kPi;  // -170°
  p.observe(m2, w);
  EXPECT_NEAR(w[2], o[2], 1e-6);
  EXPECT_NEAR(w[9], o[9], 1e-6);
  // The step entry runs from -1 (n = 0) to 1 (n = n_max) and stays there.
  m.step = -5;
  p.observe(m, w);
  EXPECT_EQ(w[7], -1.0f);
  m.step = 3000;
  p.observe(m, w);
  EXPECT_EQ(w[7], 1.0f);
  m.step = 100000;
  p.observe(m, w);
  EXPECT_EQ(w[7], 1.0f);
}

TEST(OtterPolicy, AnEmptyOrMovedFromPolicyDoesNothing) {
  Policy empty;
  float obs[10] = {}, a[2] = {1, 1};
  EXPECT_FALSE(empty.loaded());
  EXPECT_EQ(empty.act(obs, a), Status::not_loaded);
  EXPECT_EQ(a[0], 0.0f);
  PropellerCommand cmd{3, 3};
  EXPECT_EQ(empty.control(Measurement{}, cmd), Status::not_loaded);
  EXPECT_EQ(cmd.left, 0.0f);

  const auto bytes = encode_binary(make_policy({64, 64}, Activation::tanh));
  Policy p = load_ok(bytes);
  float before[2], after[2];
  const auto o = random_obs(1, 10, 5, 1.0);
  ASSERT_EQ(p.act(o.data(), before), Status::ok);
  Policy q(std::move(p));
  EXPECT_FALSE(p.loaded());  // NOLINT(bugprone-use-after-move): moved-from is empty by contract
  EXPECT_EQ(p.act(o.data(), after), Status::not_loaded);
  Policy r;
  r = std::move(q);
  ASSERT_EQ(r.act(o.data(), after), Status::ok);
  EXPECT_EQ(std::memcmp(before, after, sizeof before), 0);
  // A failed load empties a loaded policy.
  Error err;
  EXPECT_EQ(r.load_bytes(bytes.data(), 10, &err), Status::bad_size);
  EXPECT_FALSE(r.loaded());
}
