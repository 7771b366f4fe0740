// The CPU reference backend: the method in double precision on all cores.
#include <algorithm>
#include <string>
#include <thread>
#include <vector>

#include "cpu/parallel.hpp"
#include "massreach/backend.hpp"

namespace massreach {

void reference_clip(const JobPlan& plan, std::uint64_t clip, IkWorkspace& ws, ClipReference& out) {
  const RetargetPlan& rp = plan.retarget;
  const Frame& frame = rp.target_frames[rp.target_of(clip)];
  const std::uint64_t local = rp.demo_first_point[rp.demo_of(clip)];
  const std::uint32_t frames = rp.clip_frames(clip);
  out.hand.resize(frames);
  for (std::uint32_t f = 0; f < frames; ++f)
    out.hand[f] = decode(frame, rp.local_points[local + f]);
  if (!plan.ik) return;

  const ChainModel& chain = plan.ik->chain;
  const std::size_t dofs = chain.dofs.size();
  out.joints.resize(std::size_t{frames} * dofs);
  std::vector<FrameSolve> solves(frames);
  solve_clip(chain, plan.ik->settings, plan.ik->target_base[rp.target_of(clip)], out.hand,
             rp.demo_frame_time[rp.demo_of(clip)], rest_posture(chain), out.joints, solves, ws);
  out.ik_error.resize(frames);
  out.ik_status.resize(frames);
  out.ik_iterations.resize(frames);
  for (std::uint32_t f = 0; f < frames; ++f) {
    out.ik_error[f] = solves[f].error;
    out.ik_status[f] = solves[f].status;
    out.ik_iterations[f] = solves[f].iterations;
  }
}

namespace {

// Bounded memory: one chunk of output at a time, whatever the job size.
constexpr std::uint64_t kCpuChunkPoints = std::uint64_t{1} << 22;
// Below this many points (decode only; IK frames weigh 64 points) a chunk runs on fewer threads.
constexpr std::uint64_t kPointsPerThread = 32768;

class CpuBackend final : public Backend {
 public:
  explicit CpuBackend(unsigned threads) : threads_(resolve_thread_count(threads)) {}

  std::string name() const override { return "cpu"; }
  // No thread count: it lands in clips.json, and results are byte-identical whatever it is.
  std::string device_name() const override { return "CPU reference (double)"; }
  std::uint64_t max_chunk_points(const JobPlan&) const override { return kCpuChunkPoints; }

  ChunkResult run(const JobPlan& plan, ClipRange clips) override {
    const RetargetPlan& rp = plan.retarget;
    const std::uint64_t chunk_first = rp.clip_first_point(clips.first);
    const std::uint64_t last = clips.first + clips.count - 1;
    const std::uint64_t points = rp.clip_first_point(last) + rp.clip_frames(last) - chunk_first;
    const std::size_t dofs = plan.ik ? plan.ik->chain.dofs.size() : 0;
    hand_.resize(points * 3);
    joints_.resize(points * dofs);
    ik_error_.resize(plan.ik ? points : 0);
    ik_status_.resize(plan.ik ? points : 0);
    // A thread start costs about as much as decoding tens of thousands of points.
    const unsigned threads = static_cast<unsigned>(
        std::clamp<std::uint64_t>(points * (plan.ik ? 64 : 1) / kPointsPerThread, 1, threads_));
    parallel_for(clips.count, threads, [&](std::uint64_t begin, std::uint64_t end) {
      IkWorkspace ws;
      ClipReference clip;
      for (std::uint64_t c = clips.first + begin; c < clips.first + end; ++c) {
        reference_clip(plan, c, ws, clip);
        const std::uint64_t at = rp.clip_first_point(c) - chunk_first;
        for (std::size_t f = 0; f < clip.hand.size(); ++f) {
          for (int k = 0; k < 3; ++k) hand_[(at + f) * 3 + k] = static_cast<float>(clip.hand[f][k]);
        }
        if (!plan.ik) continue;
        std::transform(clip.joints.begin(), clip.joints.end(), joints_.begin() + at * dofs,
                       [](double v) { return static_cast<float>(v); });
        for (std::size_t f = 0; f < clip.hand.size(); ++f) {
          ik_error_[at + f] = static_cast<float>(clip.ik_error[f]);
          ik_status_[at + f] = static_cast<std::uint8_t>(clip.ik_status[f]);
        }
      }
    });
    ChunkResult result;
    result.hand = hand_;
    result.joints = joints_;
    result.ik_error = ik_error_;
    result.ik_status = ik_status_;
    return result;
  }

 private:
  unsigned threads_;
  std::vector<float> hand_;
  std::vector<float> joints_;
  std::vector<float> ik_error_;
  std::vector<std::uint8_t> ik_status_;
};

}  // namespace

std::unique_ptr<Backend> make_cpu_backend(unsigned threads) {
  return std::make_unique<CpuBackend>(threads);
}

}  // namespace massreach
