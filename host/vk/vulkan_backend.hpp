#pragma once
// The Vulkan backend as a class, for code that needs more than the Backend interface (benchmarks
// read the GPU time, tests the validation state). Includes no Vulkan headers.
#include <cstdint>
#include <memory>
#include <optional>
#include <string>

#include "massreach/backend.hpp"
#include "massreach/vulkan.hpp"

namespace massreach {

// What the repairs of the last run() did (repair_on_gpu; README "Repairs"), all zero without
// them: the clips with a frame the forward pass missed, the rounds of GPU jobs, the anchors solved
// from rest within the limits and how many converged, the missed frames the reach map ruled out as
// anchors (unsolved; repair::Cursor), the splices kept, the frames the stretches
// solved, and the kernel's iterations, GPU seconds and wall seconds (the host's parts included)
// that the repairs took.
struct RepairProfile {
  std::uint64_t clips = 0;
  std::uint64_t rounds = 0;
  std::uint64_t anchors = 0;
  std::uint64_t anchors_converged = 0;
  std::uint64_t anchors_ruled_out = 0;
  std::uint64_t splices_kept = 0;
  std::uint64_t stretch_frames = 0;
  std::uint64_t iterations = 0;
  double gpu_seconds = 0.0;
  double seconds = 0.0;

  // Adds up the repairs of several runs (a job's chunks).
  RepairProfile& operator+=(const RepairProfile& other) {
    clips += other.clips;
    rounds += other.rounds;
    anchors += other.anchors;
    anchors_converged += other.anchors_converged;
    anchors_ruled_out += other.anchors_ruled_out;
    splices_kept += other.splices_kept;
    stretch_frames += other.stretch_frames;
    iterations += other.iterations;
    gpu_seconds += other.gpu_seconds;
    seconds += other.seconds;
    return *this;
  }
};

class VulkanBackend final : public Backend {
 public:
  explicit VulkanBackend(const VulkanOptions& options);
  ~VulkanBackend() override;
  VulkanBackend(const VulkanBackend&) = delete;
  VulkanBackend& operator=(const VulkanBackend&) = delete;

  std::string name() const override { return "vulkan"; }
  std::string device_name() const override;
  std::uint64_t max_chunk_points(const JobPlan& plan) const override;
  // GPU time of the last run() from timestamps, in seconds; nullopt when the queue has none or
  // the chunk was empty.
  std::optional<double> last_gpu_seconds() const;
  // The IK kernel's descent iterations in the last run(), every start's and its repairs' anchors'
  // and stretches' included (the reference's FrameSolve::iterations, summed, without repairs).
  std::uint64_t last_ik_iterations() const;
  // The last run()'s repairs; their iterations and GPU seconds are also in the two above.
  const RepairProfile& last_repair_profile() const;
  const DeviceInfo& device_info() const;
  bool validation_enabled() const;
  std::uint32_t work_group_size() const;
  // Whether the inputs and outputs are in device-local memory, with staging copies
  // (VulkanOptions::buffers).
  bool device_local_buffers() const;
  // The bytes of device memory allocated now, the repairs' own backend's included: at most
  // VulkanOptions::memory_limit where one is set.
  std::uint64_t memory_in_use() const;

 private:
  // Synchronous: returns once the chunk is computed. With IK the retarget and IK passes run in
  // one submission (the IK pass alone when the hand is not wanted). The views point into mapped
  // device memory, or into its host-visible copy with device-local buffers (statuses into a host
  // copy narrowed to uint8), and stay valid until the next run().
  ChunkResult run_chunk(const JobPlan& plan, ClipRange clips,
                        const OutputSelection& wanted) override;

  struct Impl;
  // The repairs' own backend, on the same device and kernels (Impl makes it).
  explicit VulkanBackend(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace massreach
