#pragma once
// Single-owner Vulkan resources on top of vk::raii: a pooled buffer arena, a compute pipeline made
// from embedded SPIR-V, and a command buffer with fence and timestamps.
#include <cstddef>
#include <cstdint>
#include <optional>
#include <span>
#include <utility>
#include <vector>

#include "vk/context.hpp"

namespace massreach::vkx {

// What the host does with an arena's buffers; it picks the memory type.
enum class MemoryUse {
  Upload,    // host writes, device reads: HOST_VISIBLE (+ COHERENT preferred)
  Readback,  // device writes, host reads: HOST_VISIBLE | HOST_COHERENT | HOST_CACHED preferred
  // Only the device reads and writes it (the host fills and reads it through copies to and from
  // Upload and Readback arenas): DEVICE_LOCAL, not mapped even where the host could map it.
  DeviceLocal,
};

// Bytes charged to a context's memory bookkeeping, released when this goes.
class MemoryCharge {
 public:
  MemoryCharge() = default;
  MemoryCharge(const Context& context, vk::DeviceSize bytes) : context_(&context), bytes_(bytes) {
    context.charge(bytes);
  }
  MemoryCharge(MemoryCharge&& other) noexcept
      : context_(std::exchange(other.context_, nullptr)), bytes_(other.bytes_) {}
  MemoryCharge& operator=(MemoryCharge&& other) noexcept {
    std::swap(context_, other.context_);
    std::swap(bytes_, other.bytes_);
    return *this;
  }
  ~MemoryCharge() {
    if (context_ != nullptr) context_->release(bytes_);
  }

 private:
  const Context* context_ = nullptr;
  vk::DeviceSize bytes_ = 0;
};

// Several storage buffers in one VkDeviceMemory allocation, persistently mapped. An allocation
// that does not fit (driver out of memory, or over the memory limit) throws DeviceOutOfMemory.
class BufferArena {
 public:
  BufferArena(const Context& context, std::span<const vk::DeviceSize> sizes, MemoryUse use);
  BufferArena(BufferArena&&) = default;
  BufferArena& operator=(BufferArena&&) = default;

  std::size_t count() const { return buffers_.size(); }
  vk::Buffer buffer(std::size_t i) const { return *buffers_[i]; }
  vk::DeviceSize size(std::size_t i) const { return sizes_[i]; }
  // Host-visible arenas only (Upload, Readback).
  std::byte* mapped(std::size_t i) const { return base_ + offsets_[i]; }
  // Make host writes visible to the device / device writes visible to the host; no-ops on
  // coherent memory and on DeviceLocal arenas.
  void flush() const;
  void invalidate() const;

 private:
  MemoryCharge charge_;
  vk::raii::DeviceMemory memory_{nullptr};  // declared before the buffers so they go first
  std::vector<vk::raii::Buffer> buffers_;
  std::vector<vk::DeviceSize> sizes_;
  std::vector<vk::DeviceSize> offsets_;
  const vk::raii::Device* device_ = nullptr;
  std::byte* base_ = nullptr;
  bool coherent_ = true;
};

// A compute pipeline from embedded SPIR-V: `bindings` storage buffers in set 0, `push_bytes` of
// push constants, work-group size as specialization constant 0 (local_size_x_id = 0) and
// `constants` as the 32-bit specialization constants 1, 2, ...
class ComputePipeline {
 public:
  ComputePipeline(const Context& context, std::span<const std::uint32_t> spirv,
                  std::uint32_t bindings, std::uint32_t push_bytes, std::uint32_t local_size_x,
                  std::span<const std::uint32_t> constants = {});

  vk::Pipeline pipeline() const { return *pipeline_; }
  vk::PipelineLayout layout() const { return *layout_; }
  vk::DescriptorSetLayout set_layout() const { return *set_layout_; }
  std::uint32_t bindings() const { return bindings_; }
  std::uint32_t local_size_x() const { return local_size_x_; }

 private:
  vk::raii::DescriptorSetLayout set_layout_{nullptr};
  vk::raii::PipelineLayout layout_{nullptr};
  vk::raii::Pipeline pipeline_{nullptr};
  std::uint32_t bindings_ = 0;
  std::uint32_t local_size_x_ = 0;
};

// A descriptor pool with `sets` sets of one pipeline's layout.
class DescriptorSets {
 public:
  DescriptorSets(const Context& context, const ComputePipeline& pipeline, std::uint32_t sets);
  vk::DescriptorSet set(std::size_t i) const { return *sets_[i]; }
  // Points set `i`'s bindings 0.. at `buffers`, whole ranges.
  void write(std::size_t i, std::span<const vk::Buffer> buffers) const;

 private:
  const vk::raii::Device* device_;
  vk::raii::DescriptorPool pool_{nullptr};
  std::vector<vk::raii::DescriptorSet> sets_;
};

// One command buffer recorded and submitted at a time, a fence to wait on, and a pair of
// timestamps around the work when the queue supports them.
class Submission {
 public:
  explicit Submission(const Context& context);

  // Resets and begins the command buffer, writing the first timestamp.
  const vk::raii::CommandBuffer& begin();
  // Writes the second timestamp, submits, waits for the fence and reads the GPU time.
  void submit_and_wait();
  // Test-only: when set and returning true, the next submission fails as a lost device would.
  using FaultHook = bool (*)();
  static void set_fault_hook_for_testing(FaultHook hook);
  // Seconds between the two timestamps of the last submission; nullopt without timestamps.
  std::optional<double> gpu_seconds() const { return gpu_seconds_; }

 private:
  const Context* context_;
  vk::raii::CommandPool pool_{nullptr};
  vk::raii::CommandBuffer command_{nullptr};
  vk::raii::Fence fence_{nullptr};
  std::optional<vk::raii::QueryPool> timestamps_;
  std::optional<double> gpu_seconds_;
};

// Makes compute writes of one dispatch visible to the reads of the next (or to the host).
void compute_barrier(const vk::raii::CommandBuffer& command, vk::PipelineStageFlags dst_stage,
                     vk::AccessFlags dst_access);

}  // namespace massreach::vkx
