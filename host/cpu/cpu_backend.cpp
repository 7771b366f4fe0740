// The CPU reference backend: the method in double precision on all cores.
#include <algorithm>
#include <array>
#include <string>
#include <thread>
#include <vector>

#include "cpu/clip_reference.hpp"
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
  std::vector<glm::dquat> orientations;
  if (plan.ik->settings.orientation_weight > 0.0) clip_orientations(rp, clip, orientations);
  solve_clip(chain, plan.ik->settings, plan.ik->target_base[rp.target_of(clip)], out.hand,
             rp.demo_frame_time[rp.demo_of(clip)], rest_posture(chain), out.joints, solves, ws, {},
             ClipStart::Rest, orientations);
  store_solves(solves, out);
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

 private:
  ChunkResult run_chunk(const JobPlan& plan, ClipRange clips,
                        const OutputSelection& wanted) override {
    const RetargetPlan& rp = plan.retarget;
    const std::uint64_t chunk_first = rp.clip_first_point(clips.first);
    const std::uint64_t last = clips.first + clips.count - 1;
    const std::uint64_t points = rp.clip_first_point(last) + rp.clip_frames(last) - chunk_first;
    const std::size_t dofs = plan.ik ? plan.ik->chain.dofs.size() : 0;
    slot_ = (slot_ + 1) % kSlots;
    Slot& out = slots_[slot_];
    out.hand.resize(wanted.hand ? points * 3 : 0);
    out.joints.resize(points * dofs);
    out.ik_error.resize(plan.ik ? points : 0);
    out.ik_status.resize(plan.ik ? points : 0);
    const bool oriented = plan.ik && plan.ik->settings.orientation_weight > 0.0;
    out.ik_orientation_error.resize(oriented ? points : 0);
    // A thread start costs about as much as decoding tens of thousands of points.
    const unsigned threads = static_cast<unsigned>(
        std::clamp<std::uint64_t>(points * (plan.ik ? 64 : 1) / kPointsPerThread, 1, threads_));
    parallel_for(clips.count, threads, [&](std::uint64_t begin, std::uint64_t end) {
      IkWorkspace ws;
      ClipReference clip;
      for (std::uint64_t c = clips.first + begin; c < clips.first + end; ++c) {
        reference_clip(plan, c, ws, clip);
        const std::uint64_t at = rp.clip_first_point(c) - chunk_first;
        if (wanted.hand) {
          for (std::size_t f = 0; f < clip.hand.size(); ++f) {
            for (int k = 0; k < 3; ++k)
              out.hand[(at + f) * 3 + k] = static_cast<float>(clip.hand[f][k]);
          }
        }
        if (!plan.ik) continue;
        std::transform(clip.joints.begin(), clip.joints.end(), out.joints.begin() + at * dofs,
                       [](double v) { return static_cast<float>(v); });
        for (std::size_t f = 0; f < clip.hand.size(); ++f) {
          out.ik_error[at + f] = static_cast<float>(clip.ik_error[f]);
          out.ik_status[at + f] = static_cast<std::uint8_t>(clip.ik_status[f]);
          if (oriented) {
            out.ik_orientation_error[at + f] = static_cast<float>(clip.ik_orientation_error[f]);
          }
        }
      }
    });
    ChunkResult result;
    result.hand = out.hand;
    result.joints = out.joints;
    result.ik_error = out.ik_error;
    result.ik_status = out.ik_status;
    result.ik_orientation_error = out.ik_orientation_error;
    return result;
  }

  // The two output slots of the Backend contract, used in turn.
  struct Slot {
    std::vector<float> hand;
    std::vector<float> joints;
    std::vector<float> ik_error;
    std::vector<std::uint8_t> ik_status;
    std::vector<float> ik_orientation_error;
  };
  static constexpr std::uint32_t kSlots = 2;
  unsigned threads_;
  std::array<Slot, kSlots> slots_;
  std::uint32_t slot_ = 0;
};

}  // namespace

std::unique_ptr<Backend> make_cpu_backend(unsigned threads) {
  return std::make_unique<CpuBackend>(threads);
}

}  // namespace massreach
