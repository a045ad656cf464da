#include "otter_rl/dist.hpp"

#include <chrono>
#include <cstdlib>
#include <cstring>
#include <sstream>
#include <thread>
#include <algorithm>
#include <cerrno>

#ifdef OTTER_HAVE_GLOO
#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>
#endif

namespace otter::rl {
namespace {

long long env_int(const char* name, long long dflt) {
  const char* v = std::getenv(name);
  if (!v || !*v) return dflt;
  char* end = nullptr;
  errno = 0;
  const long long x = std::strtoll(v, &end, 10);
  if (errno != 0 || end == v || *end != '\0')
    throw DistError(std::string("environment variable ") + name + "='" + v + "' is not an integer");
  return x;
}

}  // namespace

void validate(const DistConfig& c) {
  if (c.world_size < 1) throw DistError("WORLD_SIZE must be >= 1, got " + std::to_string(c.world_size));
  if (c.rank < 0 || c.rank >= c.world_size)
    throw DistError("RANK " + std::to_string(c.rank) + " is outside [0, WORLD_SIZE = " + std::to_string(c.world_size) + ")");
  if (c.master_port < 1 || c.master_port > 65535)
    throw DistError("MASTER_PORT must be in 1..65535, got " + std::to_string(c.master_port));
  if (!(c.timeout_s > 0)) throw DistError("the distributed timeout must be > 0 s");
  if (c.master_addr.empty()) throw DistError("MASTER_ADDR is empty");
}

DistConfig dist_config_from_env() {
  DistConfig c;
  if (const char* a = std::getenv("MASTER_ADDR"); a && *a) c.master_addr = a;
  c.master_port = static_cast<int>(env_int("MASTER_PORT", c.master_port));
  c.world_size = static_cast<int>(env_int("WORLD_SIZE", c.world_size));
  c.rank = static_cast<int>(env_int("RANK", c.rank));
  c.local_rank = static_cast<int>(env_int("LOCAL_RANK", c.local_rank));
  if (const char* i = std::getenv("GLOO_SOCKET_IFNAME"); i && *i) c.ifname = i;
  if (const char* t = std::getenv("OTTER_DIST_TIMEOUT"); t && *t) {
    char* end = nullptr;
    c.timeout_s = std::strtod(t, &end);
    if (end == t || *end != '\0') throw DistError(std::string("OTTER_DIST_TIMEOUT='") + t + "' is not a number of seconds");
  }
  return c;
}

std::string broadcast_bytes(Comm& c, const std::string& bytes, int root, const char* what) {
  auto n = torch::tensor({static_cast<std::int64_t>(c.rank() == root ? bytes.size() : 0)}, torch::kInt64);
  c.broadcast(n, root, what);
  auto t = torch::empty({n.item<std::int64_t>()}, torch::kUInt8);
  if (c.rank() == root && !bytes.empty()) std::memcpy(t.data_ptr<std::uint8_t>(), bytes.data(), bytes.size());
  if (t.numel() > 0) c.broadcast(t, root, what);
  return std::string(reinterpret_cast<const char*>(t.data_ptr<std::uint8_t>()), static_cast<std::size_t>(t.numel()));
}

std::vector<std::int64_t> allgather_int(Comm& c, std::int64_t v, const char* what) {
  auto t = torch::zeros({c.size()}, torch::kInt64);
  t[c.rank()] = v;
  c.allreduce_sum(t, what);
  return std::vector<std::int64_t>(t.data_ptr<std::int64_t>(), t.data_ptr<std::int64_t>() + c.size());
}

bool any_rank(Comm& c, bool flag, const char* what) {
  auto t = torch::tensor({static_cast<std::int64_t>(flag)}, torch::kInt64);
  c.allreduce_max(t, what);
  return t.item<std::int64_t>() != 0;
}

std::vector<std::string> gather_bytes(Comm& c, const std::string& bytes, int root, const char* what) {
  // Pad to the largest size, with each rank's size in front (8 bytes).
  auto len = torch::tensor({static_cast<std::int64_t>(bytes.size())}, torch::kInt64);
  c.allreduce_max(len, what);
  const std::int64_t L = len.item<std::int64_t>() + 8;
  auto t = torch::zeros({L}, torch::kUInt8);
  const std::uint64_t n = bytes.size();
  std::memcpy(t.data_ptr<std::uint8_t>(), &n, 8);
  if (n) std::memcpy(t.data_ptr<std::uint8_t>() + 8, bytes.data(), n);
  std::vector<std::string> out;
  for (const auto& g : c.gather(t, root, what)) {
    std::uint64_t m = 0;
    std::memcpy(&m, g.data_ptr<std::uint8_t>(), 8);
    out.emplace_back(reinterpret_cast<const char*>(g.data_ptr<std::uint8_t>()) + 8, static_cast<std::size_t>(m));
  }
  return out;
}

std::uint64_t hash_tensors(const std::vector<torch::Tensor>& ts) {
  std::uint64_t h = 0xcbf29ce484222325ULL;
  for (const auto& t0 : ts) {
    const auto t = t0.contiguous();
    const auto* p = static_cast<const unsigned char*>(t.data_ptr());
    const std::size_t n = static_cast<std::size_t>(t.numel()) * t.element_size();
    for (std::size_t i = 0; i < n; ++i) h = (h ^ p[i]) * 0x100000001b3ULL;
  }
  return h;
}

#ifdef OTTER_HAVE_GLOO
namespace {

// The Gloo process group, with the TCPStore kept for fault reports: on a failed collective the
// error names the ranks that did not report the failure as well (who_is_behind).
class GlooComm final : public Comm {
 public:
  explicit GlooComm(const DistConfig& c) : cfg_(c) {
    const auto timeout = std::chrono::milliseconds(static_cast<std::int64_t>(c.timeout_s * 1000));
    c10d::TCPStoreOptions so;
    so.port = static_cast<std::uint16_t>(c.master_port);
    so.isServer = c.rank == 0;
    so.numWorkers = static_cast<std::size_t>(c.world_size);
    so.waitWorkers = true;
    so.timeout = timeout;
    try {
      store_ = c10::make_intrusive<c10d::TCPStore>(c.master_addr, so);
    } catch (const std::exception& e) {
      throw DistError("rank " + std::to_string(c.rank) + ": rendezvous at " + c.master_addr + ":" +
                      std::to_string(c.master_port) + " (TCPStore, served by rank 0) failed within " + secs() + ": " +
                      first_line(e.what()));
    }
    auto opts = c10d::ProcessGroupGloo::Options::create(timeout);
    try {
      if (!c.ifname.empty()) {
        opts->devices.push_back(c10d::ProcessGroupGloo::createDeviceForInterface(c.ifname));
      } else {
        std::string host = c.hostname;
        if (host.empty()) host = is_loopback(c.master_addr) ? c.master_addr : "";
        opts->devices.push_back(host.empty() ? c10d::ProcessGroupGloo::createDefaultDevice()
                                             : c10d::ProcessGroupGloo::createDeviceForHostname(host));
      }
      opts->threads = 1;
      pg_ = c10::make_intrusive<c10d::ProcessGroupGloo>(store_, c.rank, c.world_size, opts);
    } catch (const std::exception& e) {
      throw DistError("rank " + std::to_string(c.rank) + ": connecting the Gloo process group failed within " + secs() +
                      ": " + first_line(e.what()));
    }
  }

