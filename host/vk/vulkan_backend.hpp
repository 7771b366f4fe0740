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
