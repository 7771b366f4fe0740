#include "vk/vulkan_backend.hpp"

#include <algorithm>
#include <array>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <map>
#include <span>
#include <string>

#include "cpu/repair.hpp"
#include "ik.spv.h"
#include "layout.h"
#include "massreach/clip_order.hpp"
#include "massreach/engine.hpp"
#include "retarget.spv.h"
#include "vk/context.hpp"
#include "vk/resources.hpp"

namespace massreach {

namespace {

// The outputs of one chunk slot together stay within this, so memory is bounded for any job size.
constexpr vk::DeviceSize kOutputBudgetBytes = 64ull << 20;
constexpr vk::DeviceSize kHandBytesPerPoint = 3 * sizeof(float);
// Joints (dofs floats), error (float), status (uint32: the host narrows it to uint8) and,
// orientation-aware, the orientation error (float) per point.
constexpr vk::DeviceSize ik_bytes_per_point(std::uint64_t dofs, bool oriented) {
  return (dofs + 2 + (oriented ? 1 : 0)) * sizeof(float);
}
// Two chunk slots used alternately, so a caller may write chunk k out while k+1 is computed.
constexpr std::uint32_t kSlots = 2;
constexpr std::uint32_t kPreferredGpuWorkGroupSize = 64;
// ik.comp's lanes take clips while their subgroup's loop passes stay below this: half of
// lavapipe's 65535 per invocation, the other half left to the clips in hand.
constexpr std::uint32_t kIkTakeBelow = 32768;
// lavapipe ends every loop of an invocation after this many passes in all.
constexpr std::uint32_t kLavapipeLoopPasses = 65535;
// On a CPU device (lavapipe), a chunk with a clip longer than this many frames starts on the
// suspending IK kernel: the plain one would be cut short (the tests' friendly arm: 5,000 frames
// fit, 20,000 do not) and the chunk's IK solved twice.
constexpr std::uint32_t kIkLongClipFrames = 4096;

// The loop passes after which ik.comp suspends a clip at its next frame, so that no invocation
// reaches lavapipe's limit: every frame in hand ends within one frame's worst case, 2 +
// kIkSeedStarts starts of max_iterations + 1 steps and a restore, each step at most DOFS + 2
// passes (its own and the freeze loop's), and a few transitions. 1 where even one frame may not
// fit: the clip is then suspended after every frame, and a frame cut short is still an error.
std::uint32_t ik_suspend_after(const JobPlan& job) {
  const std::uint64_t step = job.ik->chain.dofs.size() + 2;
  const std::uint64_t frame =
      ((2 + kIkSeedStarts) * (std::uint64_t{job.ik->settings.max_iterations} + 1) + 1) * step + 64;
  return frame < kLavapipeLoopPasses ? static_cast<std::uint32_t>(kLavapipeLoopPasses - frame) : 1;
}

enum RetargetBinding : std::uint32_t { kDemoPoints, kTargetFrames, kClips, kHand, kBindingCount };
enum IkBinding : std::uint32_t {
  kIkDemoPoints,
  kIkBases,
  kIkClips,
  kIkChain,
  kIkJoints,
  kIkErrors,
  kIkStatuses,
  kIkTargetFrames,
  kIkDemoOrientations,
  kIkTargetRotations,
  kIkOrientationErrors,
  kIkQueue,
  kIkResumes,
  kIkSuspendedLists,
  kIkBindingCount
};
static_assert(kIkBindingCount == vkx::kIkStorageBuffers, "Context checks devices for these");
// The buffers of the per-plan input arena, and of each slot in the output arena. Position-only
// jobs leave the orientation buffers empty (the smallest valid buffer): their pipeline does not
// read them.
enum InputBuffer : std::size_t {
  kInputPoints,
  kInputFrames,
  kInputBases,
  kInputChain,
  kInputOrientations,
  kInputRotations,
  kInputCount
};
enum ClipTable : std::size_t { kChunkOrder, kIkOrder, kClipTables };
enum OutputBuffer : std::size_t {
  kOutHand,
  kOutJoints,
  kOutErrors,
  kOutStatuses,
  kOutOrientationErrors,
  kOutIkQueue,
  kOutIkResumes,
  kOutIkSuspendedLists,
  kOutputCount
};
// The outputs the host reads (the others only the kernels).
constexpr std::array<OutputBuffer, 6> kHostRead{
    kOutHand, kOutJoints, kOutErrors, kOutStatuses, kOutOrientationErrors, kOutIkQueue};

// ik.comp's variants: the plain kernel, one that may suspend clips near lavapipe's loop limit,
// and one that resumes them (its SUSPENDABLE and RESUMING).
enum class IkKernel : std::size_t { Plain, Suspending, Resuming };

// A memory type the host cannot map: a discrete GPU's own memory, where
// VulkanOptions::Buffers::Auto puts the buffers.
bool has_memory_host_cannot_map(const vkx::Context& context) {
  const vk::PhysicalDeviceMemoryProperties& memory = context.memory();
  for (std::uint32_t i = 0; i < memory.memoryTypeCount; ++i) {
    const vk::MemoryPropertyFlags flags = memory.memoryTypes[i].propertyFlags;
    if ((flags & vk::MemoryPropertyFlagBits::eDeviceLocal) &&
        !(flags & vk::MemoryPropertyFlagBits::eHostVisible)) {
      return true;
    }
  }
  return false;
}

// VulkanOptions::buffers for the device: Auto is MASSREACH_VULKAN_BUFFERS when set, else
// device-local where the device has memory the host cannot map.
bool use_device_local(const vkx::Context& context, VulkanOptions::Buffers buffers) {
  if (buffers != VulkanOptions::Buffers::Auto)
    return buffers == VulkanOptions::Buffers::DeviceLocal;
  const std::string value = vkx::env("MASSREACH_VULKAN_BUFFERS");
  if (value == "device-local") return true;
  if (value == "host-visible") return false;
  if (!value.empty()) {
    throw Error("MASSREACH_VULKAN_BUFFERS is \"" + value +
                "\": it must be device-local or host-visible (unset: chosen for the device)");
  }
  return has_memory_host_cannot_map(context);
}

bool oriented(const JobPlan& job) {
  return job.ik && job.ik->settings.orientation_weight > 0.0;
}

gpu::vec4 to_vec4(const glm::dquat& q) {
  return {static_cast<float>(q.x), static_cast<float>(q.y), static_cast<float>(q.z),
          static_cast<float>(q.w)};
}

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

gpu::vec4 to_vec4(const glm::dvec3& v, double w = 0.0) {
  return {static_cast<float>(v.x), static_cast<float>(v.y), static_cast<float>(v.z),
          static_cast<float>(w)};
}

gpu::IkChainGpu to_gpu(const IkPlan& ik) {
  const ChainModel& chain = ik.chain;
  if (chain.dofs.empty() || chain.dofs.size() > MASSREACH_MAX_CHAIN_DOFS) {
    throw Error("IK chain must have 1 to 16 DOFs");
  }
  gpu::IkChainGpu g{};
  for (std::size_t k = 0; k < chain.dofs.size(); ++k) {
    const ChainDof& d = chain.dofs[k];
    g.dofs[k] = {to_vec4(d.offset, d.axis), to_vec4({d.lower, d.upper, d.rest}, d.max_velocity)};
  }
  g.effector_offset = to_vec4(chain.effector_offset);
  g.dof_count = static_cast<std::uint32_t>(chain.dofs.size());
  g.max_iterations = ik.settings.max_iterations;
  g.tolerance = static_cast<float>(ik.settings.tolerance);
  g.null_space_gain = static_cast<float>(ik.settings.null_space_gain);
  g.max_step = static_cast<float>(ik.settings.max_step);
  g.reach = static_cast<float>(chain_reach(chain));
  g.elbow_kind = static_cast<std::uint32_t>(ik.settings.elbow.kind);
  g.elbow_dof = ik.settings.elbow.dof;
  g.elbow_hint = to_vec4(ik.settings.elbow.value, ik.settings.elbow_weight);
  g.orientation_weight = static_cast<float>(ik.settings.orientation_weight);
  g.orientation_tolerance = static_cast<float>(ik.settings.orientation_tolerance);
  return g;
}

// ik.comp's specialization constants fixed by an IK job's chain and mode (1 to 4 and 7): one
// pipeline, with its suspendable variants, per distinct set.
struct IkChainConstants {
  std::uint32_t dofs = 0;
  std::uint32_t axes = 0;     // the rotation axes, 2 bits per DOF from bit 0
  bool oriented = false;      // the orientation-aware solve
  bool hinted = false;        // an elbow hint
  std::uint32_t offsets = 0;  // bit k: DOF k's offset is not zero (the FK skips the others')
  bool operator==(const IkChainConstants&) const = default;
};

IkChainConstants ik_chain_constants(const JobPlan& job) {
  const ChainModel& chain = job.ik->chain;
  IkChainConstants c;
  c.dofs = static_cast<std::uint32_t>(chain.dofs.size());
  for (std::size_t k = 0; k < chain.dofs.size(); ++k) {
    c.axes |= static_cast<std::uint32_t>(chain.dofs[k].axis) << (2 * k);
    if (chain.dofs[k].offset != glm::dvec3(0.0)) c.offsets |= 1u << k;
  }
  c.oriented = oriented(job);
  c.hinted = job.ik->settings.elbow.kind != ElbowHint::Kind::None;
  return c;
}

// retarget.comp's groups of four points per lane (GROUPS_PER_LANE): at most 4, the window of
// points a lane holds in registers.
constexpr std::uint32_t kMaxGroupsPerLane = 4;

// The groups per lane for clips of `frames` frames: as few as make a subgroup's block of frames
// (subgroup x 4 x groups) hold one clip, so that short clips do not load and loop over the groups
// of a block they do not fill, and long ones take one block, not two, up to the maximum.
std::uint32_t groups_per_lane(const vkx::Context& context, std::uint64_t frames) {
  const std::uint64_t block = 4 * std::max<std::uint64_t>(context.info().subgroup_size, 1);
  return static_cast<std::uint32_t>(
      std::clamp<std::uint64_t>((frames + block - 1) / block, 1, kMaxGroupsPerLane));
}

// A 2-D grid of `groups` work-groups, since one dimension holds at most 65535 on many devices.
std::array<std::uint32_t, 2> grid(const vkx::Context& context, std::uint32_t groups,
                                  std::uint32_t clips) {
  const auto& max_count = context.properties().limits.maxComputeWorkGroupCount;
  const std::uint32_t x = std::max(std::min(groups, max_count[0]), 1u);
  const std::uint32_t y = (groups + x - 1) / x;
  if (y > max_count[1]) {
    throw Error("a chunk of " + std::to_string(clips) + " clips exceeds the device's grid");
  }
  return {x, y};
}

// The kernels compiled for one device, shared by the backends on it (a job's and its repairs'):
// compiling ik.comp takes lavapipe about 0.1 s even from Mesa's shader cache. Each is made when
// first needed.
struct Kernels {
  Kernels(const vkx::Context& context, const VulkanOptions& options)
      : work_group_size(pick_work_group_size(context, options)) {}
  const vkx::ComputePipeline& retarget(const vkx::Context& context, std::uint32_t groups) {
    return retarget_by_groups
        .try_emplace(groups, context, retarget_spv, kBindingCount, sizeof(gpu::RetargetPush),
                     work_group_size, std::array<std::uint32_t, 1>{groups})
        .first->second;
  }
  std::uint32_t work_group_size;                                     // every kernel's
  std::map<std::uint32_t, vkx::ComputePipeline> retarget_by_groups;  // by GROUPS_PER_LANE
  // By IkKernel and ik.comp's specialization constants 1 to 7.
  std::map<std::array<std::uint32_t, 8>, vkx::ComputePipeline> ik;
};

}  // namespace

struct VulkanBackend::Impl {
  explicit Impl(const VulkanOptions& o)
      : options(o),
        context(o),
        kernels(std::make_shared<Kernels>(context, o)),
        retarget(kernels->retarget(context, kMaxGroupsPerLane)),
        retarget_sets(context, retarget, kSlots),
        submission(context),
        device_local(use_device_local(context, o.buffers)) {}
  // A backend on `same_device`'s device and kernels (the repairs' own), with `o`'s memory limit.
  Impl(const VulkanOptions& o, const Impl& same_device)
      : options(o),
        context(same_device.context, o.memory_limit),
        kernels(same_device.kernels),
        retarget(kernels->retarget(context, kMaxGroupsPerLane)),
        retarget_sets(context, retarget, kSlots),
        submission(context),
        device_local(same_device.device_local),
        solves_repairs(true) {}

