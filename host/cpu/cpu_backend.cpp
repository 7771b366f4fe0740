// The CPU reference backend: the method in double precision on all cores.
#include <algorithm>
#include <string>
#include <thread>
#include <vector>

#include "cpu/parallel.hpp"
#include "massreach/backend.hpp"

namespace massreach {

namespace {

// Bounded memory: one chunk of output at a time, whatever the job size.
constexpr std::uint64_t kCpuChunkPoints = std::uint64_t{1} << 22;

class CpuBackend final : public Backend {
 public:
  explicit CpuBackend(unsigned threads) : threads_(resolve_thread_count(threads)) {}

  std::string name() const override { return "cpu"; }
  std::string device_name() const override {
    return "CPU reference (double, " + std::to_string(threads_) + " threads)";
  }
  std::uint64_t max_chunk_points(const JobPlan&) const override { return kCpuChunkPoints; }

  ChunkResult run(const JobPlan& plan, ClipRange clips) override {
    const RetargetPlan& rp = plan.retarget;
    const std::uint64_t chunk_first = rp.clip_first_point(clips.first);
    const std::uint64_t last = clips.first + clips.count - 1;
    const std::uint64_t points = rp.clip_first_point(last) + rp.clip_frames(last) - chunk_first;
    hand_.resize(points * 3);
    parallel_for(clips.count, threads_, [&](std::uint64_t begin, std::uint64_t end) {
      for (std::uint64_t c = clips.first + begin; c < clips.first + end; ++c) {
        const Frame& frame = rp.target_frames[rp.target_of(c)];
        const std::uint64_t local = rp.demo_first_point[rp.demo_of(c)];
        float* out = hand_.data() + (rp.clip_first_point(c) - chunk_first) * 3;
        for (std::uint32_t f = 0; f < rp.clip_frames(c); ++f) {
          const glm::dvec3 p = decode(frame, rp.local_points[local + f]);
          out[3 * f + 0] = static_cast<float>(p.x);
          out[3 * f + 1] = static_cast<float>(p.y);
          out[3 * f + 2] = static_cast<float>(p.z);
        }
      }
    });
    ChunkResult result;
    result.hand = hand_;
    return result;
  }

 private:
  unsigned threads_;
  std::vector<float> hand_;
};

}  // namespace

std::unique_ptr<Backend> make_cpu_backend(unsigned threads) {
  return std::make_unique<CpuBackend>(threads);
}

}  // namespace massreach