  int rank() const override { return cfg_.rank; }
  int size() const override { return cfg_.world_size; }
  double timeout_s() const override { return cfg_.timeout_s; }

  void allreduce_sum(torch::Tensor& t, const char* what) override { allreduce(t, c10d::ReduceOp::SUM, what); }
  void allreduce_max(torch::Tensor& t, const char* what) override { allreduce(t, c10d::ReduceOp::MAX, what); }

  void broadcast(torch::Tensor& t, int root, const char* what) override {
    std::vector<at::Tensor> v{t};
    c10d::BroadcastOptions o;
    o.rootRank = root;
    run([&] { return pg_->broadcast(v, o); }, what);
  }

  std::vector<torch::Tensor> gather(const torch::Tensor& t, int root, const char* what) override {
    std::vector<at::Tensor> in{t};
    std::vector<std::vector<at::Tensor>> out;
    if (cfg_.rank == root) {
      out.emplace_back();
      for (int r = 0; r < cfg_.world_size; ++r) out[0].push_back(torch::empty_like(t));
    }
    c10d::GatherOptions o;
    o.rootRank = root;
    run([&] { return pg_->gather(out, in, o); }, what);
    return out.empty() ? std::vector<torch::Tensor>{} : out[0];
  }

  void heartbeat(std::int64_t step) override { last_step_ = step; }