  // The plan's demo points and target frames, and with IK its chain and per-target bases,
  // uploaded once per plan.
  struct Inputs {
    std::uint64_t plan = 0;  // PlanIdentity: a new plan at an old address is still new
    std::size_t points = 0;
    std::size_t frames = 0;
    bool ik = false;
    bool oriented = false;
    gpu::IkChainGpu chain{};  // as uploaded (zero without IK)
    vkx::BufferArena arena;
  };
  // Per-slot clip tables and outputs, grown on demand up to the chunk limit. Each slot has two
  // clip tables: the chunk's clips in chunk order for retarget.comp (which reads only the first
  // entry of each run of consecutive clips) and, with IK, the same entries in difficulty_order()
  // for ik.comp's queue (each entry carrying its output offset, so the outputs
  // are the same in any order).
  struct Chunks {
    std::uint64_t clip_capacity = 0;
    std::uint64_t point_capacity = 0;
    std::uint64_t dofs = 0;
    bool oriented = false;
    vkx::BufferArena clips;    // kClipTables buffers of ClipGpu per slot, slot-major
    vkx::BufferArena outputs;  // kOutputCount buffers per slot, slot-major
    // With device-local buffers, the host's copy of the outputs it reads (kHostRead), slot-major
    // as outputs.
    std::optional<vkx::BufferArena> readback;
    std::array<std::vector<std::uint8_t>, kSlots> statuses;  // narrowed for the ChunkResult
  };

  vk::Buffer output(std::uint32_t in_slot, OutputBuffer which) const {
    return chunks->outputs.buffer(in_slot * kOutputCount + which);
  }
  vk::Buffer clip_table(std::uint32_t in_slot, ClipTable which) const {
    return chunks->clips.buffer(in_slot * kClipTables + which);
  }
  // The outputs as the host reads them: the buffers themselves, or their copies.
  const vkx::BufferArena& host_outputs() const {
    return chunks->readback ? *chunks->readback : chunks->outputs;
  }
  std::byte* mapped(OutputBuffer which) const {
    return host_outputs().mapped(slot * kOutputCount + which);
  }

