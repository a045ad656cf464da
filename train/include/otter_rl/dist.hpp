// Data-parallel training across processes and machines (DD-PPO style) over torch.distributed's
// c10d: a TCPStore for the rendezvous and ProcessGroupGloo for CPU collectives.
//
// Each rank steps its own N envs (envs rank*N .. (rank+1)*N-1 of one big env, see
// DockingEnv::set_env_index_offset) and computes gradients on its own samples; the Trainer
// combines what must be global with the collectives of Comm (trainer.cpp, "Distributed"). Comm is
// an interface so that otter_rl itself does not need Gloo: make_comm() exists in every build and
// throws DistError when the build has no Gloo (OTTER_HAVE_GLOO, CMake option OTTER_DIST).
#pragma once

#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include <torch/torch.h>

namespace otter::rl {

// A failed or timed-out collective, a peer that is gone, or ranks that disagree; what() names
// the rank(s) where it can.
struct DistError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// The job, as torchrun describes it (MASTER_ADDR, MASTER_PORT, WORLD_SIZE, RANK, LOCAL_RANK).
struct DistConfig {
  std::string master_addr = "127.0.0.1";
  int master_port = 29500;
  int world_size = 1;
  int rank = 0;
  int local_rank = 0;
  double timeout_s = 60;  // rendezvous and every collective (OTTER_DIST_TIMEOUT, --dist-timeout)
  std::string ifname;     // network interface for Gloo (GLOO_SOCKET_IFNAME); empty: by hostname
  std::string hostname;   // address this rank binds Gloo to when ifname is empty (default: master_addr
                          // if it is a loopback address, else this host's name)
  bool enabled() const { return world_size > 1; }
};

// Reads MASTER_ADDR, MASTER_PORT, WORLD_SIZE, RANK, LOCAL_RANK, GLOO_SOCKET_IFNAME and
// OTTER_DIST_TIMEOUT (seconds) over the defaults above. Throws DistError on a malformed value or
// RANK outside [0, WORLD_SIZE).
DistConfig dist_config_from_env();
// Throws DistError unless the values are usable (world_size >= 1, 0 <= rank < world_size, port
// in 1..65535, timeout > 0).
void validate(const DistConfig& c);

// Collectives of one job. All ranks must call the same collectives in the same order with
// tensors of the same shape and dtype (contiguous CPU tensors). Every call waits at most the
// job's timeout and throws DistError otherwise.
class Comm {
 public:
  virtual ~Comm() = default;
  virtual int rank() const = 0;
  virtual int size() const = 0;
  virtual double timeout_s() const = 0;
  // In place: t = sum over ranks (float32, float64, int64, uint8).
  virtual void allreduce_sum(torch::Tensor& t, const char* what) = 0;
  // In place: t = elementwise max over ranks.
  virtual void allreduce_max(torch::Tensor& t, const char* what) = 0;
  // In place: t = root's t.
  virtual void broadcast(torch::Tensor& t, int root, const char* what) = 0;
  // Every rank's t (same shape and dtype on all) on root, in rank order; empty on the others.
  virtual std::vector<torch::Tensor> gather(const torch::Tensor& t, int root, const char* what) = 0;
  // Progress marker for fault reports (the iteration this rank is in; local, no communication).
  virtual void heartbeat(std::int64_t step) = 0;
};

// Connects to the job (TCPStore on master_addr:master_port, served by rank 0) and builds the Gloo
// process group. Throws DistError (no Gloo in this build, the rendezvous timed out, ...).
std::unique_ptr<Comm> make_comm(const DistConfig& c);
bool comm_available();  // this build has Gloo

// Helpers on any Comm.
// root's bytes on every rank.
std::string broadcast_bytes(Comm& c, const std::string& bytes, int root, const char* what);
// Every rank's bytes (sizes may differ) on root, in rank order; empty on the others.
std::vector<std::string> gather_bytes(Comm& c, const std::string& bytes, int root, const char* what);
// One int64 from every rank, on every rank.
std::vector<std::int64_t> allgather_int(Comm& c, std::int64_t v, const char* what);
// true on every rank if `flag` is true on any rank.
bool any_rank(Comm& c, bool flag, const char* what);

// FNV-1a-64 of the bytes of contiguous tensors (the parameter check at checkpoints).
std::uint64_t hash_tensors(const std::vector<torch::Tensor>& ts);

}  // namespace otter::rl
