#pragma once
// Instance, device choice and logical device. This is one of the few headers that include
// vulkan_raii.hpp (it compiles slowly): only host/vk/*.cpp include it.
#include <cstdint>
#include <memory>
#include <optional>
#include <source_location>
#include <string>
#include <vector>

// We open the loader ourselves (MASSREACH_VULKAN_LIBRARY may name another one) and hand
// vk::raii::Context its vkGetInstanceProcAddr, which needs the loader tool off. The setting changes
// vk::raii::Context's definition, so every translation unit must get Vulkan-Hpp through here.
#ifdef VULKAN_HPP
#error "include Vulkan-Hpp only through vk/context.hpp"
#endif
#define VULKAN_HPP_ENABLE_DYNAMIC_LOADER_TOOL 0
// massreach_core builds with it; other targets (tests) get the same struct definitions here.
#ifndef VULKAN_HPP_NO_CONSTRUCTORS
#define VULKAN_HPP_NO_CONSTRUCTORS
#endif
#include <vulkan/vulkan_raii.hpp>

#include "massreach/vulkan.hpp"

namespace massreach::vkx {

// The environment variable `name`, or empty when it is unset.
std::string env(const char* name);

// Storage buffers the IK kernel binds (shaders/ik.comp): a device must offer as many per stage.
inline constexpr std::uint32_t kIkStorageBuffers = 14;

// Throws VulkanError naming the call, the result and the caller's place unless `result` is success.
void check(vk::Result result, const char* call,
           std::source_location where = std::source_location::current());

[[noreturn]] void rethrow(const vk::SystemError& e, const std::source_location& where);

// Runs `f`, turning a vk::SystemError (vk::raii's failure report, named after the call) into a
// VulkanError that also says where in massreach it happened.
template <class F>
decltype(auto) guarded(F&& f, std::source_location where = std::source_location::current()) {
  try {
    return f();
  } catch (const vk::SystemError& e) {
    rethrow(e, where);
  }
}

// The device choice on its own (pure, so tests can feed it made-up devices): fills each device's
// `chosen` and `reason` and returns the chosen index. `unusable[i]` says why device i cannot run
// massreach ("Vulkan 1.0 only"), empty if it can. The override is an index or a case-insensitive
// name substring. Throws VulkanUnavailable when nothing is usable, Error when the override
// matches no usable device (the message lists them).
std::uint32_t choose_device(std::vector<DeviceInfo>& devices,
                            const std::vector<std::string>& unusable,
                            const std::string& override_text);

// The opened loader library; closes it last.
class LoaderLibrary {
 public:
  LoaderLibrary();
  ~LoaderLibrary();
  LoaderLibrary(const LoaderLibrary&) = delete;
  LoaderLibrary& operator=(const LoaderLibrary&) = delete;
  PFN_vkGetInstanceProcAddr get_instance_proc_addr() const { return get_instance_proc_addr_; }

 private:
  void* handle_ = nullptr;
  PFN_vkGetInstanceProcAddr get_instance_proc_addr_ = nullptr;
};

// A headless instance (no surface extensions) with the validation layer and its messenger when
// asked for, and the device choice made once from its physical devices.
class Instance {
 public:
  explicit Instance(const VulkanOptions& options);
  Instance(const Instance&) = delete;
  Instance& operator=(const Instance&) = delete;

  const vk::raii::Instance& instance() const { return instance_; }
  bool validation_enabled() const { return messenger_.has_value(); }
  const std::vector<DeviceInfo>& devices() const { return devices_; }
  std::uint32_t chosen() const { return chosen_; }
  const vk::raii::PhysicalDevice& chosen_physical() const { return physical_[chosen_]; }

 private:
  LoaderLibrary library_;
  vk::raii::Context context_;
  vk::raii::Instance instance_{nullptr};
  std::optional<vk::raii::DebugUtilsMessengerEXT> messenger_;
  std::vector<vk::raii::PhysicalDevice> physical_;
  std::vector<DeviceInfo> devices_;
  std::uint32_t chosen_ = 0;
};

// The chosen device with one compute queue and the limits the backend plans with, and the device
// memory bookkeeping of one backend. Backends on one device (a job's and its repairs') share the
// instance, device and queue, each with a Context of its own.
class Context {
 public:
  explicit Context(const VulkanOptions& options);
  // On `same_device`'s instance, device and queue, with bookkeeping of its own against
  // `memory_limit` (0: none).
  Context(const Context& same_device, vk::DeviceSize memory_limit);
  Context(const Context&) = delete;
  Context& operator=(const Context&) = delete;

  const vk::raii::Device& device() const { return shared_->device; }
  const vk::raii::Queue& queue() const { return shared_->queue; }
  std::uint32_t queue_family() const { return shared_->queue_family; }
  const vk::PhysicalDeviceProperties& properties() const { return shared_->properties; }
  const vk::PhysicalDeviceMemoryProperties& memory() const { return shared_->memory; }
  // Largest single allocation (maintenance3, core in 1.1).
  vk::DeviceSize max_allocation_size() const { return shared_->max_allocation_size; }
  // 0 when the queue cannot write timestamps.
  std::uint32_t timestamp_valid_bits() const { return shared_->timestamp_valid_bits; }
  const DeviceInfo& info() const { return shared_->instance.devices()[shared_->instance.chosen()]; }
  bool validation_enabled() const { return shared_->instance.validation_enabled(); }

  // Device memory bookkeeping against VulkanOptions::memory_limit: charge() throws
  // DeviceOutOfMemory when `bytes` more would exceed it; release() gives them back.
  void charge(vk::DeviceSize bytes) const;
  void release(vk::DeviceSize bytes) const { allocated_ -= bytes; }
  vk::DeviceSize allocated() const { return allocated_; }

 private:
  struct Shared {
    explicit Shared(const VulkanOptions& options);
    Instance instance;
    vk::PhysicalDeviceProperties properties;
    vk::PhysicalDeviceMemoryProperties memory;
    vk::DeviceSize max_allocation_size = 0;
    std::uint32_t queue_family = 0;
    std::uint32_t timestamp_valid_bits = 0;
    vk::raii::Device device{nullptr};
    vk::raii::Queue queue{nullptr};
  };
  std::shared_ptr<const Shared> shared_;
  vk::DeviceSize memory_limit_ = 0;
  mutable vk::DeviceSize allocated_ = 0;  // one backend per context, used from one thread
};

}  // namespace massreach::vkx