  // Makes the slot's outputs of a chunk of `chunk_points` visible to the host once the kernels
  // recorded before have run: with device-local buffers, copies of those the host reads.
  void record_host_reads(const vk::raii::CommandBuffer& cmd, std::uint64_t chunk_points) const {
    if (!chunks->readback) {
      vkx::compute_barrier(cmd, vk::PipelineStageFlagBits::eHost, vk::AccessFlagBits::eHostRead);
      return;
    }
    vkx::compute_barrier(cmd, vk::PipelineStageFlagBits::eTransfer,
                         vk::AccessFlagBits::eTransferRead);
    for (const OutputBuffer which : kHostRead) {
      if (which == kOutHand && !with_hand) continue;
      const std::size_t i = slot * kOutputCount + which;
      // The chunk's points only (the per-point buffers hold point_capacity points; the queue
      // whole).
      const vk::DeviceSize size = chunks->outputs.size(i);
      const vk::DeviceSize bytes =
          which == kOutIkQueue ? size : size / chunks->point_capacity * chunk_points;
      if (bytes > 0) {
        cmd.copyBuffer(chunks->outputs.buffer(i), chunks->readback->buffer(i),
                       vk::BufferCopy{.srcOffset = 0, .dstOffset = 0, .size = bytes});
      }
    }
    const vk::MemoryBarrier copied{.srcAccessMask = vk::AccessFlagBits::eTransferWrite,
                                   .dstAccessMask = vk::AccessFlagBits::eHostRead};
    cmd.pipelineBarrier(vk::PipelineStageFlagBits::eTransfer, vk::PipelineStageFlagBits::eHost, {},
                        copied, nullptr, nullptr);
  }

  // The pipeline for a chain's constants, made when a plan first needs it.
  void prepare_ik(const IkChainConstants& constants) {
    if (ik_sets && ik_constants == constants) return;
    ik_sets.reset();
    ik_constants = constants;
    ik_sets.emplace(context, ik_pipeline(IkKernel::Plain), kSlots);
    sets_stale = true;
  }

  // The IK pipeline of `kernel` for the prepared chain (ik.comp's specialization constants 1 to 7),
  // made when the device's backends first need it (the plain one by prepare_ik; all have the same
  // layout, so the same descriptor sets serve all).
  const vkx::ComputePipeline& ik_pipeline(IkKernel kernel) {
    // The kernel, then the constants.
    const std::array<std::uint32_t, 8> key{static_cast<std::uint32_t>(kernel),
                                           ik_constants.dofs,
                                           ik_constants.axes,
                                           ik_constants.oriented ? 1u : 0u,
                                           ik_constants.hinted ? 1u : 0u,
                                           kernel != IkKernel::Plain ? 1u : 0u,
                                           kernel == IkKernel::Resuming ? 1u : 0u,
                                           ik_constants.offsets};
    return kernels->ik
        .try_emplace(key, context, ik_spv, kIkBindingCount, sizeof(gpu::IkPush),
                     kernels->work_group_size, std::span(key).subspan(1))
        .first->second;
  }

  void upload(const JobPlan& job) {
    const RetargetPlan& plan = job.retarget;
    // The chain with the IK settings: a plan whose settings changed since it was uploaded (its
    // iteration cap, tolerance, elbow hint) is uploaded again.
    const std::optional<gpu::IkChainGpu> chain =
        job.ik ? std::optional(to_gpu(*job.ik)) : std::nullopt;
    if (inputs && inputs->plan == job.identity.value() &&
        inputs->points == plan.local_points.size() && inputs->frames == plan.target_frames.size() &&
        inputs->ik == job.ik.has_value() && inputs->oriented == oriented(job) &&
        (!chain || std::memcmp(&inputs->chain, &*chain, sizeof(*chain)) == 0)) {
      return;
    }
    if (oriented(job) && !plan.has_orientations()) {
      throw Error("orientation-aware IK needs the demos' hand orientations in the plan");
    }
    if (job.ik && job.ik->target_base.size() != plan.target_frames.size()) {
      throw Error("the IK plan needs one base transform per target");
    }
    const vk::DeviceSize limit = context.properties().limits.maxStorageBufferRange;
    const std::array<vk::DeviceSize, kInputCount> sizes{
        plan.local_points.size() * sizeof(gpu::vec4),
        plan.target_frames.size() * sizeof(gpu::TargetFrameGpu),
        job.ik ? plan.target_frames.size() * 16 * sizeof(float) : 0,
        job.ik ? sizeof(gpu::IkChainGpu) : 0,
        oriented(job) ? plan.local_orientations.size() * sizeof(gpu::vec4) : 0,
        oriented(job) ? plan.target_frames.size() * sizeof(gpu::vec4) : 0};
    if (std::any_of(sizes.begin(), sizes.end(), [&](vk::DeviceSize s) { return s > limit; })) {
      throw Error(
          "the job's demo points or target frames exceed the device's maxStorageBufferRange (" +
          std::to_string(limit) + " bytes)");
    }
    checked_u32(plan.local_points.size(), "the number of demo points");
    checked_u32(plan.target_frames.size(), "the number of targets");
    if (chain) prepare_ik(ik_chain_constants(job));
    // A plan whose inputs fit the buffers of the one before (a repair round's stretches, one plan a
    // round) is written into them: no allocation, and the descriptor sets stay as they are.
    const bool fits = inputs && !device_local && inputs->ik == job.ik.has_value() &&
                      inputs->oriented == oriented(job) && [&] {
                        for (std::size_t i = 0; i < kInputCount; ++i) {
                          if (sizes[i] > inputs->arena.size(i)) return false;
                        }
                        return true;
                      }();
    std::optional<vkx::BufferArena> kept;
    if (fits) kept = std::move(inputs->arena);
    sets_stale = sets_stale || !fits;
    // No plan counts as uploaded until this one is, and the old one's memory goes before the new
    // one's is allocated.
    inputs.reset();
    vkx::BufferArena filled =
        kept ? std::move(*kept) : vkx::BufferArena(context, sizes, vkx::MemoryUse::Upload);
    auto* points = reinterpret_cast<gpu::vec4*>(filled.mapped(kInputPoints));
    for (std::size_t i = 0; i < plan.local_points.size(); ++i)
      points[i] = to_vec4(plan.local_points[i]);
    auto* frames = reinterpret_cast<gpu::TargetFrameGpu*>(filled.mapped(kInputFrames));
    for (std::size_t t = 0; t < plan.target_frames.size(); ++t) {
      const Frame& f = plan.target_frames[t];
      // The distance is folded into the axes in double, before the cast to float.
      frames[t] = {to_vec4(f.origin), to_vec4(f.basis[0] * f.scale), to_vec4(f.basis[1] * f.scale),
                   to_vec4(f.basis[2] * f.scale)};
    }
    if (chain) {
      // mat4 in std430: four column vec4s.
      auto* bases = reinterpret_cast<float*>(filled.mapped(kInputBases));
      for (std::size_t t = 0; t < job.ik->target_base.size(); ++t) {
        for (int c = 0; c < 4; ++c) {
          for (int r = 0; r < 4; ++r)
            bases[16 * t + 4 * c + r] = float(job.ik->target_base[t][c][r]);
        }
      }
      std::memcpy(filled.mapped(kInputChain), &*chain, sizeof(*chain));
    }
    if (oriented(job)) {
      auto* turns = reinterpret_cast<gpu::vec4*>(filled.mapped(kInputOrientations));
      for (std::size_t i = 0; i < plan.local_orientations.size(); ++i) {
        turns[i] = to_vec4(plan.local_orientations[i]);
      }
      auto* rotations = reinterpret_cast<gpu::vec4*>(filled.mapped(kInputRotations));
      for (std::size_t t = 0; t < plan.target_frames.size(); ++t) {
        rotations[t] = to_vec4(frame_rotation(plan.target_frames[t]));
      }
    }
    filled.flush();
    inputs = Inputs{job.identity.value(),
                    plan.local_points.size(),
                    plan.target_frames.size(),
                    job.ik.has_value(),
                    oriented(job),
                    chain.value_or(gpu::IkChainGpu{}),
                    device_local ? copied_to_device(filled) : std::move(filled)};
  }

