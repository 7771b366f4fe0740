#include "vk/vulkan_backend.hpp"

#include <algorithm>
#include <array>
#include <cstring>

#include "layout.h"
#include "retarget.spv.h"
#include "vk/context.hpp"
#include "vk/resources.hpp"

namespace massreach {

namespace {

// Each output buffer stays within this, so memory is bounded for any job size.
constexpr vk::DeviceSize kOutputBudgetBytes = 64ull << 20;
constexpr vk::DeviceSize kHandBytesPerPoint = 3 * sizeof(float);
// Two chunk slots used alternately, so a caller may write chunk k out while k+1 is computed.
constexpr std::uint32_t kSlots = 2;
constexpr std::uint32_t kPreferredGpuWorkGroupSize = 64;

enum RetargetBinding : std::uint32_t { kDemoPoints, kTargetFrames, kClips, kHand, kBindingCount };

std::uint32_t checked_u32(std::uint64_t value, const char* what) {
  if (value > UINT32_MAX) throw Error(std::string(what) + " exceeds 2^32 - 1 on the GPU path");
  return static_cast<std::uint32_t>(value);
}

// On lavapipe every lane's buffer access is a scalar load or store in a loop over the subgroup, so
// a work-group of one subgroup wastes least (measured: 8 is about 1.4x faster than 64 there). GPUs
// want several subgroups per group.
std::uint32_t pick_work_group_size(const vkx::Context& context, const VulkanOptions& options) {
  const auto& limits = context.properties().limits;
  const DeviceInfo& info = context.info();
  const std::uint32_t wanted = options.work_group_size > 0 ? options.work_group_size
                               : info.type == "CPU"        ? std::max(info.subgroup_size, 1u)
                                                           : kPreferredGpuWorkGroupSize;
  return std::min(
      {wanted, limits.maxComputeWorkGroupSize[0], limits.maxComputeWorkGroupInvocations});
}

gpu::vec4 to_vec4(const glm::dvec3& v) {
  return {static_cast<float>(v.x), static_cast<float>(v.y), static_cast<float>(v.z), 0.0f};
}

}  // namespace

struct VulkanBackend::Impl {
  explicit Impl(const VulkanOptions& o)
      : options(o),
        context(o),
        retarget(context, retarget_spv, kBindingCount, sizeof(gpu::RetargetPush),
                 pick_work_group_size(context, o)),
        retarget_sets(context, retarget, kSlots),
        submission(context) {}

  // The plan's demo points and target frames, uploaded once per plan.
  struct Inputs {
    const JobPlan* plan = nullptr;
    std::size_t points = 0;
    std::size_t frames = 0;
    vkx::BufferArena arena;
  };
  // Per-slot clip tables and outputs, grown on demand up to the chunk limit.
  struct Chunks {
    std::uint64_t clip_capacity = 0;
    std::uint64_t point_capacity = 0;
    vkx::BufferArena clips;  // kSlots buffers of ClipGpu
    vkx::BufferArena hand;   // kSlots buffers of 3 floats per point
  };

  void upload(const JobPlan& job) {
    const RetargetPlan& plan = job.retarget;
    if (inputs && inputs->plan == &job && inputs->points == plan.local_points.size() &&
        inputs->frames == plan.target_frames.size()) {
      return;
    }
    const vk::DeviceSize limit = context.properties().limits.maxStorageBufferRange;
    const std::array<vk::DeviceSize, 2> sizes{
        plan.local_points.size() * sizeof(gpu::vec4),
        plan.target_frames.size() * sizeof(gpu::TargetFrameGpu)};
    if (sizes[0] > limit || sizes[1] > limit) {
      throw Error(
          "the job's demo points or target frames exceed the device's maxStorageBufferRange (" +
          std::to_string(limit) + " bytes)");
    }
    checked_u32(plan.local_points.size(), "the number of demo points");
    checked_u32(plan.target_frames.size(), "the number of targets");
    inputs.reset();  // free the old plan's memory before allocating the new one's
    inputs = Inputs{&job, plan.local_points.size(), plan.target_frames.size(),
                    vkx::BufferArena(context, sizes, vkx::MemoryUse::Upload)};
    auto* points = reinterpret_cast<gpu::vec4*>(inputs->arena.mapped(kDemoPoints));
    for (std::size_t i = 0; i < plan.local_points.size(); ++i)
      points[i] = to_vec4(plan.local_points[i]);
    auto* frames = reinterpret_cast<gpu::TargetFrameGpu*>(inputs->arena.mapped(kTargetFrames));
    for (std::size_t t = 0; t < plan.target_frames.size(); ++t) {
      const Frame& f = plan.target_frames[t];
      // The distance is folded into the axes in double, before the cast to float.
      frames[t] = {to_vec4(f.origin), to_vec4(f.basis[0] * f.scale), to_vec4(f.basis[1] * f.scale),
                   to_vec4(f.basis[2] * f.scale)};
    }
    inputs->arena.flush();
  }

