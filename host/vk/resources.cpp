#include "vk/resources.hpp"

#include <algorithm>
#include <string>

namespace massreach::vkx {

namespace {

Submission::FaultHook g_fault_hook = nullptr;

vk::DeviceSize align_up(vk::DeviceSize value, vk::DeviceSize alignment) {
  return (value + alignment - 1) / alignment * alignment;
}

// The first memory type allowed by `type_bits` that has all of the first satisfiable flag set in
// `preferences` (best first).
std::optional<std::uint32_t> pick_memory_type(
    const vk::PhysicalDeviceMemoryProperties& memory, std::uint32_t type_bits,
    std::initializer_list<vk::MemoryPropertyFlags> preferences) {
  for (const vk::MemoryPropertyFlags wanted : preferences) {
    for (std::uint32_t i = 0; i < memory.memoryTypeCount; ++i) {
      if ((type_bits & (1u << i)) != 0 &&
          (memory.memoryTypes[i].propertyFlags & wanted) == wanted) {
        return i;
      }
    }
  }
  return std::nullopt;
}

}  // namespace

BufferArena::BufferArena(const Context& context, std::span<const vk::DeviceSize> sizes,
                         MemoryUse use)
    : sizes_(sizes.begin(), sizes.end()), device_(&context.device()) {
  const vk::raii::Device& device = context.device();
  std::uint32_t type_bits = ~0u;
  vk::DeviceSize total = 0;
  for (const vk::DeviceSize size : sizes) {
    const vk::BufferCreateInfo info{
        .size = std::max<vk::DeviceSize>(size, 4),  // zero-sized buffers are invalid
        .usage = vk::BufferUsageFlagBits::eStorageBuffer | vk::BufferUsageFlagBits::eTransferSrc |
                 vk::BufferUsageFlagBits::eTransferDst,
        .sharingMode = vk::SharingMode::eExclusive,
    };
    buffers_.push_back(guarded([&] { return vk::raii::Buffer(device, info); }));
    const vk::MemoryRequirements req = buffers_.back().getMemoryRequirements();
    type_bits &= req.memoryTypeBits;
    total = align_up(total, req.alignment);
    offsets_.push_back(total);
    total += req.size;
  }
  using F = vk::MemoryPropertyFlagBits;
  const auto visible = vk::MemoryPropertyFlags(F::eHostVisible);
  const auto coherent = F::eHostVisible | F::eHostCoherent;
  const auto cached = F::eHostVisible | F::eHostCached;
  const auto type = use == MemoryUse::Readback
                        ? pick_memory_type(context.memory(), type_bits,
                                           {coherent | F::eHostCached, cached, coherent, visible})
                    : use == MemoryUse::Upload
                        ? pick_memory_type(context.memory(), type_bits, {coherent, visible})
                        : pick_memory_type(context.memory(), type_bits,
                                           {vk::MemoryPropertyFlags(F::eDeviceLocal)});
  if (!type) {
    throw VulkanError("vkAllocateMemory",
                      use == MemoryUse::DeviceLocal
                          ? "no device-local memory type fits the buffers"
                          : "no host-visible memory type fits the buffers",
                      "BufferArena");
  }
  if (total > context.max_allocation_size()) {
    throw VulkanError("vkAllocateMemory",
                      std::to_string(total) + " bytes exceed maxMemoryAllocationSize " +
                          std::to_string(context.max_allocation_size()),
                      "BufferArena");
  }
  // An unmapped (device-local) arena has no host writes to flush nor device writes to invalidate.
  coherent_ = use == MemoryUse::DeviceLocal || (context.memory().memoryTypes[*type].propertyFlags &
                                                F::eHostCoherent) == F::eHostCoherent;
  charge_ = MemoryCharge(context, total);
  try {
    memory_ = vk::raii::DeviceMemory(
        device, vk::MemoryAllocateInfo{.allocationSize = total, .memoryTypeIndex = *type});
  } catch (const vk::SystemError& e) {
    const auto result = static_cast<vk::Result>(e.code().value());
    if (result == vk::Result::eErrorOutOfDeviceMemory ||
        result == vk::Result::eErrorOutOfHostMemory) {
      throw DeviceOutOfMemory("vkAllocateMemory", vk::to_string(result), "BufferArena");
    }
    rethrow(e, std::source_location::current());
  }
  for (std::size_t i = 0; i < buffers_.size(); ++i) {
    guarded([&] { buffers_[i].bindMemory(*memory_, offsets_[i]); });
  }
  if (use != MemoryUse::DeviceLocal) {
    base_ = static_cast<std::byte*>(guarded([&] { return memory_.mapMemory(0, VK_WHOLE_SIZE); }));
  }
}

void BufferArena::flush() const {
  if (coherent_) return;
  guarded([&] {
    device_->flushMappedMemoryRanges(
        vk::MappedMemoryRange{.memory = *memory_, .offset = 0, .size = VK_WHOLE_SIZE});
  });
}

void BufferArena::invalidate() const {
  if (coherent_) return;
  guarded([&] {
    device_->invalidateMappedMemoryRanges(
        vk::MappedMemoryRange{.memory = *memory_, .offset = 0, .size = VK_WHOLE_SIZE});
  });
}

ComputePipeline::ComputePipeline(const Context& context, std::span<const std::uint32_t> spirv,
                                 std::uint32_t bindings, std::uint32_t push_bytes,
                                 std::uint32_t local_size_x,
                                 std::span<const std::uint32_t> constants)
    : bindings_(bindings), local_size_x_(local_size_x) {
  const vk::raii::Device& device = context.device();
  std::vector<vk::DescriptorSetLayoutBinding> layout_bindings;
  for (std::uint32_t b = 0; b < bindings; ++b) {
    layout_bindings.push_back({.binding = b,
                               .descriptorType = vk::DescriptorType::eStorageBuffer,
                               .descriptorCount = 1,
                               .stageFlags = vk::ShaderStageFlagBits::eCompute});
  }
  set_layout_ = guarded([&] {
    return vk::raii::DescriptorSetLayout(
        device, vk::DescriptorSetLayoutCreateInfo{
                    .bindingCount = static_cast<std::uint32_t>(layout_bindings.size()),
                    .pBindings = layout_bindings.data()});
  });
  const vk::PushConstantRange push{
      .stageFlags = vk::ShaderStageFlagBits::eCompute, .offset = 0, .size = push_bytes};
  const vk::DescriptorSetLayout set_layout = *set_layout_;
  layout_ = guarded([&] {
    return vk::raii::PipelineLayout(
        device, vk::PipelineLayoutCreateInfo{.setLayoutCount = 1,
                                             .pSetLayouts = &set_layout,
                                             .pushConstantRangeCount = push_bytes > 0 ? 1u : 0u,
                                             .pPushConstantRanges = &push});
  });
  const vk::raii::ShaderModule module = guarded([&] {
    return vk::raii::ShaderModule(
        device, vk::ShaderModuleCreateInfo{.codeSize = spirv.size_bytes(), .pCode = spirv.data()});
  });
  std::vector<std::uint32_t> values{local_size_x};
  values.insert(values.end(), constants.begin(), constants.end());
  std::vector<vk::SpecializationMapEntry> entries;
  for (std::uint32_t id = 0; id < values.size(); ++id) {
    entries.push_back({.constantID = id,
                       .offset = id * std::uint32_t{sizeof(std::uint32_t)},
                       .size = sizeof(std::uint32_t)});
  }
  const vk::SpecializationInfo specialization{
      .mapEntryCount = static_cast<std::uint32_t>(entries.size()),
      .pMapEntries = entries.data(),
      .dataSize = values.size() * sizeof(std::uint32_t),
      .pData = values.data()};
  const vk::ComputePipelineCreateInfo info{
      .stage = {.stage = vk::ShaderStageFlagBits::eCompute,
                .module = *module,
                .pName = "main",
                .pSpecializationInfo = &specialization},
      .layout = *layout_,
  };
  pipeline_ = guarded([&] { return vk::raii::Pipeline(device, nullptr, info); });
}

DescriptorSets::DescriptorSets(const Context& context, const ComputePipeline& pipeline,
                               std::uint32_t sets)
    : device_(&context.device()) {
  const vk::DescriptorPoolSize size{.type = vk::DescriptorType::eStorageBuffer,
                                    .descriptorCount = pipeline.bindings() * sets};
  pool_ = guarded([&] {
    return vk::raii::DescriptorPool(
        *device_,
        vk::DescriptorPoolCreateInfo{// vk::raii frees each set it owns.
                                     .flags = vk::DescriptorPoolCreateFlagBits::eFreeDescriptorSet,
                                     .maxSets = sets,
                                     .poolSizeCount = 1,
                                     .pPoolSizes = &size});
  });
  const std::vector<vk::DescriptorSetLayout> layouts(sets, pipeline.set_layout());
  sets_ = guarded([&] {
    return device_->allocateDescriptorSets(vk::DescriptorSetAllocateInfo{
        .descriptorPool = *pool_, .descriptorSetCount = sets, .pSetLayouts = layouts.data()});
  });
}

void DescriptorSets::write(std::size_t i, std::span<const vk::Buffer> buffers) const {
  std::vector<vk::DescriptorBufferInfo> infos;
  for (const vk::Buffer buffer : buffers) {
    infos.push_back({.buffer = buffer, .offset = 0, .range = VK_WHOLE_SIZE});
  }
  std::vector<vk::WriteDescriptorSet> writes;
  for (std::uint32_t b = 0; b < infos.size(); ++b) {
    writes.push_back({.dstSet = *sets_[i],
                      .dstBinding = b,
                      .descriptorCount = 1,
                      .descriptorType = vk::DescriptorType::eStorageBuffer,
                      .pBufferInfo = &infos[b]});
  }
  device_->updateDescriptorSets(writes, nullptr);
}

Submission::Submission(const Context& context) : context_(&context) {
  const vk::raii::Device& device = context.device();
  pool_ = guarded([&] {
    return vk::raii::CommandPool(
        device,
        vk::CommandPoolCreateInfo{.flags = vk::CommandPoolCreateFlagBits::eResetCommandBuffer,
                                  .queueFamilyIndex = context.queue_family()});
  });
  command_ = guarded([&] {
    return std::move(vk::raii::CommandBuffers(
        device, vk::CommandBufferAllocateInfo{.commandPool = *pool_,
                                              .level = vk::CommandBufferLevel::ePrimary,
                                              .commandBufferCount = 1})[0]);
  });
  fence_ = guarded([&] { return vk::raii::Fence(device, vk::FenceCreateInfo{}); });
  if (context.timestamp_valid_bits() > 0) {
    timestamps_ = guarded([&] {
      return vk::raii::QueryPool(
          device, vk::QueryPoolCreateInfo{.queryType = vk::QueryType::eTimestamp, .queryCount = 2});
    });
  }
}

const vk::raii::CommandBuffer& Submission::begin() {
  command_.reset();
  guarded([&] {
    command_.begin(
        vk::CommandBufferBeginInfo{.flags = vk::CommandBufferUsageFlagBits::eOneTimeSubmit});
  });
  if (timestamps_) {
    command_.resetQueryPool(**timestamps_, 0, 2);
    command_.writeTimestamp(vk::PipelineStageFlagBits::eTopOfPipe, **timestamps_, 0);
  }
  return command_;
}

void Submission::submit_and_wait() {
  if (timestamps_) {
    command_.writeTimestamp(vk::PipelineStageFlagBits::eBottomOfPipe, **timestamps_, 1);
  }
  guarded([&] { command_.end(); });
  if (g_fault_hook != nullptr && g_fault_hook())
    check(vk::Result::eErrorDeviceLost, "vkQueueSubmit");
  const vk::CommandBuffer command = *command_;
  guarded([&] {
    context_->queue().submit(vk::SubmitInfo{.commandBufferCount = 1, .pCommandBuffers = &command},
                             *fence_);
  });
  const vk::Result waited =
      guarded([&] { return context_->device().waitForFences(*fence_, VK_TRUE, UINT64_MAX); });
  check(waited, "vkWaitForFences");
  context_->device().resetFences(*fence_);
  gpu_seconds_.reset();
  if (timestamps_) {
    // The fence has signalled, so the results are available; eWait only guards against drivers
    // that publish them late.
    const auto [result, ticks] = guarded([&] {
      return timestamps_->getResults<std::uint64_t>(
          0, 2, 2 * sizeof(std::uint64_t), sizeof(std::uint64_t),
          vk::QueryResultFlagBits::e64 | vk::QueryResultFlagBits::eWait);
    });
    check(result, "vkGetQueryPoolResults");
    const std::uint32_t bits = context_->timestamp_valid_bits();
    const std::uint64_t mask = bits >= 64 ? ~0ull : (1ull << bits) - 1;
    const std::uint64_t delta = (ticks[1] - ticks[0]) & mask;
    gpu_seconds_ =
        static_cast<double>(delta) * context_->properties().limits.timestampPeriod * 1e-9;
  }
}

void Submission::set_fault_hook_for_testing(FaultHook hook) {
  g_fault_hook = hook;
}

void compute_barrier(const vk::raii::CommandBuffer& command, vk::PipelineStageFlags dst_stage,
                     vk::AccessFlags dst_access) {
  const vk::MemoryBarrier barrier{.srcAccessMask = vk::AccessFlagBits::eShaderWrite,
                                  .dstAccessMask = dst_access};
  command.pipelineBarrier(vk::PipelineStageFlagBits::eComputeShader, dst_stage, {}, barrier,
                          nullptr, nullptr);
}

}  // namespace massreach::vkx