  // A device-local arena with the same buffers as `filled`, copied from it (one submission,
  // waited for).
  vkx::BufferArena copied_to_device(const vkx::BufferArena& filled) {
    std::vector<vk::DeviceSize> sizes(filled.count());
    for (std::size_t i = 0; i < sizes.size(); ++i) sizes[i] = filled.size(i);
    vkx::BufferArena local(context, sizes, vkx::MemoryUse::DeviceLocal);
    const vk::raii::CommandBuffer& cmd = submission.begin();
    for (std::size_t i = 0; i < sizes.size(); ++i) {
      if (sizes[i] > 0) {
        cmd.copyBuffer(filled.buffer(i), local.buffer(i),
                       vk::BufferCopy{.srcOffset = 0, .dstOffset = 0, .size = sizes[i]});
      }
    }
    // For the kernels of later submissions.
    const vk::MemoryBarrier copied{.srcAccessMask = vk::AccessFlagBits::eTransferWrite,
                                   .dstAccessMask = vk::AccessFlagBits::eShaderRead};
    cmd.pipelineBarrier(vk::PipelineStageFlagBits::eTransfer,
                        vk::PipelineStageFlagBits::eComputeShader, {}, copied, nullptr, nullptr);
    submission.submit_and_wait();
    return local;
  }

  void reserve(const JobPlan& job, std::uint64_t clip_count, std::uint64_t point_count) {
    const std::uint64_t dofs = job.ik ? job.ik->chain.dofs.size() : 0;
    if (chunks && chunks->clip_capacity >= clip_count && chunks->point_capacity >= point_count &&
        chunks->dofs == dofs && chunks->oriented == oriented(job))
      return;
    // Grow geometrically so a job with growing chunks reallocates only a few times.
    const std::uint64_t clip_cap =
        std::max({clip_count, chunks ? 2 * chunks->clip_capacity : 0, std::uint64_t{256}});
    const std::uint64_t point_cap = std::min(
        std::max({point_count, chunks ? 2 * chunks->point_capacity : 0, std::uint64_t{4096}}),
        chunk_limit(job));
    const vk::DeviceSize limit = context.properties().limits.maxStorageBufferRange;
    const vk::DeviceSize clip_bytes = std::min(clip_cap * sizeof(gpu::ClipGpu), limit);
    const std::uint64_t clip_slots = clip_bytes / sizeof(gpu::ClipGpu);  // the clip capacity
    std::array<vk::DeviceSize, kSlots * kClipTables> clip_sizes{};
    for (std::uint32_t s = 0; s < kSlots; ++s) {
      clip_sizes[s * kClipTables + kChunkOrder] = clip_bytes;
      clip_sizes[s * kClipTables + kIkOrder] = dofs > 0 ? clip_bytes : 0;
    }
    const vk::DeviceSize ik_points = dofs > 0 ? point_cap : 0;
    std::array<vk::DeviceSize, kSlots * kOutputCount> output_sizes{};
    for (std::uint32_t s = 0; s < kSlots; ++s) {
      output_sizes[s * kOutputCount + kOutHand] = point_cap * kHandBytesPerPoint;
      output_sizes[s * kOutputCount + kOutJoints] = ik_points * dofs * sizeof(float);
      output_sizes[s * kOutputCount + kOutErrors] = ik_points * sizeof(float);
      output_sizes[s * kOutputCount + kOutStatuses] = ik_points * sizeof(std::uint32_t);
      output_sizes[s * kOutputCount + kOutOrientationErrors] =
          oriented(job) ? ik_points * sizeof(float) : 0;
      output_sizes[s * kOutputCount + kOutIkQueue] = dofs > 0 ? sizeof(gpu::IkQueueGpu) : 0;
      // Per clip its state if suspended, and two lists of suspended clips (ik.comp).
      output_sizes[s * kOutputCount + kOutIkResumes] =
          dofs > 0 ? clip_slots * sizeof(gpu::IkResumeGpu) : 0;
      output_sizes[s * kOutputCount + kOutIkSuspendedLists] =
          dofs > 0 ? 2 * clip_slots * sizeof(std::uint32_t) : 0;
    }
    // The other slot may hold the previous call's result, which stays valid through this call.
    retired = std::move(chunks);
    chunks.reset();
    sets_stale = true;
    std::optional<vkx::BufferArena> readback;
    if (device_local) {
      std::array<vk::DeviceSize, kSlots * kOutputCount> read_sizes{};
      for (std::uint32_t s = 0; s < kSlots; ++s) {
        for (const OutputBuffer which : kHostRead) {
          read_sizes[s * kOutputCount + which] = output_sizes[s * kOutputCount + which];
        }
      }
      readback.emplace(context, read_sizes, vkx::MemoryUse::Readback);
    }
    chunks = Chunks{
        clip_slots,
        point_cap,
        dofs,
        oriented(job),
        vkx::BufferArena(context, clip_sizes, vkx::MemoryUse::Upload),
        vkx::BufferArena(context, output_sizes,
                         device_local ? vkx::MemoryUse::DeviceLocal : vkx::MemoryUse::Readback),
        std::move(readback),
        {}};
    if (chunks->clip_capacity < clip_count) {
      throw Error("a chunk of " + std::to_string(clip_count) +
                  " clips exceeds the device's maxStorageBufferRange for the clip table");
    }
  }

  // Each work-group costs a fixed launch on CPU devices (lavapipe runs one per thread task), so
  // there a group takes thousands of points; GPUs want many small groups to fill their cores.
  std::uint64_t points_per_group() const { return context.info().type == "CPU" ? 8192 : 256; }

  std::uint64_t chunk_limit(const JobPlan& job) const {
    // Every output buffer within maxStorageBufferRange, all of a slot's within the budget.
    const vk::DeviceSize range = context.properties().limits.maxStorageBufferRange;
    const std::uint64_t dofs = job.ik ? job.ik->chain.dofs.size() : 0;
    const vk::DeviceSize widest =
        std::max<vk::DeviceSize>(kHandBytesPerPoint, dofs * sizeof(float));
    const vk::DeviceSize per_point =
        kHandBytesPerPoint + (job.ik ? ik_bytes_per_point(dofs, oriented(job)) : 0);
    std::uint64_t points = std::min(range / widest, kOutputBudgetBytes / per_point);
    if (fitted_for == job.identity.value()) points = std::min(points, fitted_points);
    return options.max_chunk_points > 0 ? std::min(points, options.max_chunk_points) : points;
  }