  void reserve(std::uint64_t clip_count, std::uint64_t point_count) {
    if (chunks && chunks->clip_capacity >= clip_count && chunks->point_capacity >= point_count)
      return;
    // Grow geometrically so a job with growing chunks reallocates only a few times.
    const std::uint64_t clip_cap =
        std::max({clip_count, chunks ? 2 * chunks->clip_capacity : 0, std::uint64_t{256}});
    const std::uint64_t point_cap = std::min(
        std::max({point_count, chunks ? 2 * chunks->point_capacity : 0, std::uint64_t{4096}}),
        chunk_limit());
    const vk::DeviceSize limit = context.properties().limits.maxStorageBufferRange;
    const vk::DeviceSize clip_bytes = std::min(clip_cap * sizeof(gpu::ClipGpu), limit);
    const std::array<vk::DeviceSize, kSlots> clip_sizes{clip_bytes, clip_bytes};
    const std::array<vk::DeviceSize, kSlots> hand_sizes{point_cap * kHandBytesPerPoint,
                                                        point_cap * kHandBytesPerPoint};
    chunks.reset();
    chunks = Chunks{clip_bytes / sizeof(gpu::ClipGpu), point_cap,
                    vkx::BufferArena(context, clip_sizes, vkx::MemoryUse::Upload),
                    vkx::BufferArena(context, hand_sizes, vkx::MemoryUse::Readback)};
    if (chunks->clip_capacity < clip_count) {
      throw Error("a chunk of " + std::to_string(clip_count) +
                  " clips exceeds the device's maxStorageBufferRange for the clip table");
    }
  }

  // Each work-group costs a fixed launch on CPU devices (lavapipe runs one per thread task), so
  // there a group takes thousands of points; GPUs want many small groups to fill their cores.
  std::uint64_t points_per_group() const { return context.info().type == "CPU" ? 8192 : 256; }

  std::uint64_t chunk_limit() const {
    const vk::DeviceSize bytes = std::min<vk::DeviceSize>(
        context.properties().limits.maxStorageBufferRange, kOutputBudgetBytes);
    const std::uint64_t points = bytes / kHandBytesPerPoint;
    return options.max_chunk_points > 0 ? std::min(points, options.max_chunk_points) : points;
  }