 private:
  static std::string fkey(int r) { return "otter/failed/" + std::to_string(r); }
  static bool is_loopback(const std::string& a) { return a == "localhost" || a.rfind("127.", 0) == 0; }
  static std::string first_line(const std::string& s) { return s.substr(0, s.find('\n')); }
  std::string secs() const {
    std::ostringstream os;
    os << cfg_.timeout_s << " s";
    return os.str();
  }

  void allreduce(torch::Tensor& t, c10d::ReduceOp op, const char* what) {
    std::vector<at::Tensor> v{t};
    c10d::AllreduceOptions o;
    o.reduceOp = op;
    run([&] { return pg_->allreduce(v, o); }, what);
  }

  template <class F>
  void run(F&& start, const char* what) {
    try {
      auto work = start();
      work->wait();
    } catch (const std::exception& e) {
      throw DistError("rank " + std::to_string(cfg_.rank) + ": collective '" + what + "' failed (timeout " + secs() +
                      "): " + first_line(e.what()) + "; " + who_is_behind());
    }
  }

  // Which ranks failed to report the failure too: the survivors of a collective that broke all
  // mark themselves in the store and wait a few seconds for each other; a rank that died or hangs
  // never marks itself. Rank 0 serves the store, so it waits a little longer than the others.
  std::string who_is_behind() {
    using clock = std::chrono::steady_clock;
    const double window = std::min(5.0, cfg_.timeout_s);
    std::vector<int> missing;
    try {
      store_->setTimeout(std::chrono::milliseconds(2000));
      const std::string one = "1";
      store_->set(fkey(cfg_.rank), std::vector<std::uint8_t>(one.begin(), one.end()));
      const auto t0 = clock::now();
      while (true) {
        missing.clear();
        for (int r = 0; r < cfg_.world_size; ++r)
          if (r != cfg_.rank && !store_->check({fkey(r)})) missing.push_back(r);
        const double el = std::chrono::duration<double>(clock::now() - t0).count();
        if (missing.empty() || el > window) break;
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
      }
      if (cfg_.rank == 0) std::this_thread::sleep_for(std::chrono::milliseconds(1500));  // keep the store up
    } catch (const std::exception&) {
      if (cfg_.rank != 0) return "rank 0 (which serves the rendezvous store) is unreachable: rank 0 died or hangs";
      return "the rendezvous store did not answer";
    }
    std::ostringstream os;
    if (missing.empty()) {
      os << "every rank saw the failure (at iteration " << last_step_ << " here)";
      return os.str();
    }
    os << (missing.size() == 1 ? "rank " : "ranks ");
    for (std::size_t i = 0; i < missing.size(); ++i) os << (i ? ", " : "") << missing[i];
    os << (missing.size() == 1 ? " is" : " are") << " not responding (died or hangs; this rank was at iteration "
       << last_step_ << ")";
    return os.str();
  }

  DistConfig cfg_;
  c10::intrusive_ptr<c10d::TCPStore> store_;
  c10::intrusive_ptr<c10d::ProcessGroupGloo> pg_;
  std::int64_t last_step_ = -1;
};

}  // namespace

bool comm_available() { return true; }

std::unique_ptr<Comm> make_comm(const DistConfig& c) {
  validate(c);
  return std::make_unique<GlooComm>(c);
}
#else
bool comm_available() { return false; }

std::unique_ptr<Comm> make_comm(const DistConfig& c) {
  validate(c);
  throw DistError("this build has no distributed training: Gloo was not found at configure time "
                  "(apt-get install -y libgloo-dev, then reconfigure with -DOTTER_DIST=ON)");
}
#endif

}  // namespace otter::rl