  // The chunk size whose buffers were allocated: the largest the limits allow (no more than the
  // job needs) is tried first, and each allocation that does not fit halves it, down to the
  // longest clip. Later chunks reuse these buffers, so nothing is allocated mid-job.
  std::uint64_t fit_chunk_limit(const JobPlan& job) {
    const RetargetPlan& plan = job.retarget;
    upload(job);  // the inputs are needed whatever the chunk size
    std::uint64_t shortest = UINT32_MAX;
    std::uint64_t longest = 1;
    for (std::uint64_t d = 0; d < plan.demo_count(); ++d) {
      const std::uint64_t frames = plan.demo_first_point[d + 1] - plan.demo_first_point[d];
      shortest = std::min(shortest, std::max<std::uint64_t>(frames, 1));
      longest = std::max(longest, frames);
    }
    // With repairs under a memory limit, half of it is held for the repairs' own backend
    // (repair_on_gpu), which sizes its buffers within that half when it first runs; the job's
    // chunks fit in the rest.
    if (!repairs(job) || options.memory_limit == 0) {
      repair_memory.reset();
    } else if (!repair_memory) {
      try {
        repair_memory.emplace(context, repair_memory_limit());
      } catch (const DeviceOutOfMemory& e) {
        throw DeviceOutOfMemory(e.call(),
                                e.result() +
                                    "; the job's inputs leave less than the half of the "
                                    "memory limit that repairs hold for their own "
                                    "buffers (--ik-repairs 0 leaves all of it to the job)",
                                e.place());
      }
    }
    fitted_for = 0;
    std::uint64_t points = std::min(chunk_limit(job), std::max(plan.point_count(), longest));
    for (;;) {
      fitted_for = job.identity.value();
      fitted_points = points;
      try {
        reserve(job, std::max<std::uint64_t>(1, points / shortest), points);
        return chunk_limit(job);
      } catch (const DeviceOutOfMemory& e) {
        if (points / 2 < longest) {
          throw DeviceOutOfMemory(e.call(),
                                  e.result() + "; not even a chunk of " + std::to_string(points) +
                                      " points fits (the longest clip has " +
                                      std::to_string(longest) + ")",
                                  e.place());
        }
        std::fprintf(stderr,
                     "massreach: a chunk of %llu points does not fit in memory (%s); retrying "
                     "with %llu\n",
                     static_cast<unsigned long long>(points), e.result().c_str(),
                     static_cast<unsigned long long>(points / 2));
        points /= 2;
      }
    }
  }

  ChunkResult run(const JobPlan& job, ClipRange range, const OutputSelection& wanted) {
    const RetargetPlan& plan = job.retarget;
    if (range.first > plan.clip_count() || range.count > plan.clip_count() - range.first) {
      throw Error("clip range [" + std::to_string(range.first) + ", +" +
                  std::to_string(range.count) + ") is outside the job's " +
                  std::to_string(plan.clip_count()) + " clips");
    }
    gpu_seconds.reset();
    ik_iterations = 0;
    repair_profile = {};
    if (range.count == 0) return {};
    const std::uint64_t last = range.first + range.count - 1;
    const std::uint64_t base = plan.clip_first_point(range.first);
    const std::uint64_t points = plan.clip_first_point(last) + plan.clip_frames(last) - base;
    if (points > chunk_limit(job)) {
      throw Error("a chunk of " + std::to_string(points) + " points exceeds max_chunk_points " +
                  std::to_string(chunk_limit(job)));
    }
    retired.reset();  // holds at most the result before the previous one: no longer needed
    with_hand = wanted.hand;
    upload(job);
    reserve(job, range.count, points);
    slot = (slot + 1) % kSlots;

    auto* table =
        reinterpret_cast<gpu::ClipGpu*>(chunks->clips.mapped(slot * kClipTables + kChunkOrder));
    std::uint32_t longest_clip = 0;
    for (std::uint64_t k = 0; k < range.count; ++k) {
      const std::uint64_t clip = range.first + k;
      longest_clip = std::max(longest_clip, plan.clip_frames(clip));
      table[k] = {static_cast<std::uint32_t>(plan.demo_first_point[plan.demo_of(clip)]),
                  plan.clip_frames(clip),
                  static_cast<std::uint32_t>(plan.target_of(clip)),
                  static_cast<std::uint32_t>(plan.clip_first_point(clip) - base),
                  static_cast<float>(plan.demo_frame_time[plan.demo_of(clip)]),
                  0,
                  0,
                  0};
    }
    if (job.ik) {
      difficulty_order(job, range, ik_order);
      auto* ik_table =
          reinterpret_cast<gpu::ClipGpu*>(chunks->clips.mapped(slot * kClipTables + kIkOrder));
      for (std::uint64_t k = 0; k < range.count; ++k) ik_table[k] = table[ik_order[k]];
    }
    chunks->clips.flush();
    if (sets_stale) write_descriptor_sets(job);

    const std::uint32_t clip_count = checked_u32(range.count, "the clips in one chunk");
    const vk::raii::CommandBuffer& cmd = submission.begin();
    if (with_hand) record_retarget(cmd, plan, range, clip_count, points);
    const std::uint32_t long_clip =
        options.ik_long_clip_frames > 0 ? options.ik_long_clip_frames : kIkLongClipFrames;
    const bool suspend_first =
        options.ik_suspend_after > 0 || (context.info().type == "CPU" && longest_clip > long_clip);
    const IkKernel first_kernel = suspend_first ? IkKernel::Suspending : IkKernel::Plain;
    if (job.ik) record_ik(cmd, job, first_kernel, clip_count, MASSREACH_IK_FRESH_CLIPS, 0);
    record_host_reads(cmd, points);
    submission.submit_and_wait();
    gpu_seconds = submission.gpu_seconds();
    host_outputs().invalidate();
    if (job.ik) finish_ik(job, first_kernel, clip_count, points);

    ChunkResult result;
    if (with_hand) {
      result.hand = {reinterpret_cast<const float*>(mapped(kOutHand)), points * 3};
    }
    if (job.ik) {
      result.joints = {reinterpret_cast<const float*>(mapped(kOutJoints)), points * chunks->dofs};
      result.ik_error = {reinterpret_cast<const float*>(mapped(kOutErrors)), points};
      const auto* wide = reinterpret_cast<const std::uint32_t*>(mapped(kOutStatuses));
      std::vector<std::uint8_t>& narrow = chunks->statuses[slot];
      narrow.resize(points);
      std::transform(wide, wide + points, narrow.begin(),
                     [](std::uint32_t s) { return static_cast<std::uint8_t>(s); });
      result.ik_status = narrow;
      if (oriented(job)) {
        result.ik_orientation_error = {
            reinterpret_cast<const float*>(mapped(kOutOrientationErrors)), points};
      }
      if (repairs(job)) repair_on_gpu(job, range, base, result);
    }
    return result;
  }

  // One clip of a chunk under repair: its targets and results in double, and where it stands.
  struct ClipRepair {
    std::uint64_t at = 0;  // its first point in the chunk
    glm::dmat4 base{1.0};
    double frame_time = 0.0;
    std::vector<glm::dvec3> targets;
    std::vector<glm::dquat> orientations;
    std::vector<double> joints;
    std::vector<FrameSolve> solves;
    repair::Cursor cursor;
    bool changed = false;
  };
  // Frames of a clip under repair, in the order a stretch solves them: `count` frames from
  // `first`, `step` (+1 or -1) apart, the first from rest within the limits alone.
  struct Stretch {
    std::size_t clip;
    std::size_t first;
    std::ptrdiff_t step;
    std::size_t count;
  };

  // The stretches as the clips (demos) of a job of their own with one target whose frame and
  // chain base are the identity: each frame's targets are given in its clip's chain base frame,
  // where the solver works anyway. The frame is left-handed like every frame of eq. (1) (its z
  // axis reversed, which the points carry reversed too), so its rotation is the identity.
  // Written into `plan`, a new plan (its own identity) in the storage of the one before: a round's
  // plan holds megabytes, which fresh vectors would take from the system page by page, each round.
  static void stretch_plan(const JobPlan& job, const std::vector<ClipRepair>& clips,
                           std::span<const Stretch> stretches, JobPlan& plan) {
    plan.identity = PlanIdentity();
    RetargetPlan& rp = plan.retarget;
    rp.options = job.retarget.options;
    rp.target_count = 1;
    Frame identity;
    identity.basis[2] = -identity.basis[2];
    rp.target_frames.assign(1, identity);
    rp.local_points.clear();
    rp.local_orientations.clear();
    rp.demo_first_point.assign(1, 0);
    rp.demo_flags.clear();
    rp.demo_frame_time.clear();
    rp.demo_names.clear();
    const bool with_orientation = oriented(job);
    for (const Stretch& stretch : stretches) {
      const ClipRepair& c = clips[stretch.clip];
      const glm::dquat turn_to_base = glm::conjugate(glm::quat_cast(glm::dmat3(c.base)));
      for (std::size_t i = 0; i < stretch.count; ++i) {
        const std::size_t f = stretch.first + std::size_t(std::ptrdiff_t(i) * stretch.step);
        glm::dvec3 local = in_base_frame(c.base, c.targets[f]);
        local.z = -local.z;
        rp.local_points.push_back(local);
        if (with_orientation) {
          rp.local_orientations.push_back(glm::normalize(turn_to_base * c.orientations[f]));
        }
      }
      rp.demo_first_point.push_back(rp.local_points.size());
      rp.demo_flags.push_back(0);
      rp.demo_frame_time.push_back(c.frame_time);
      rp.demo_names.emplace_back("repair");
    }
    plan.ik = IkPlan{job.ik->chain, job.ik->settings, {glm::dmat4(1.0)}};
  }

