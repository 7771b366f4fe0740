#pragma once
// The Vulkan compute backend. This header pulls in no Vulkan headers: the loader is opened at run
// time, so code that only names these types builds and runs on machines without Vulkan.
#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "massreach/backend.hpp"
#include "massreach/error.hpp"

namespace massreach {

// No loader, no instance, or no device at all: callers may fall back to the CPU backend.
class VulkanUnavailable : public Error {
 public:
  using Error::Error;
};

// A Vulkan call failed: which call, the VkResult it returned and where in massreach.
class VulkanError : public Error {
 public:
  VulkanError(std::string call, std::string result, std::string place)
      : Error(call + " failed: " + result + " (at " + place + ")"),
        call_(std::move(call)),
        result_(std::move(result)),
        place_(std::move(place)) {}
  const std::string& call() const { return call_; }
  const std::string& result() const { return result_; }
  const std::string& place() const { return place_; }

 private:
  std::string call_;
  std::string result_;
  std::string place_;
};

// An allocation did not fit: the driver ran out of memory, or VulkanOptions::memory_limit would
// be exceeded. The backend shrinks its chunks and retries before it lets this out.
class DeviceOutOfMemory : public VulkanError {
 public:
  using VulkanError::VulkanError;
};

struct VulkanOptions {
  // Device override: an index, or a case-insensitive substring of the name. Empty: the
  // environment variable MASSREACH_DEVICE, and without it the ranking picks.
  std::string device;
  // Validation layer and a message counter; also on with MASSREACH_VALIDATION=1.
  bool validation = false;
  // A lower cap on points per chunk (0: device limits and the memory budget decide). Tests use it
  // to force many chunks.
  std::uint64_t max_chunk_points = 0;
  // Invocations per work-group (0: chosen for the device). For benchmarks.
  std::uint32_t work_group_size = 0;
  // The most bytes of Vulkan memory the backend may allocate (0: no cap beyond the device's own).
  // Chunks shrink until the outputs fit beside the inputs.
  std::uint64_t memory_limit = 0;
  // The IK kernel's lanes take further clips from the chunk's queue while their subgroup's loop
  // passes stay below this (0: 32768, half of lavapipe's limit of 65535 loop passes per
  // invocation, the other half left to the clips in hand). Tests use 2: every lane takes one.
  std::uint32_t ik_take_below = 0;
  // A chunk with a clip longer than ik_long_clip_frames on a CPU device, or whose clip lavapipe's
  // loop limit cut short, is solved by a kernel that suspends a clip between two frames once its
  // subgroup's loop passes reach this, and further dispatches resume it where it stopped, with the
  // same results (0: as many as leave room below lavapipe's 65535 for the frames in hand, from
  // the chain's DOFs and max_iterations). So clips of any length solve on lavapipe. Set (tests use
  // small values), every chunk starts with that kernel.
  std::uint32_t ik_suspend_after = 0;
  // On a CPU device, a chunk with a clip longer than this many frames starts with the suspending
  // kernel instead of being cut short first (0: 4096). Tests set it high to check the fallback.
  std::uint32_t ik_long_clip_frames = 0;
  // For IK jobs: on a CPU with AVX-512, lavapipe is asked to compile for 512-bit vectors
  // (LP_NATIVE_VECTOR_WIDTH=512; 16-lane subgroups) instead of its default 256, unless the
  // environment sets LP_NATIVE_VECTOR_WIDTH. lavapipe reads it once per process, so it takes
  // effect only if this process made no Vulkan instance before. Measured (bench_ik,
  // bench_retarget; README): the IK kernel 1.1-1.4x faster, the retarget kernel 0.8x; the same
  // bytes either way. Other drivers ignore it.
  bool wide_lavapipe_vectors = false;
  // Where the kernels' inputs and outputs live. Auto: on a device with memory the host cannot map
  // (a discrete GPU's own), in that memory, the inputs filled once per plan and each chunk's
  // outputs read back through copies to and from host-visible staging buffers; elsewhere
  // (lavapipe, integrated GPUs) in host-visible memory, which the kernels read and write in
  // place. Auto is overridden by the environment variable MASSREACH_VULKAN_BUFFERS
  // (device-local or host-visible), to compare the two on a device. The results are the same
  // bytes either way; tests force each on lavapipe.
  enum class Buffers { Auto, HostVisible, DeviceLocal };
  Buffers buffers = Buffers::Auto;
};

// One physical device as `massreach devices` shows it.
struct DeviceInfo {
  std::uint32_t index = 0;
  std::string name;
  std::string type;  // "discrete GPU", "integrated GPU", "virtual GPU", "CPU", "other"
  std::string driver_name;
  std::string driver_info;
  std::string api_version;  // "1.3.239"
  std::uint64_t max_storage_buffer_range = 0;
  std::array<std::uint32_t, 3> max_compute_work_group_count{};
  std::array<std::uint32_t, 3> max_compute_work_group_size{};
  std::uint32_t max_compute_work_group_invocations = 0;
  std::uint32_t subgroup_size = 0;
  bool shader_float64 = false;
  bool chosen = false;
  std::string reason;  // "chosen: ..." or "passed over: ..."
};

// Throws VulkanUnavailable when Vulkan cannot be used at all, Error when the override matches no
// device (the message lists them), VulkanError when a call fails.
std::unique_ptr<Backend> make_vulkan_backend(const VulkanOptions& options = {});

// Every device with its limits, which one the options choose and why each other was passed over.
// Throws as make_vulkan_backend does.
std::vector<DeviceInfo> list_vulkan_devices(const VulkanOptions& options = {});

// A human-readable listing of list_vulkan_devices(), one block per device.
std::string format_devices(const std::vector<DeviceInfo>& devices);

// Validation warnings and errors reported in this process so far (all contexts together).
std::uint64_t vulkan_validation_messages();

}  // namespace massreach