  ChunkResult run(const JobPlan& job, ClipRange range) {
    const RetargetPlan& plan = job.retarget;
    if (range.first > plan.clip_count() || range.count > plan.clip_count() - range.first) {
      throw Error("clip range [" + std::to_string(range.first) + ", +" +
                  std::to_string(range.count) + ") is outside the job's " +
                  std::to_string(plan.clip_count()) + " clips");
    }
    gpu_seconds.reset();
    if (range.count == 0) return {};
    const std::uint64_t last = range.first + range.count - 1;
    const std::uint64_t base = plan.clip_first_point(range.first);
    const std::uint64_t points = plan.clip_first_point(last) + plan.clip_frames(last) - base;
    if (points > chunk_limit()) {
      throw Error("a chunk of " + std::to_string(points) + " points exceeds max_chunk_points " +
                  std::to_string(chunk_limit()));
    }
    upload(job);
    reserve(range.count, points);
    slot = (slot + 1) % kSlots;

    auto* table = reinterpret_cast<gpu::ClipGpu*>(chunks->clips.mapped(slot));
    for (std::uint64_t k = 0; k < range.count; ++k) {
      const std::uint64_t clip = range.first + k;
      table[k] = {static_cast<std::uint32_t>(plan.demo_first_point[plan.demo_of(clip)]),
                  plan.clip_frames(clip), static_cast<std::uint32_t>(plan.target_of(clip)),
                  static_cast<std::uint32_t>(plan.clip_first_point(clip) - base)};
    }
    chunks->clips.flush();
    const std::array<vk::Buffer, kBindingCount> buffers{
        inputs->arena.buffer(kDemoPoints), inputs->arena.buffer(kTargetFrames),
        chunks->clips.buffer(slot), chunks->hand.buffer(slot)};
    retarget_sets.write(slot, buffers);

    // Work-groups of several clips, about points_per_group points each, on a 2-D grid since one
    // dimension holds at most 65535 on many devices.
    const auto& max_count = context.properties().limits.maxComputeWorkGroupCount;
    const std::uint32_t clip_count = checked_u32(range.count, "the clips in one chunk");
    const std::uint64_t mean_frames = std::max<std::uint64_t>(1, points / range.count);
    const std::uint32_t clips_per_group = static_cast<std::uint32_t>(
        std::clamp<std::uint64_t>(points_per_group() / mean_frames, 1, clip_count));
    const std::uint32_t group_count = (clip_count + clips_per_group - 1) / clips_per_group;
    const std::uint32_t groups_x = std::min(group_count, max_count[0]);
    const std::uint32_t groups_y = (group_count + groups_x - 1) / groups_x;
    if (groups_y > max_count[1]) {
      throw Error("a chunk of " + std::to_string(clip_count) + " clips exceeds the device's grid");
    }
    const gpu::RetargetPush push{clip_count, groups_x, clips_per_group, 0};

    const vk::raii::CommandBuffer& cmd = submission.begin();
    cmd.bindPipeline(vk::PipelineBindPoint::eCompute, retarget.pipeline());
    cmd.bindDescriptorSets(vk::PipelineBindPoint::eCompute, retarget.layout(), 0,
                           retarget_sets.set(slot), nullptr);
    cmd.pushConstants<gpu::RetargetPush>(retarget.layout(), vk::ShaderStageFlagBits::eCompute, 0,
                                         push);
    cmd.dispatch(groups_x, groups_y, 1);
    // An IK pass would go here: compute_barrier(cmd, eComputeShader, eShaderRead), then its own
    // pipeline reading the hand buffer of this slot.
    vkx::compute_barrier(cmd, vk::PipelineStageFlagBits::eHost, vk::AccessFlagBits::eHostRead);
    submission.submit_and_wait();
    gpu_seconds = submission.gpu_seconds();
    chunks->hand.invalidate();

    ChunkResult result;
    result.hand = {reinterpret_cast<const float*>(chunks->hand.mapped(slot)), points * 3};
    return result;
  }

  VulkanOptions options;
  vkx::Context context;
  vkx::ComputePipeline retarget;
  vkx::DescriptorSets retarget_sets;
  vkx::Submission submission;
  std::optional<Inputs> inputs;
  std::optional<Chunks> chunks;
  std::uint32_t slot = 0;
  std::optional<double> gpu_seconds;
};

VulkanBackend::VulkanBackend(const VulkanOptions& options)
    : impl_(std::make_unique<Impl>(options)) {}

VulkanBackend::~VulkanBackend() = default;

std::string VulkanBackend::device_name() const {
  return impl_->context.info().name;
}

std::uint64_t VulkanBackend::max_chunk_points(const JobPlan&) const {
  return impl_->chunk_limit();
}

ChunkResult VulkanBackend::run(const JobPlan& plan, ClipRange clips) {
  return impl_->run(plan, clips);
}

std::optional<double> VulkanBackend::last_gpu_seconds() const {
  return impl_->gpu_seconds;
}

const DeviceInfo& VulkanBackend::device_info() const {
  return impl_->context.info();
}

bool VulkanBackend::validation_enabled() const {
  return impl_->context.validation_enabled();
}

std::uint32_t VulkanBackend::work_group_size() const {
  return impl_->retarget.local_size_x();
}

std::unique_ptr<Backend> make_vulkan_backend(const VulkanOptions& options) {
  return std::make_unique<VulkanBackend>(options);
}

}  // namespace massreach