  // Whether this backend repairs the job's clips: the repairs' own backend solves their stretches
  // with the job's settings (repairs included: IkSettings::repairs sets which frames restart)
  // and repairs nothing itself.
  bool repairs(const JobPlan& job) const {
    return !solves_repairs && job.ik && job.ik->settings.repairs > 0;
  }

  // The repairs' own backend's part of VulkanOptions::memory_limit (0: no limit), held for it in
  // this one's context (repair_memory) from the job's sizing on.
  std::uint64_t repair_memory_limit() const { return options.memory_limit / 2; }

  // Solves the stretches on `repairer` (a backend of its own on this one's device and kernels:
  // this one's slots hold the chunk under repair and the one before it, which the caller may
  // still be writing) into `postures` (dofs per frame) and `solves`, stretch after stretch in the
  // order given, each in its solving order. Returns where each stretch's frames begin, and after
  // them the frame count. The stretches go to the repairer in jobs of at most this backend's chunk
  // capacity in points, so that under a memory limit the repairer's half holds their inputs too; it
  // writes their IK outputs alone (the host has their targets: no decode).
  std::vector<std::uint64_t> solve_stretches(const JobPlan& job,
                                             const std::vector<ClipRepair>& clips,
                                             std::span<const Stretch> stretches,
                                             std::vector<double>& postures,
                                             std::vector<FrameSolve>& solves) {
    if (!repairer) {
      VulkanOptions own = options;
      own.memory_limit = repair_memory_limit();
      repairer.reset(new VulkanBackend(std::make_unique<Impl>(own, *this)));
    }
    const std::size_t dofs = job.ik->chain.dofs.size();
    const bool with_orientation = oriented(job);
    std::vector<std::uint64_t> first(stretches.size() + 1, 0);
    for (std::size_t k = 0; k < stretches.size(); ++k) first[k + 1] = first[k] + stretches[k].count;
    postures.resize(first.back() * dofs);
    solves.resize(first.back());
    for (std::size_t begin = 0, end = 0; begin < stretches.size(); begin = end) {
      for (end = begin + 1;
           end < stretches.size() && first[end + 1] - first[begin] <= chunks->point_capacity;) {
        ++end;
      }
      stretch_plan(job, clips, stretches.subspan(begin, end - begin), stretch_job);
      const JobPlan& plan = stretch_job;
      for (const ClipRange range : plan_chunks(plan.retarget, repairer->max_chunk_points(plan))) {
        const ChunkResult solved = repairer->run(plan, range, {.hand = false});
        if (gpu_seconds && repairer->last_gpu_seconds()) {
          *gpu_seconds += *repairer->last_gpu_seconds();
          repair_profile.gpu_seconds += *repairer->last_gpu_seconds();
        }
        ik_iterations += repairer->last_ik_iterations();
        repair_profile.iterations += repairer->last_ik_iterations();
        const std::uint64_t at = first[begin + range.first];
        const std::uint64_t count = first[begin + range.first + range.count] - at;
        std::copy_n(solved.joints.begin(), count * dofs,
                    postures.begin() + std::ptrdiff_t(at * dofs));
        for (std::uint64_t p = 0; p < count; ++p) {
          solves[at + p] = {
              .error = solved.ik_error[p],
              .orientation_error = with_orientation ? solved.ik_orientation_error[p] : 0.0,
              .status = static_cast<IkStatus>(solved.ik_status[p])};
        }
      }
    }
    return first;
  }

