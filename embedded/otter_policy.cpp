// otter_policy: see otter_policy.h; the file format is in docs/export.md.
#include "otter_policy.h"

#include <cerrno>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <cstring>
#include <new>
#include <utility>

#if defined(__GNUC__) || defined(__clang__) || defined(_MSC_VER)
#define OTTER_POLICY_RESTRICT __restrict
#else
#define OTTER_POLICY_RESTRICT
#endif

namespace otter_policy {
namespace {

// ---- Float math as the training code runs it ---------------------------------------------------
// Copies of otter-dock's include/otter/simd_math.hpp and docking_task.hpp lane forms (which this
// library cannot include: it has no dependency), so that observe() gives the env's bits and the
// hidden layers' tanh vectorises: plain arithmetic and quiet comparisons, no libm call.

float as_float(std::int32_t i) {
  float x;
  std::memcpy(&x, &i, sizeof x);
  return x;
}
std::int32_t as_int(float x) {
  std::int32_t i;
  std::memcpy(&i, &x, sizeof i);
  return i;
}

// e^x, Cephes expf scheme, x clamped to [-87, 88] (simd::exp).
inline float exp_f(float x) {
  x = std::isless(x, -87.0f) ? -87.0f : x;
  x = std::isgreater(x, 88.0f) ? 88.0f : x;
  float kf = (x * 1.44269504088896341f + 12582912.0f) - 12582912.0f;
  kf = kf != kf ? 0.0f : kf;
  const float r = (x - kf * 0.693359375f) - kf * -2.12194440e-4f;
  const float z = r * r;
  const float p =
      ((((((1.9875691500e-4f * r + 1.3981999507e-3f) * r + 8.3334519073e-3f) * r + 4.1665795894e-2f) * r +
         1.6666665459e-1f) * r + 5.0000001201e-1f) * z + r) + 1.0f;
  const std::int32_t k = static_cast<std::int32_t>(kf);
  return p * as_float(static_cast<std::int32_t>(static_cast<std::uint32_t>(k + 127) << 23));
}

// tanh: odd polynomial for |x| < 0.625 (Cephes tanhf), 1 - 2 / (e^(2|x|) + 1) beyond (simd::tanh;
// about 2 ulp; LibTorch's actor uses Eigen's rational approximation, also within 3e-7).
inline float tanh_f(float x) {
  const float ax = std::isless(x, 0.0f) ? -x : x;
  const float z = x * x;
  const float small =
      x + x * z * ((((-5.70498872745e-3f * z + 2.06390887954e-2f) * z - 5.37397155531e-2f) * z + 1.33314422036e-1f) * z -
                   3.33332819422e-1f);
  const float big_abs = 1.0f - 2.0f / (exp_f(2.0f * ax) + 1.0f);
  const float big = std::isless(x, 0.0f) ? -big_abs : big_abs;
  return std::isless(ax, 0.625f) ? small : big;
}

// sqrt within 1 ulp from the bit-trick reciprocal square root (simd::sqrt): the env computes e_d so.
inline float sqrt_f(float x) {
  const std::int32_t ix = as_int(x);
  const bool tiny = ix < 0x0d800000;
  const float xs = tiny ? x * 1.26765060e30f : x;
  float y = as_float(0x5f3759df - (as_int(xs) >> 1));
  const float hx = 0.5f * xs;
  y = y * (1.5f - hx * y * y);
  y = y * (1.5f - hx * y * y);
  float s = xs * y;
  const float e = xs - s * s;
  s = s + e * (0.5f * y);
  s = tiny ? s * 8.88178420e-16f : s;
  const std::int32_t sp = (((ix & 0x7fffffff) == 0) | (ix == 0x7f800000)) ? ix : 0x7fc00000;
  const std::int32_t mask = -static_cast<std::int32_t>(ix <= 0 || ix >= 0x7f800000);
  return as_float((as_int(s) & ~mask) | (sp & mask));
}

// Smallest signed angle in float (task::ssa_f): `a` itself, bit for bit, when |a| <= pi.
inline float ssa_f(float a) {
  const float k = (a * 0.159154943091895335769f + 12582912.0f) - 12582912.0f;
  const float r = (a - k * 6.28125f) - k * 1.9353071795864769253e-3f;
  const float abs_a = std::isless(a, 0.0f) ? -a : a;
  return std::islessequal(abs_a, 3.14159265358979323846f) ? a : r;
}

constexpr double kPi = 3.14159265358979323846;
const float kInvPi = static_cast<float>(1.0 / kPi);

// y = W^T x + b for input-major W (in x out): out-wide multiply-adds, one input at a time, which
// vectorise over the outputs without reassociating any sum. (Blocks of 32 accumulators measured
// slower here, bench_policy.)
inline void dense(const float* OTTER_POLICY_RESTRICT w, const float* OTTER_POLICY_RESTRICT b,
                  const float* OTTER_POLICY_RESTRICT x, std::uint32_t in, std::uint32_t out,
                  float* OTTER_POLICY_RESTRICT y) {
  for (std::uint32_t o = 0; o < out; ++o) y[o] = b[o];
  for (std::uint32_t i = 0; i < in; ++i) {
    const float xi = x[i];
    const float* OTTER_POLICY_RESTRICT row = w + static_cast<std::size_t>(i) * out;
    for (std::uint32_t o = 0; o < out; ++o) y[o] += xi * row[o];
  }
}

// ---- Errors ----------------------------------------------------------------------------------

Status fail(Error* err, Status s, const char* where, const char* fmt, ...) {
  if (err) {
    err->status = s;
    int n = std::snprintf(err->message, sizeof err->message, "%s: ", where);
    if (n < 0) n = 0;
    if (static_cast<std::size_t>(n) < sizeof err->message) {
      std::va_list ap;
      va_start(ap, fmt);
      std::vsnprintf(err->message + n, sizeof err->message - static_cast<std::size_t>(n), fmt, ap);
      va_end(ap);
    }
  }
  return s;
}

void copy_string(char* dst, std::size_t cap, const char* src) {
  std::size_t n = 0;
  if (src)
    while (n + 1 < cap && src[n]) {
      dst[n] = src[n];
      ++n;
    }
  dst[n] = '\0';
}

bool finite_all(const float* p, std::size_t n) {
  for (std::size_t i = 0; i < n; ++i)
    if (!std::isfinite(p[i])) return false;
  return true;
}

// ---- Little-endian reading ---------------------------------------------------------------------

struct Reader {
  const unsigned char* p;
  std::size_t size, pos;
  bool ok = true;
  bool take(std::size_t n) {
    if (!ok || n > size - pos) return ok = false;
    return true;
  }
  std::uint64_t le(int bytes) {
    if (!take(static_cast<std::size_t>(bytes))) return 0;
    std::uint64_t v = 0;
    for (int i = 0; i < bytes; ++i) v |= static_cast<std::uint64_t>(p[pos + i]) << (8 * i);
    pos += static_cast<std::size_t>(bytes);
    return v;
  }
  std::uint32_t u32() { return static_cast<std::uint32_t>(le(4)); }
  std::int64_t i64() { return static_cast<std::int64_t>(le(8)); }
  double f64() {
    const std::uint64_t u = le(8);
    double d;
    std::memcpy(&d, &u, sizeof d);
    return d;
  }
  float f32() {
    const std::uint32_t u = u32();
    float f;
    std::memcpy(&f, &u, sizeof f);
    return f;
  }
};

}  // namespace

const char* status_name(Status s) {
  switch (s) {
    case Status::ok: return "ok";
    case Status::io_error: return "io_error";
    case Status::bad_magic: return "bad_magic";
    case Status::bad_version: return "bad_version";
    case Status::bad_size: return "bad_size";
    case Status::bad_checksum: return "bad_checksum";
    case Status::bad_layout: return "bad_layout";
    case Status::out_of_memory: return "out_of_memory";
    case Status::not_loaded: return "not_loaded";
    case Status::nonfinite_input: return "nonfinite_input";
  }
  return "unknown";
}

std::uint64_t fnv1a64(const void* data, std::size_t size) {
  const unsigned char* p = static_cast<const unsigned char*>(data);
  std::uint64_t h = 14695981039346656037ull;
  for (std::size_t i = 0; i < size; ++i) {
    h ^= p[i];
    h *= 1099511628211ull;
  }
  return h;
}

Policy::Policy(Policy&& o) noexcept : d_(o.d_), storage_(std::move(o.storage_)) { o.d_ = Data{}; }

Policy& Policy::operator=(Policy&& o) noexcept {
  if (this != &o) {
    d_ = o.d_;
    storage_ = std::move(o.storage_);
    o.d_ = Data{};
  }
  return *this;
}

Status Policy::install(const PolicyView& v, Error* err) {
  const char* where = v.source && v.source[0] ? v.source : "policy";
  Data d;
  if (v.act_dim != static_cast<std::uint32_t>(kActDim))
    return fail(err, Status::bad_layout, where, "act_dim is %u, the Otter has %d propellers", v.act_dim, kActDim);
  const std::uint32_t want_obs = v.obs.measured_current ? 10u : 8u;
  if (v.obs_dim != want_obs)
    return fail(err, Status::bad_layout, where, "obs_dim is %u, the %s observation has %u entries", v.obs_dim,
                v.obs.measured_current ? "x2 (measured current)" : "x1", want_obs);
  if (v.num_hidden < 1 || v.num_hidden > static_cast<std::uint32_t>(kMaxHiddenLayers))
    return fail(err, Status::bad_layout, where, "%u hidden layers, this library runs 1 to %d", v.num_hidden,
                kMaxHiddenLayers);
  d.obs_dim = v.obs_dim;
  d.num_hidden = v.num_hidden;
  d.width[0] = v.obs_dim;
  for (std::uint32_t l = 0; l < v.num_hidden; ++l) {
    if (v.hidden[l] < 1 || v.hidden[l] > static_cast<std::uint32_t>(kMaxWidth))
      return fail(err, Status::bad_layout, where, "hidden layer %u has width %u, this library runs 1 to %d", l,
                  v.hidden[l], kMaxWidth);
    d.width[l + 1] = v.hidden[l];
  }
  d.width[v.num_hidden + 1] = v.act_dim;
  if (v.activation != Activation::tanh && v.activation != Activation::relu)
    return fail(err, Status::bad_layout, where, "activation code %u is neither 0 (tanh) nor 1 (relu)",
                static_cast<unsigned>(v.activation));
  d.activation = v.activation;
  for (std::uint32_t l = 0; l <= v.num_hidden; ++l) {
    const std::size_t in = d.width[l], out = d.width[l + 1];
    if (!v.weight[l] || !v.bias[l]) return fail(err, Status::bad_layout, where, "layer %u has no weights", l);
    if (!finite_all(v.weight[l], in * out) || !finite_all(v.bias[l], out))
      return fail(err, Status::bad_layout, where, "layer %u has a non-finite weight or bias", l);
    d.weight[l] = v.weight[l];
    d.bias[l] = v.bias[l];
  }
  d.norm_obs = v.norm_obs;
  if (v.norm_obs) {
    if (!(std::isfinite(v.obs_clip) && v.obs_clip > 0))
      return fail(err, Status::bad_layout, where, "obs_clip %g is not a positive number", v.obs_clip);
    if (!(std::isfinite(v.norm_eps) && v.norm_eps >= 0))
      return fail(err, Status::bad_layout, where, "normaliser epsilon %g is not >= 0", v.norm_eps);
    if (!v.norm_mean || !v.norm_var) return fail(err, Status::bad_layout, where, "no normaliser statistics");
    d.clip = static_cast<float>(v.obs_clip);
    for (std::uint32_t i = 0; i < v.obs_dim; ++i) {
      const double m = v.norm_mean[i], var = v.norm_var[i];
      if (!std::isfinite(m) || !std::isfinite(var) || var < 0 || !(var + v.norm_eps > 0))
        return fail(err, Status::bad_layout, where, "normaliser entry %u has mean %g, variance %g", i, m, var);
      // As ObsNormalizer::refresh(): float32 of the mean and of 1 / sqrt(var + eps) in double.
      d.mean[i] = static_cast<float>(m);
      d.inv_std[i] = static_cast<float>(1.0 / std::sqrt(var + v.norm_eps));
    }
  }
  const ObsConstants& c = v.obs;
  const double consts[] = {c.x_d, c.y_d, c.psi_d, c.inv_pos, c.inv_u, c.inv_v, c.inv_r, c.inv_e_d,
                           c.inv_current_speed, c.current_dir_center, c.inv_current_dir};
  for (double k : consts)
    if (!std::isfinite(k)) return fail(err, Status::bad_layout, where, "a non-finite observation constant");
  if (!(std::isfinite(c.control_period_s) && c.control_period_s > 0))
    return fail(err, Status::bad_layout, where, "control period %g s is not positive", c.control_period_s);
  if (c.max_steps < 1) return fail(err, Status::bad_layout, where, "max_steps is 0");
  if (!(std::isfinite(v.action.n_max) && v.action.n_max > 0 && std::isfinite(v.action.n_min) && v.action.n_min < 0))
    return fail(err, Status::bad_layout, where, "propeller limits n_max %g, n_min %g rad/s are not > 0 and < 0",
                v.action.n_max, v.action.n_min);
  d.mirror = v.mirror;
  if (v.mirror) {
    // S z = sign .* z (x1 and x2 swap no entries), and normalise(S x) = S normalise(x) only when
    // the statistics are symmetric under S: the mean of every negated entry 0.
    for (std::uint32_t i = 0; i < v.obs_dim; ++i)
      if (v.norm_obs && kMirrorSign[i] < 0 && d.mean[i] != 0.0f)
        return fail(err, Status::bad_layout, where,
                    "a mirror policy whose normaliser mean of entry %u is %g, not 0 (not symmetric)", i,
                    static_cast<double>(d.mean[i]));
  }
  d.obs = c;
  d.action = v.action;
  // As task::TaskConstantsF::from(): each constant rounded to float once.
  d.x_d = static_cast<float>(c.x_d);
  d.y_d = static_cast<float>(c.y_d);
  d.psi_d = static_cast<float>(c.psi_d);
  d.inv_pos = static_cast<float>(c.inv_pos);
  d.inv_u = static_cast<float>(c.inv_u);
  d.inv_v = static_cast<float>(c.inv_v);
  d.inv_r = static_cast<float>(c.inv_r);
  d.inv_e_d = static_cast<float>(c.inv_e_d);
  d.inv_Vc = static_cast<float>(c.inv_current_speed);
  d.beta_center = static_cast<float>(c.current_dir_center);
  d.inv_beta = static_cast<float>(c.inv_current_dir);
  d.n_max = static_cast<float>(v.action.n_max);
  d.n_min = static_cast<float>(v.action.n_min);
  d.global_step = v.global_step;
  copy_string(d.config_name, sizeof d.config_name, v.config_name);
  copy_string(d.source, sizeof d.source, v.source);
  d.loaded = true;
  d_ = d;
  return Status::ok;
}

Status Policy::load_view(const PolicyView& view, Error* err) {
  d_ = Data{};
  storage_.reset();
  return install(view, err);
}

Status Policy::load_bytes(const void* data, std::size_t size, Error* err, const char* source) {
  d_ = Data{};
  storage_.reset();
  const char* where = source ? source : "<memory>";
  const unsigned char* p = static_cast<const unsigned char*>(data);
  constexpr std::size_t kHeader = 16, kChecksum = 8;
  if (!p && size) return fail(err, Status::io_error, where, "no data");
  if (size >= 8 && std::memcmp(p, kMagic, 8) != 0)
    return fail(err, Status::bad_magic, where, "not an otter policy file (no \"OTTERPOL\" magic at the start)");
  if (size < kHeader + kChecksum)
    return fail(err, Status::bad_size, where, "%zu bytes, too short for an otter policy file", size);
  Reader r{p, size, 8};
  const std::uint32_t version = r.u32();
  if (version != kFormatVersion)
    return fail(err, Status::bad_version, where, "format version %u, this library reads version %u", version,
                kFormatVersion);
  const std::uint32_t declared = r.u32();
  if (declared != size)
    return fail(err, Status::bad_size, where, "%zu bytes, its header says %u (%s)", size, declared,
                size < declared ? "truncated" : "trailing bytes");
  std::uint64_t stored = 0;
  for (int i = 0; i < 8; ++i) stored |= static_cast<std::uint64_t>(p[size - kChecksum + i]) << (8 * i);
  if (fnv1a64(p, size - kChecksum) != stored)
    return fail(err, Status::bad_checksum, where, "checksum mismatch: the file is corrupted");
  r.size = size - kChecksum;  // fields end where the checksum starts

  PolicyView v;
  v.source = where;
  v.obs_dim = r.u32();
  v.act_dim = r.u32();
  v.num_hidden = r.u32();
  const std::uint32_t activation = r.u32();
  const std::uint32_t flags = r.u32();
  if (!r.ok) return fail(err, Status::bad_size, where, "truncated in the dimensions");
  v.activation = static_cast<Activation>(activation);
  v.norm_obs = (flags & 1u) != 0;
  v.obs.measured_current = (flags & 2u) != 0;
  v.mirror = (flags & 4u) != 0;
  if (flags & ~7u) return fail(err, Status::bad_layout, where, "unknown flags 0x%x", flags);
  if (v.obs_dim < 1 || v.obs_dim > static_cast<std::uint32_t>(kMaxObsDim))
    return fail(err, Status::bad_layout, where, "obs_dim %u is not 1 to %d", v.obs_dim, kMaxObsDim);
  if (v.act_dim != static_cast<std::uint32_t>(kActDim))
    return fail(err, Status::bad_layout, where, "act_dim is %u, the Otter has %d propellers", v.act_dim, kActDim);
  if (v.num_hidden < 1 || v.num_hidden > static_cast<std::uint32_t>(kMaxHiddenLayers))
    return fail(err, Status::bad_layout, where, "%u hidden layers, this library runs 1 to %d", v.num_hidden,
                kMaxHiddenLayers);
  std::uint32_t width[kMaxHiddenLayers + 2];
  width[0] = v.obs_dim;
  for (std::uint32_t l = 0; l < v.num_hidden; ++l) {
    v.hidden[l] = r.u32();
    if (v.hidden[l] < 1 || v.hidden[l] > static_cast<std::uint32_t>(kMaxWidth))
      return fail(err, Status::bad_layout, where, "hidden layer %u has width %u, this library runs 1 to %d", l,
                  v.hidden[l], kMaxWidth);
    width[l + 1] = v.hidden[l];
  }
  width[v.num_hidden + 1] = v.act_dim;
  double mean[kMaxObsDim], var[kMaxObsDim];
  v.obs_clip = r.f64();
  v.norm_eps = r.f64();
  for (std::uint32_t i = 0; i < v.obs_dim; ++i) mean[i] = r.f64();
  for (std::uint32_t i = 0; i < v.obs_dim; ++i) var[i] = r.f64();
  v.norm_mean = mean;
  v.norm_var = var;
  std::size_t floats = 0;
  for (std::uint32_t l = 0; l <= v.num_hidden; ++l) floats += static_cast<std::size_t>(width[l] + 1) * width[l + 1];
  if (!r.ok || floats > (r.size - r.pos) / 4)
    return fail(err, Status::bad_size, where, "shorter than its %zu weights need (inconsistent dimensions)", floats);
  std::unique_ptr<float[]> store(new (std::nothrow) float[floats]);
  if (!store) return fail(err, Status::out_of_memory, where, "cannot allocate %zu weights", floats);
  float* w = store.get();
  for (std::uint32_t l = 0; l <= v.num_hidden; ++l) {
    const std::size_t in = width[l], out = width[l + 1];
    v.weight[l] = w;
    for (std::size_t k = 0; k < in * out; ++k) *w++ = r.f32();
    v.bias[l] = w;
    for (std::size_t k = 0; k < out; ++k) *w++ = r.f32();
  }
  ObsConstants& c = v.obs;
  c.control_period_s = r.f64();
  c.max_steps = r.u32();
  c.x_d = r.f64();
  c.y_d = r.f64();
  c.psi_d = r.f64();
  c.inv_pos = r.f64();
  c.inv_u = r.f64();
  c.inv_v = r.f64();
  c.inv_r = r.f64();
  c.inv_e_d = r.f64();
  c.inv_current_speed = r.f64();
  c.current_dir_center = r.f64();
  c.inv_current_dir = r.f64();
  v.action.n_max = r.f64();
  v.action.n_min = r.f64();
  v.global_step = r.i64();
  char name[kMaxNameLength + 1] = {}, checkpoint[kMaxSourceLength + 1] = {};
  auto read_string = [&r, p](char* dst, std::size_t cap) {  // u32 length, bytes; cut to cap - 1
    const std::uint32_t len = r.u32();
    if (!r.take(len)) return;
    const std::size_t keep = len < cap - 1 ? len : cap - 1;
    std::memcpy(dst, p + r.pos, keep);
    dst[keep] = '\0';
    r.pos += len;
  };
  read_string(name, sizeof name);
  read_string(checkpoint, sizeof checkpoint);
  if (!r.ok) return fail(err, Status::bad_size, where, "truncated in the fields after the weights");
  if (r.pos != r.size)
    return fail(err, Status::bad_size, where, "%zu unread bytes before the checksum", r.size - r.pos);
  v.config_name = name;
  // Messages name the file; the checkpoint it came from is kept as provenance.
  const Status s = install(v, err);
  if (s != Status::ok) return s;
  copy_string(d_.source, sizeof d_.source, checkpoint);
  storage_ = std::move(store);
  return Status::ok;
}

Status Policy::load_file(const char* path, Error* err) {
  d_ = Data{};
  storage_.reset();
  const char* where = path ? path : "<null path>";
  if (!path) return fail(err, Status::io_error, where, "no path");
  std::FILE* f = std::fopen(path, "rb");
  if (!f) return fail(err, Status::io_error, where, "cannot open: %s", std::strerror(errno));
  constexpr long kMaxFile = 64L << 20;
  long size = -1;
  if (std::fseek(f, 0, SEEK_END) == 0) size = std::ftell(f);
  if (size < 0 || std::fseek(f, 0, SEEK_SET) != 0) {
    std::fclose(f);
    return fail(err, Status::io_error, where, "cannot read its size");
  }
  if (size > kMaxFile) {
    std::fclose(f);
    return fail(err, Status::bad_size, where, "%ld bytes, larger than any policy this library runs", size);
  }
  std::unique_ptr<unsigned char[]> buf(new (std::nothrow) unsigned char[static_cast<std::size_t>(size) + 1]);
  if (!buf) {
    std::fclose(f);
    return fail(err, Status::out_of_memory, where, "cannot allocate %ld bytes", size);
  }
  const std::size_t got = std::fread(buf.get(), 1, static_cast<std::size_t>(size), f);
  const bool read_error = std::ferror(f) != 0;
  std::fclose(f);
  if (read_error || got != static_cast<std::size_t>(size))
    return fail(err, Status::io_error, where, "read error after %zu of %ld bytes", got, size);
  return load_bytes(buf.get(), got, err, path);
}

void Policy::mlp(const float* z, float* out) const noexcept {
  const Data& d = d_;
  alignas(64) float buf[2][kMaxWidth];
  const float* x = z;
  const std::uint32_t layers = d.num_hidden + 1;
  for (std::uint32_t l = 0; l < layers; ++l) {
    const std::uint32_t n_out = d.width[l + 1];
    float* y = l + 1 < layers ? buf[(l + 1) & 1u] : out;
    dense(d.weight[l], d.bias[l], x, d.width[l], n_out, y);
    if (l + 1 < layers) {
      if (d.activation == Activation::tanh) {
        for (std::uint32_t o = 0; o < n_out; ++o) y[o] = tanh_f(y[o]);
      } else {
        for (std::uint32_t o = 0; o < n_out; ++o) y[o] = std::isgreater(y[o], 0.0f) ? y[o] : 0.0f;
      }
    }
    x = y;
  }
}

Status Policy::act(const float* obs, float* actions) const noexcept {
  const Data& d = d_;
  actions[0] = actions[1] = 0.0f;
  if (!d.loaded) return Status::not_loaded;
  float z[kMaxObsDim] = {};
  for (std::uint32_t i = 0; i < d.obs_dim; ++i) {
    float v = obs[i];
    if (!std::isfinite(v)) return Status::nonfinite_input;
    if (d.norm_obs) {
      // ObsNormalizer::normalize(): (raw - mean) * inv_std, then clamp, in float32.
      v = (v - d.mean[i]) * d.inv_std[i];
      v = std::isless(v, -d.clip) ? -d.clip : v;
      v = std::isgreater(v, d.clip) ? d.clip : v;
    }
    z[i] = v;
  }
  float mean[kActDim] = {};
  mlp(z, mean);
  if (d.mirror) {
    // ActorCritic::action_mean with a mirror: 0.5 * (f(z) + P f(S z)).
    float sz[kMaxObsDim] = {}, m2[kActDim] = {};
    for (std::uint32_t i = 0; i < d.obs_dim; ++i) sz[i] = kMirrorSign[i] * z[i];
    mlp(sz, m2);
    const float m0 = mean[0];
    mean[0] = 0.5f * (m0 + m2[1]);
    mean[1] = 0.5f * (mean[1] + m2[0]);
  }
  for (int j = 0; j < kActDim; ++j) {
    float a = mean[j];
    a = std::isless(a, -1.0f) ? -1.0f : a;
    actions[j] = std::isgreater(a, 1.0f) ? 1.0f : a;
  }
  return Status::ok;
}

void Policy::observe(const Measurement& m, float* out) const noexcept {
  const Data& d = d_;
  if (!d.loaded) return;
  // The env's state is float: the measurement is rounded to float first, then DockingEnv's
  // observe_lanes() formulas run on it (task::errors_f and the scalings of §5).
  const float x = static_cast<float>(m.x), y = static_cast<float>(m.y), psi = static_cast<float>(m.psi);
  const float x_t = x - d.x_d, y_t = y - d.y_d;
  const float e_d = sqrt_f(x_t * x_t + y_t * y_t);
  const float e_psi = ssa_f(d.psi_d - psi);
  out[0] = x_t * d.inv_pos;
  out[1] = y_t * d.inv_pos;
  out[2] = e_psi * kInvPi;
  out[3] = static_cast<float>(m.u) * d.inv_u;
  out[4] = static_cast<float>(m.v) * d.inv_v;
  out[5] = static_cast<float>(m.r) * d.inv_r;
  out[6] = e_d * d.inv_e_d;
  const std::int32_t max_steps = static_cast<std::int32_t>(d.obs.max_steps);
  const std::int32_t n = m.step < 0 ? 0 : (m.step > max_steps ? max_steps : m.step);
  out[7] = static_cast<float>(2.0 * n / max_steps - 1.0);  // as the env's table, in double
  if (d.obs.measured_current) {
    out[8] = static_cast<float>(m.current_speed) * d.inv_Vc;
    // The env's (beta_c - centre) / scale; wrapped to +-pi, which changes nothing within +-pi of
    // the centre (bit for bit) and keeps e.g. -170° and 190° the same direction.
    out[9] = ssa_f(static_cast<float>(m.current_dir) - d.beta_center) * d.inv_beta;
  }
}

PropellerCommand Policy::propellers(const float* actions) const noexcept {
  float n[kActDim];
  for (int j = 0; j < kActDim; ++j) {
    float a = actions[j];
    a = std::isfinite(a) ? a : 0.0f;
    a = std::isless(a, -1.0f) ? -1.0f : a;
    a = std::isgreater(a, 1.0f) ? 1.0f : a;
    // DockingEnv's sanitize_actions_block(): a n_max for a >= 0, -a n_min below.
    n[j] = std::isgreaterequal(a, 0.0f) ? a * d_.n_max : -a * d_.n_min;
  }
  return PropellerCommand{n[0], n[1]};
}

Status Policy::control(const Measurement& m, PropellerCommand& cmd, float* obs_out, float* actions_out) const noexcept {
  float obs[kMaxObsDim] = {};
  float a[kActDim];
  observe(m, obs);
  const Status s = act(obs, a);
  cmd = propellers(a);
  if (obs_out)
    for (std::uint32_t i = 0; i < d_.obs_dim; ++i) obs_out[i] = obs[i];
  if (actions_out)
    for (int j = 0; j < kActDim; ++j) actions_out[j] = a[j];
  return s;
}

}  // namespace otter_policy