  // The repairs of solve_clip (repair_clip) for the chunk's clips with a frame the forward pass
  // missed, their anchors and stretches solved on the GPU in rounds, each round one step of
  // every clip with a repair under way (its next anchor, or the backward and forward stretches
  // of the anchor that converged in the round before), spliced on the host (repair::splice) and
  // written over the slot's mapped outputs.
  void repair_on_gpu(const JobPlan& job, ClipRange range, std::uint64_t base,
                     const ChunkResult& result) {
    const auto started = std::chrono::steady_clock::now();
    const RetargetPlan& plan = job.retarget;
    const std::span<std::uint8_t> statuses = chunks->statuses[slot];
    const ChainModel& chain = job.ik->chain;
    const std::size_t dofs = chain.dofs.size();
    const bool with_orientation = oriented(job);
    std::vector<ClipRepair> clips;
    for (std::uint64_t clip = range.first; clip < range.first + range.count; ++clip) {
      const std::uint64_t at = plan.clip_first_point(clip) - base;
      const std::uint32_t frames = plan.clip_frames(clip);
      if (std::none_of(statuses.begin() + std::ptrdiff_t(at + 1),
                       statuses.begin() + std::ptrdiff_t(at + frames),
                       [](std::uint8_t s) { return repair::missed(static_cast<IkStatus>(s)); })) {
        continue;
      }
      ClipRepair& c = clips.emplace_back();
      c.at = at;
      c.base = job.ik->target_base[plan.target_of(clip)];
      c.frame_time = plan.demo_frame_time[plan.demo_of(clip)];
      const Frame& frame = plan.target_frames[plan.target_of(clip)];
      const std::uint64_t local = plan.demo_first_point[plan.demo_of(clip)];
      c.targets.reserve(frames);  // growing them took the hard job 2% per wall second
      c.solves.reserve(frames);
      for (std::uint32_t f = 0; f < frames; ++f) {
        c.targets.push_back(decode(frame, plan.local_points[local + f]));
        c.solves.push_back(
            {.error = result.ik_error[at + f],
             .orientation_error = with_orientation ? result.ik_orientation_error[at + f] : 0.0,
             .status = static_cast<IkStatus>(statuses[at + f])});
      }
      c.joints.assign(result.joints.begin() + std::ptrdiff_t(at * dofs),
                      result.joints.begin() + std::ptrdiff_t((at + frames) * dofs));
      if (with_orientation) clip_orientations(plan, clip, c.orientations);
    }
    if (clips.empty()) return;
    repair_profile.clips = clips.size();

    const double reach = chain_reach(chain);
    const std::vector<double> rest = rest_posture(chain);
    const std::shared_ptr<const ReachMap> map = reach_map(chain);
    std::vector<double> spliced;
    std::vector<FrameSolve> spliced_solves;
    // Each round solves one step of every clip with a repair under way: the anchor of its next
    // repair, or the two stretches of an anchor that converged in the round before. A clip's
    // steps keep their order, so its result is the same as with anchors and stretches in rounds
    // of their own; its next anchor, after a failed anchor or a splice, goes in the next round.
    std::vector<Stretch> round, next;
    // What the stretches solved, stretch after stretch (solve_stretches), reused round to round.
    std::vector<double> postures;
    std::vector<FrameSolve> solves;
    const auto next_anchor = [&](std::size_t i) {
      ClipRepair& c = clips[i];
      const std::size_t at =
          c.cursor.candidate(c.targets, c.solves, job.ik->settings.repairs, reach, *map, c.base);
      if (at < c.solves.size()) next.push_back({i, at, 1, 1});
    };
    for (std::size_t i = 0; i < clips.size(); ++i) next_anchor(i);
    while (!next.empty()) {
      round.swap(next);
      next.clear();
      const std::vector<std::uint64_t> first = solve_stretches(job, clips, round, postures, solves);
      ++repair_profile.rounds;
      // An anchor is one frame solved forward; a repair's stretches are a pair, the backward one
      // first.
      for (std::size_t k = 0; k < round.size();) {
        ClipRepair& c = clips[round[k].clip];
        const std::size_t at = round[k].first;
        if (round[k].step > 0) {
          ++repair_profile.anchors;
          if (solves[first[k]].status == IkStatus::Converged) {
            ++repair_profile.anchors_converged;
            next.push_back({round[k].clip, at, -1, at + 1});
            next.push_back({round[k].clip, at, 1, c.solves.size() - at});
          } else {
            c.cursor.anchor_failed(c.targets[at]);
            next_anchor(round[k].clip);
          }
          ++k;
          continue;
        }
        // Frame f of the clip is frame at - f of the backward stretch, f - at of the forward one.
        const auto from_stretch = [&](std::size_t s, bool backward) {
          return [&, s, backward](std::size_t f, std::span<double> out) {
            const std::uint64_t i = first[s] + (backward ? at - f : f - at);
            std::copy_n(postures.begin() + std::ptrdiff_t(i * dofs), dofs, out.begin());
            return solves[i];
          };
        };
        repair_profile.stretch_frames += round[k].count + round[k + 1].count;
        const FrameSolve& anchor = solves[first[k]];
        if (anchor.status == IkStatus::Converged &&
            repair::splice(chain, c.frame_time, rest, ClipStart::Rest, c.joints, c.solves, at,
                           std::span<const double>(postures).subspan(first[k] * dofs, dofs), anchor,
                           spliced, spliced_solves, from_stretch(k, true),
                           from_stretch(k + 1, false))) {
          c.changed = true;
          ++repair_profile.splices_kept;
        }
        c.cursor.attempted();
        next_anchor(round[k].clip);
        k += 2;
      }
    }

    for (const ClipRepair& c : clips) repair_profile.anchors_ruled_out += c.cursor.ruled_out;
    // The spliced clips over the slot's outputs, which the result's spans show.
    auto* joints = reinterpret_cast<float*>(mapped(kOutJoints));
    auto* errors = reinterpret_cast<float*>(mapped(kOutErrors));
    auto* orientation_errors = reinterpret_cast<float*>(mapped(kOutOrientationErrors));
    for (const ClipRepair& c : clips) {
      if (!c.changed) continue;
      std::transform(c.joints.begin(), c.joints.end(), joints + c.at * dofs,
                     [](double v) { return static_cast<float>(v); });
      for (std::size_t f = 0; f < c.solves.size(); ++f) {
        errors[c.at + f] = static_cast<float>(c.solves[f].error);
        statuses[c.at + f] = static_cast<std::uint8_t>(c.solves[f].status);
        if (with_orientation) {
          orientation_errors[c.at + f] = static_cast<float>(c.solves[f].orientation_error);
        }
      }
    }
    host_outputs().flush();  // before the device writes these buffers again
    repair_profile.seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
  }

  // Points every slot's descriptor sets at its buffers; needed only after upload() or reserve()
  // allocated new ones, not per chunk.
  void write_descriptor_sets(const JobPlan& job) {
    for (std::uint32_t s = 0; s < kSlots; ++s) {
      const std::array<vk::Buffer, kBindingCount> buffers{
          inputs->arena.buffer(kInputPoints), inputs->arena.buffer(kInputFrames),
          clip_table(s, kChunkOrder), output(s, kOutHand)};
      retarget_sets.write(s, buffers);
      if (!job.ik) continue;
      const std::array<vk::Buffer, kIkBindingCount> ik_buffers{
          inputs->arena.buffer(kInputPoints),
          inputs->arena.buffer(kInputBases),
          clip_table(s, kIkOrder),
          inputs->arena.buffer(kInputChain),
          output(s, kOutJoints),
          output(s, kOutErrors),
          output(s, kOutStatuses),
          inputs->arena.buffer(kInputFrames),
          inputs->arena.buffer(kInputOrientations),
          inputs->arena.buffer(kInputRotations),
          output(s, kOutOrientationErrors),
          output(s, kOutIkQueue),
          output(s, kOutIkResumes),
          output(s, kOutIkSuspendedLists)};
      ik_sets->write(s, ik_buffers);
    }
    sets_stale = false;
  }

  // Retarget: work-groups of several clips, about points_per_group() points each; a subgroup
  // loads a demo's points once for all of its clips of that demo.
  void record_retarget(const vk::raii::CommandBuffer& cmd, const RetargetPlan& plan,
                       ClipRange range, std::uint32_t clip_count, std::uint64_t points) {
    const std::uint64_t mean_frames = std::max<std::uint64_t>(1, points / range.count);
    const std::uint32_t clips_per_group = static_cast<std::uint32_t>(
        std::clamp<std::uint64_t>(points_per_group() / mean_frames, 1, clip_count));
    const auto [groups_x, groups_y] =
        grid(context, (clip_count + clips_per_group - 1) / clips_per_group, clip_count);
    const gpu::RetargetPush push{clip_count,
                                 groups_x,
                                 clips_per_group,
                                 checked_u32(plan.target_count, "the number of targets"),
                                 static_cast<std::uint32_t>(plan.target_of(range.first)),
                                 0,
                                 0,
                                 0};
    const vkx::ComputePipeline& pipeline =
        kernels->retarget(context, groups_per_lane(context, mean_frames));
    cmd.bindPipeline(vk::PipelineBindPoint::eCompute, pipeline.pipeline());
    cmd.bindDescriptorSets(vk::PipelineBindPoint::eCompute, pipeline.layout(), 0,
                           retarget_sets.set(slot), nullptr);
    cmd.pushConstants<gpu::RetargetPush>(pipeline.layout(), vk::ShaderStageFlagBits::eCompute, 0,
                                         push);
    cmd.dispatch(groups_x, groups_y, 1);
  }

  // IK beside the retarget pass: it decodes the same hand targets itself (no barrier between the
  // two). Lanes take the clips from a queue in the order of the slot's IK table
  // (difficulty_order); at least one invocation per clip, so that every clip is taken even where
  // each lane takes only one. The dispatch runs `kernel` on a queue of clip_count clips: the clip
  // table itself (MASSREACH_IK_FRESH_CLIPS) or the suspended clips listed from resumed_first; it
  // lists the clips it suspends from suspended_first (IkPush).
  void record_ik(const vk::raii::CommandBuffer& cmd, const JobPlan& job, IkKernel kernel,
                 std::uint32_t clip_count, std::uint32_t resumed_first,
                 std::uint32_t suspended_first) {
    // The queue starts empty: zeroed on the device, before the kernel reads and writes it.
    cmd.fillBuffer(output(slot, kOutIkQueue), 0, VK_WHOLE_SIZE, 0);
    const vk::MemoryBarrier zeroed{
        .srcAccessMask = vk::AccessFlagBits::eTransferWrite,
        .dstAccessMask = vk::AccessFlagBits::eShaderRead | vk::AccessFlagBits::eShaderWrite};
    cmd.pipelineBarrier(vk::PipelineStageFlagBits::eTransfer,
                        vk::PipelineStageFlagBits::eComputeShader, {}, zeroed, nullptr, nullptr);
    const std::uint32_t local = ik_pipeline(kernel).local_size_x();
    const auto [groups_x, groups_y] = grid(context, (clip_count + local - 1) / local, clip_count);
    const std::uint32_t suspend_after =
        options.ik_suspend_after > 0 ? options.ik_suspend_after : ik_suspend_after(job);
    // At least 2: the first pass counts 1, and takes clips only below take_below.
    const std::uint32_t take_below = std::max(
        2u,
        std::min(options.ik_take_below > 0 ? options.ik_take_below : kIkTakeBelow, suspend_after));
    const std::uint32_t bounded_seeds = job.ik->settings.repairs == 0 ? 1 : 0;
    const gpu::IkPush push{
        clip_count, take_below, suspend_after, resumed_first, suspended_first, bounded_seeds, 0, 0};
    const vkx::ComputePipeline& pipeline = ik_pipeline(kernel);
    cmd.bindPipeline(vk::PipelineBindPoint::eCompute, pipeline.pipeline());
    cmd.bindDescriptorSets(vk::PipelineBindPoint::eCompute, pipeline.layout(), 0,
                           ik_sets->set(slot), nullptr);
    cmd.pushConstants<gpu::IkPush>(pipeline.layout(), vk::ShaderStageFlagBits::eCompute, 0, push);
    cmd.dispatch(groups_x, groups_y, 1);
  }

  // Checks the chunk's IK dispatch, just run with `kernel`. Where lavapipe's loop limit cut a clip
  // short (the plain kernel cannot suspend), the chunk's IK is solved again with suspension; then
  // one more dispatch resumes the clips the last one suspended, until none is. Each dispatch is
  // a submission of its own, waited for, ending with the host's reads of the chunk's `points`.
  void finish_ik(const JobPlan& job, IkKernel kernel, std::uint32_t clip_count,
                 std::uint64_t points) {
    const std::uint32_t list = static_cast<std::uint32_t>(chunks->clip_capacity);
    std::uint32_t queued = clip_count;
    std::uint32_t written_list = 0;  // where the dispatch just run listed the clips it suspended
    for (;;) {
      const auto& queue = *reinterpret_cast<const gpu::IkQueueGpu*>(mapped(kOutIkQueue));
      ik_iterations += queue.iterations;
      std::uint32_t resumed_first = MASSREACH_IK_FRESH_CLIPS;
      if (queue.finished_clips + queue.suspended_clips == queued) {
        if (queue.suspended_clips == 0) return;
        queued = queue.suspended_clips;
        resumed_first = written_list;
        written_list = written_list == 0 ? list : 0;
        kernel = IkKernel::Resuming;
      } else if (kernel == IkKernel::Plain) {
        queued = clip_count;
        kernel = IkKernel::Suspending;
      } else {
        throw Error("the IK kernel finished " + std::to_string(queue.finished_clips) + " of " +
                    std::to_string(queued) +
                    " clips: one frame's loops were cut short (lavapipe ends every loop of an "
                    "invocation after 65535 passes; fewer than max_iterations " +
                    std::to_string(job.ik->settings.max_iterations) +
                    " fit), and the CPU reference has no such limit");
      }
      const vk::raii::CommandBuffer& cmd = submission.begin();
      // The last dispatch's outputs and lists, before this one zeroes the queue and reads them.
      vkx::compute_barrier(
          cmd, vk::PipelineStageFlagBits::eTransfer | vk::PipelineStageFlagBits::eComputeShader,
          vk::AccessFlagBits::eTransferWrite | vk::AccessFlagBits::eShaderRead |
              vk::AccessFlagBits::eShaderWrite);
      record_ik(cmd, job, kernel, queued, resumed_first, written_list);
      record_host_reads(cmd, points);
      submission.submit_and_wait();
      if (gpu_seconds && submission.gpu_seconds()) *gpu_seconds += *submission.gpu_seconds();
      host_outputs().invalidate();
    }
  }

  VulkanOptions options;
  vkx::Context context;
  std::shared_ptr<Kernels> kernels;  // declared after the context, so destroyed before its device
  // retarget.comp with the most groups per lane, whose layout (every variant's) the descriptor sets
  // are made with.
  const vkx::ComputePipeline& retarget;
  vkx::DescriptorSets retarget_sets;
  vkx::Submission submission;
  bool device_local;            // VulkanOptions::buffers, resolved for the device
  bool solves_repairs = false;  // the repairs' own backend (repairs)
  std::optional<vkx::DescriptorSets> ik_sets;
  IkChainConstants ik_constants;  // the prepared chain's (prepare_ik)
  std::optional<Inputs> inputs;
  std::optional<Chunks> chunks;
  std::optional<Chunks> retired;  // replaced by reserve(), kept one call for the previous result
  std::uint32_t slot = 0;
  bool with_hand = true;                // whether the run under way writes the hand
  std::vector<std::uint32_t> ik_order;  // difficulty_order() of the chunk run last
  std::optional<double> gpu_seconds;
  std::uint64_t ik_iterations = 0;                 // last_ik_iterations
  RepairProfile repair_profile;                    // last_repair_profile
  std::unique_ptr<VulkanBackend> repairer;         // solves repairs' stretches (repair_on_gpu)
  JobPlan stretch_job;                             // the repair round's (stretch_plan)
  std::optional<vkx::MemoryCharge> repair_memory;  // the repairer's part of the memory limit
  std::uint64_t fitted_for = 0;  // PlanIdentity of the job fit_chunk_limit() sized buffers for
  std::uint64_t fitted_points = 0;
  bool sets_stale = true;  // descriptor sets not yet pointed at the current buffers
};

VulkanBackend::VulkanBackend(const VulkanOptions& options)
    : impl_(std::make_unique<Impl>(options)) {}

VulkanBackend::VulkanBackend(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}

VulkanBackend::~VulkanBackend() = default;

std::string VulkanBackend::device_name() const {
  return impl_->context.info().name;
}

std::uint64_t VulkanBackend::memory_in_use() const {
  const std::uint64_t own = impl_->context.allocated();
  // The part held for the repairer is its allocations' limit, not an allocation.
  const std::uint64_t held = impl_->repair_memory ? impl_->repair_memory_limit() : 0;
  return own - held + (impl_->repairer ? impl_->repairer->memory_in_use() : 0);
}

std::uint64_t VulkanBackend::max_chunk_points(const JobPlan& plan) const {
  return impl_->fit_chunk_limit(plan);
}

ChunkResult VulkanBackend::run_chunk(const JobPlan& plan, ClipRange clips,
                                     const OutputSelection& wanted) {
  return impl_->run(plan, clips, wanted);
}

std::optional<double> VulkanBackend::last_gpu_seconds() const {
  return impl_->gpu_seconds;
}

std::uint64_t VulkanBackend::last_ik_iterations() const {
  return impl_->ik_iterations;
}

const RepairProfile& VulkanBackend::last_repair_profile() const {
  return impl_->repair_profile;
}

const DeviceInfo& VulkanBackend::device_info() const {
  return impl_->context.info();
}

bool VulkanBackend::validation_enabled() const {
  return impl_->context.validation_enabled();
}

std::uint32_t VulkanBackend::work_group_size() const {
  return impl_->kernels->work_group_size;
}

bool VulkanBackend::device_local_buffers() const {
  return impl_->device_local;
}

std::unique_ptr<Backend> make_vulkan_backend(const VulkanOptions& options) {
  return std::make_unique<VulkanBackend>(options);
}

}  // namespace massreach
