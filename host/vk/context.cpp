#include "vk/context.hpp"

#include <dlfcn.h>
#include <link.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cctype>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

namespace massreach {

namespace {

std::atomic<std::uint64_t> g_validation_messages{0};

#if defined(__SANITIZE_ADDRESS__)
// Mesa's lavapipe (22.3, on some CPUs) keeps a 128-byte allocation made once at start-up in a
// static of its own. Once the loader unloads the driver at exit, LeakSanitizer no longer sees that
// static and reports the allocation as leaked, from an unnamed module that no suppression can
// match. So the sanitized build keeps every loaded Vulkan driver mapped to the end: real leaks,
// ours or the drivers' while loaded, are still reported.
void keep_drivers_loaded() {
  std::vector<std::string> drivers;
  dl_iterate_phdr(
      [](dl_phdr_info* info, std::size_t, void* found) {
        const std::string_view name = info->dlpi_name != nullptr ? info->dlpi_name : "";
        if (name.find("/libvulkan_") != std::string_view::npos) {
          static_cast<std::vector<std::string>*>(found)->emplace_back(name);
        }
        return 0;
      },
      &drivers);
  // Not inside the iteration, which holds the dynamic linker's lock.
  for (const std::string& driver : drivers)
    dlopen(driver.c_str(), RTLD_NOW | RTLD_NOLOAD | RTLD_NODELETE);
}
#endif

// Only the layer's validation (and performance) messages arrive here: the messenger does not
// subscribe to general messages, which are the loader's notices, not findings.
VKAPI_ATTR VkBool32 VKAPI_CALL on_validation_message(
    VkDebugUtilsMessageSeverityFlagBitsEXT severity, VkDebugUtilsMessageTypeFlagsEXT,
    const VkDebugUtilsMessengerCallbackDataEXT* data, void*) {
  g_validation_messages.fetch_add(1);
  const bool error = (severity & VK_DEBUG_UTILS_MESSAGE_SEVERITY_ERROR_BIT_EXT) != 0;
  std::fprintf(stderr, "massreach: vulkan validation %s: %s\n", error ? "error" : "warning",
               data != nullptr && data->pMessage != nullptr ? data->pMessage : "(no message)");
  return VK_FALSE;  // the spec asks callbacks to let the call proceed
}

std::string place_of(const std::source_location& where) {
  return std::filesystem::path(where.file_name()).filename().string() + ":" +
         std::to_string(where.line()) + " (" + where.function_name() + ")";
}

std::string version_string(std::uint32_t v) {
  return std::to_string(VK_API_VERSION_MAJOR(v)) + "." + std::to_string(VK_API_VERSION_MINOR(v)) +
         "." + std::to_string(VK_API_VERSION_PATCH(v));
}

const char* type_name(vk::PhysicalDeviceType type) {
  switch (type) {
    case vk::PhysicalDeviceType::eDiscreteGpu:
      return "discrete GPU";
    case vk::PhysicalDeviceType::eIntegratedGpu:
      return "integrated GPU";
    case vk::PhysicalDeviceType::eVirtualGpu:
      return "virtual GPU";
    case vk::PhysicalDeviceType::eCpu:
      return "CPU";
    default:
      return "other";
  }
}

std::string lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

bool has_extension(const std::vector<vk::ExtensionProperties>& extensions, const char* name) {
  return std::any_of(extensions.begin(), extensions.end(), [&](const vk::ExtensionProperties& e) {
    return std::strcmp(e.extensionName, name) == 0;
  });
}

// Prefers a compute-only family (a dedicated compute queue on GPUs that have one).
std::optional<std::uint32_t> compute_family(
    const std::vector<vk::QueueFamilyProperties>& families) {
  std::optional<std::uint32_t> any;
  for (std::uint32_t i = 0; i < families.size(); ++i) {
    const auto flags = families[i].queueFlags;
    if (!(flags & vk::QueueFlagBits::eCompute) || families[i].queueCount == 0) continue;
    if (!(flags & vk::QueueFlagBits::eGraphics)) return i;
    if (!any) any = i;
  }
  return any;
}

std::string device_list(const std::vector<DeviceInfo>& devices) {
  std::string s;
  for (const DeviceInfo& d : devices) {
    s += "\n  " + std::to_string(d.index) + ": " + d.name + " (" + d.type + ", Vulkan " +
         d.api_version + ")";
    if (!d.reason.empty()) s += ": " + d.reason;
  }
  return s.empty() ? "\n  (none)" : s;
}

// Lower is better: discrete > integrated > virtual > CPU > other.
int type_rank(const std::string& type) {
  static const std::array<const char*, 4> order{"discrete GPU", "integrated GPU", "virtual GPU",
                                                "CPU"};
  const auto it = std::find(order.begin(), order.end(), type);
  return static_cast<int>(it - order.begin());
}

}  // namespace

namespace vkx {

std::string env(const char* name) {
  const char* value = std::getenv(name);
  return value != nullptr ? value : "";
}

std::uint32_t choose_device(std::vector<DeviceInfo>& devices,
                            const std::vector<std::string>& unusable,
                            const std::string& override_text) {
  std::vector<bool> matches(devices.size(), true);
  std::string match_kind;
  if (!override_text.empty()) {
    const bool is_index = std::all_of(override_text.begin(), override_text.end(), [](char c) {
      return std::isdigit(static_cast<unsigned char>(c));
    });
    match_kind = is_index ? "index" : "name";
    for (std::size_t i = 0; i < devices.size(); ++i) {
      matches[i] = is_index
                       ? std::to_string(i) == override_text
                       : lower(devices[i].name).find(lower(override_text)) != std::string::npos;
    }
  }
  std::optional<std::uint32_t> best;
  for (std::uint32_t i = 0; i < devices.size(); ++i) {
    if (!matches[i] || !unusable[i].empty()) continue;
    if (!best || type_rank(devices[i].type) < type_rank(devices[*best].type)) best = i;
  }
  for (std::uint32_t i = 0; i < devices.size(); ++i) {
    if (!unusable[i].empty()) {
      devices[i].reason = "passed over: " + unusable[i];
    } else if (!matches[i]) {
      devices[i].reason = "passed over: does not match the override \"" + override_text + "\"";
    }
  }
  const std::string source =
      "the device override \"" + override_text + "\" (by " + match_kind + ")";
  if (!best) {
    if (override_text.empty()) {
      throw VulkanUnavailable("no Vulkan device can run massreach:" + device_list(devices));
    }
    const bool any_match = std::find(matches.begin(), matches.end(), true) != matches.end();
    throw Error(source +
                (any_match ? " matches only devices that cannot run massreach:"
                           : " matches no device; the devices are:") +
                device_list(devices));
  }
  const DeviceInfo& winner = devices[*best];
  for (std::uint32_t i = 0; i < devices.size(); ++i) {
    if (i == *best || !devices[i].reason.empty()) continue;
    devices[i].reason = type_rank(devices[i].type) > type_rank(devices[*best].type)
                            ? "passed over: " + devices[i].type + " ranks below " + winner.type +
                                  " " + std::to_string(*best) + " \"" + winner.name + "\""
                            : "passed over: ranks the same as " + std::to_string(*best) + " \"" +
                                  winner.name + "\", which comes first";
  }
  devices[*best].chosen = true;
  devices[*best].reason = override_text.empty()
                              ? "chosen: " + winner.type + ", the highest-ranked usable device"
                              : "chosen: matches " + source;
  return *best;
}

void rethrow(const vk::SystemError& e, const std::source_location& where) {
  // vk::raii names the failing function in what() ("vk::raii::Device::createBuffer: ...").
  const std::string what = e.what();
  const auto colon =
      what.find(':', what.rfind("::") == std::string::npos ? 0 : what.rfind("::") + 2);
  const std::string call = colon == std::string::npos ? what : what.substr(0, colon);
  throw VulkanError(call, vk::to_string(static_cast<vk::Result>(e.code().value())),
                    place_of(where));
}

void check(vk::Result result, const char* call, std::source_location where) {
  if (result != vk::Result::eSuccess)
    throw VulkanError(call, vk::to_string(result), place_of(where));
}

LoaderLibrary::LoaderLibrary() {
  // MASSREACH_VULKAN_LIBRARY names another loader (tests point it at a missing file).
  const std::string custom = env("MASSREACH_VULKAN_LIBRARY");
  const std::vector<std::string> names =
      custom.empty() ? std::vector<std::string>{"libvulkan.so.1", "libvulkan.so"}
                     : std::vector<std::string>{custom};
  std::string errors;
  for (const std::string& name : names) {
    handle_ = dlopen(name.c_str(), RTLD_NOW | RTLD_LOCAL);
    if (handle_ != nullptr) break;
    const char* why = dlerror();
    errors += "\n  " + (why != nullptr ? std::string(why) : name);
  }
  if (handle_ == nullptr) throw VulkanUnavailable("cannot open the Vulkan loader:" + errors);
  get_instance_proc_addr_ =
      reinterpret_cast<PFN_vkGetInstanceProcAddr>(dlsym(handle_, "vkGetInstanceProcAddr"));
  if (get_instance_proc_addr_ == nullptr) {
    dlclose(handle_);
    throw VulkanUnavailable("the Vulkan loader has no vkGetInstanceProcAddr");
  }
}

LoaderLibrary::~LoaderLibrary() {
  dlclose(handle_);
}

Instance::Instance(const VulkanOptions& options) : context_(library_.get_instance_proc_addr()) {
#if defined(__x86_64__) || defined(__i386__)
  if (options.wide_lavapipe_vectors && __builtin_cpu_supports("avx512f")) {
    setenv("LP_NATIVE_VECTOR_WIDTH", "512", /*overwrite=*/0);
  }
#endif
  const bool want_validation = options.validation || env("MASSREACH_VALIDATION") == "1";
  const auto layers = guarded([&] { return context_.enumerateInstanceLayerProperties(); });
  const bool have_layer =
      std::any_of(layers.begin(), layers.end(), [](const vk::LayerProperties& l) {
        return std::strcmp(l.layerName, "VK_LAYER_KHRONOS_validation") == 0;
      });
  if (want_validation && !have_layer) {
    std::fprintf(stderr,
                 "massreach: validation asked for, but VK_LAYER_KHRONOS_validation is not "
                 "installed; running without it\n");
  }
  const bool validation = want_validation && have_layer;
  const auto extensions = guarded([&] { return context_.enumerateInstanceExtensionProperties(); });

  std::vector<const char*> layer_names;
  std::vector<const char*> extension_names;
  vk::InstanceCreateFlags flags;
  // Portability drivers (MoltenVK) are listed only when asked for; they are Vulkan 1.1+ too.
  if (has_extension(extensions, VK_KHR_PORTABILITY_ENUMERATION_EXTENSION_NAME)) {
    extension_names.push_back(VK_KHR_PORTABILITY_ENUMERATION_EXTENSION_NAME);
    flags |= vk::InstanceCreateFlagBits::eEnumeratePortabilityKHR;
  }
  // Synchronization validation on top of the core checks: a missing barrier is a finding too.
  const std::array<vk::ValidationFeatureEnableEXT, 1> validation_enables{
      vk::ValidationFeatureEnableEXT::eSynchronizationValidation};
  bool validation_features = false;
  if (validation) {
    layer_names.push_back("VK_LAYER_KHRONOS_validation");
    extension_names.push_back(VK_EXT_DEBUG_UTILS_EXTENSION_NAME);
    const auto layer_extensions = guarded([&] {
      return context_.enumerateInstanceExtensionProperties(
          std::string("VK_LAYER_KHRONOS_validation"));
    });
    validation_features =
        has_extension(layer_extensions, VK_EXT_VALIDATION_FEATURES_EXTENSION_NAME);
    if (validation_features) {
      extension_names.push_back(VK_EXT_VALIDATION_FEATURES_EXTENSION_NAME);
    } else {
      std::fprintf(stderr,
                   "massreach: the validation layer lacks %s; synchronization validation is off\n",
                   VK_EXT_VALIDATION_FEATURES_EXTENSION_NAME);
    }
  }
  const vk::DebugUtilsMessengerCreateInfoEXT messenger_info{
      .messageSeverity = vk::DebugUtilsMessageSeverityFlagBitsEXT::eWarning |
                         vk::DebugUtilsMessageSeverityFlagBitsEXT::eError,
      .messageType = vk::DebugUtilsMessageTypeFlagBitsEXT::eValidation |
                     vk::DebugUtilsMessageTypeFlagBitsEXT::ePerformance,
      .pfnUserCallback = &on_validation_message,
  };
  const vk::ValidationFeaturesEXT features_info{
      .pNext = &messenger_info,
      .enabledValidationFeatureCount = static_cast<std::uint32_t>(validation_enables.size()),
      .pEnabledValidationFeatures = validation_enables.data(),
  };
  const vk::ApplicationInfo app{
      .pApplicationName = "massreach",
      .applicationVersion = VK_MAKE_API_VERSION(0, 0, 1, 0),
      .pEngineName = "massreach",
      .engineVersion = VK_MAKE_API_VERSION(0, 0, 1, 0),
      .apiVersion = VK_API_VERSION_1_1,
  };
  const vk::InstanceCreateInfo create_info{
      // Chained so instance creation and destruction are validated too.
      .pNext = !validation           ? nullptr
               : validation_features ? static_cast<const void*>(&features_info)
                                     : static_cast<const void*>(&messenger_info),
      .flags = flags,
      .pApplicationInfo = &app,
      .enabledLayerCount = static_cast<std::uint32_t>(layer_names.size()),
      .ppEnabledLayerNames = layer_names.data(),
      .enabledExtensionCount = static_cast<std::uint32_t>(extension_names.size()),
      .ppEnabledExtensionNames = extension_names.data(),
  };
  try {
    instance_ = vk::raii::Instance(context_, create_info);
#if defined(__SANITIZE_ADDRESS__)
    keep_drivers_loaded();
#endif
  } catch (const vk::IncompatibleDriverError& e) {
    throw VulkanUnavailable(std::string("no Vulkan 1.1 driver (vkCreateInstance: ") + e.what() +
                            ")");
  } catch (const vk::InitializationFailedError& e) {
    throw VulkanUnavailable(std::string("Vulkan failed to start (vkCreateInstance: ") + e.what() +
                            ")");
  } catch (const vk::SystemError& e) {
    rethrow(e, std::source_location::current());
  }
  if (validation) {
    messenger_ =
        guarded([&] { return vk::raii::DebugUtilsMessengerEXT(instance_, messenger_info); });
  }

  try {
    physical_ = instance_.enumeratePhysicalDevices();
  } catch (const vk::InitializationFailedError& e) {
    throw VulkanUnavailable(std::string("no Vulkan driver could start (") + e.what() + ")");
  } catch (const vk::SystemError& e) {
    rethrow(e, std::source_location::current());
  }
  if (physical_.empty()) {
    throw VulkanUnavailable("no Vulkan devices (is a driver installed? VK_ICD_FILENAMES=\"" +
                            env("VK_ICD_FILENAMES") + "\")");
  }

  std::vector<std::string> unusable;
  for (std::uint32_t i = 0; i < physical_.size(); ++i) {
    const vk::raii::PhysicalDevice& pd = physical_[i];
    const vk::PhysicalDeviceProperties props = pd.getProperties();
    DeviceInfo info;
    info.index = i;
    info.name = props.deviceName.data();
    info.type = type_name(props.deviceType);
    info.api_version = version_string(props.apiVersion);
    info.max_storage_buffer_range = props.limits.maxStorageBufferRange;
    for (int k = 0; k < 3; ++k) {
      info.max_compute_work_group_count[k] = props.limits.maxComputeWorkGroupCount[k];
      info.max_compute_work_group_size[k] = props.limits.maxComputeWorkGroupSize[k];
    }
    info.max_compute_work_group_invocations = props.limits.maxComputeWorkGroupInvocations;
    info.shader_float64 = pd.getFeatures().shaderFloat64 == VK_TRUE;
    std::string why_not;  // empty: usable
    if (props.apiVersion < VK_API_VERSION_1_1) {
      why_not = "Vulkan 1.0 only";
    } else {
      vk::PhysicalDeviceSubgroupProperties subgroups;
      // Only 1.1 devices may be asked for properties2 chains.
      const auto device_extensions =
          guarded([&] { return pd.enumerateDeviceExtensionProperties(); });
      if (props.apiVersion >= VK_API_VERSION_1_2 ||
          has_extension(device_extensions, VK_KHR_DRIVER_PROPERTIES_EXTENSION_NAME)) {
        const auto chain =
            pd.getProperties2<vk::PhysicalDeviceProperties2, vk::PhysicalDeviceSubgroupProperties,
                              vk::PhysicalDeviceDriverProperties>();
        subgroups = chain.get<vk::PhysicalDeviceSubgroupProperties>();
        info.driver_name = chain.get<vk::PhysicalDeviceDriverProperties>().driverName.data();
        info.driver_info = chain.get<vk::PhysicalDeviceDriverProperties>().driverInfo.data();
      } else {
        const auto chain = pd.getProperties2<vk::PhysicalDeviceProperties2,
                                             vk::PhysicalDeviceSubgroupProperties>();
        subgroups = chain.get<vk::PhysicalDeviceSubgroupProperties>();
      }
      info.subgroup_size = subgroups.subgroupSize;
      if (!compute_family(pd.getQueueFamilyProperties())) why_not = "no compute queue";
      // retarget.comp and ik.comp store 64-bit words.
      if (pd.getFeatures().shaderInt64 != VK_TRUE) why_not = "no shaderInt64";
      // ik.comp's queue and phases.
      const vk::SubgroupFeatureFlags needed =
          vk::SubgroupFeatureFlagBits::eBasic | vk::SubgroupFeatureFlagBits::eVote |
          vk::SubgroupFeatureFlagBits::eArithmetic | vk::SubgroupFeatureFlagBits::eBallot;
      if (!(subgroups.supportedStages & vk::ShaderStageFlagBits::eCompute) ||
          (subgroups.supportedOperations & needed) != needed) {
        why_not = "no subgroup vote, arithmetic and ballot operations in compute shaders";
      }
      if (props.limits.maxPerStageDescriptorStorageBuffers < kIkStorageBuffers) {
        why_not = "fewer than " + std::to_string(kIkStorageBuffers) +
                  " storage buffers per shader stage (the IK kernel binds " +
                  std::to_string(kIkStorageBuffers) + ")";
      }
    }
    devices_.push_back(std::move(info));
    unusable.push_back(std::move(why_not));
  }
  const std::string override_text =
      !options.device.empty() ? options.device : env("MASSREACH_DEVICE");
  chosen_ = choose_device(devices_, unusable, override_text);
}

void Context::charge(vk::DeviceSize bytes) const {
  if (memory_limit_ > 0 && allocated_ + bytes > memory_limit_) {
    throw DeviceOutOfMemory(
        "vkAllocateMemory",
        std::to_string(bytes) + " bytes more would exceed the memory limit of " +
            std::to_string(memory_limit_) + " bytes (" + std::to_string(allocated_) + " in use)",
        "Context::charge");
  }
  allocated_ += bytes;
}

Context::Context(const VulkanOptions& options)
    : shared_(std::make_shared<const Shared>(options)), memory_limit_(options.memory_limit) {}

Context::Context(const Context& same_device, vk::DeviceSize memory_limit)
    : shared_(same_device.shared_), memory_limit_(memory_limit) {}

Context::Shared::Shared(const VulkanOptions& options) : instance(options) {
  const vk::raii::PhysicalDevice& pd = instance.chosen_physical();
  properties = pd.getProperties();
  memory = pd.getMemoryProperties();
  max_allocation_size =
      pd.getProperties2<vk::PhysicalDeviceProperties2, vk::PhysicalDeviceMaintenance3Properties>()
          .get<vk::PhysicalDeviceMaintenance3Properties>()
          .maxMemoryAllocationSize;
  const auto families = pd.getQueueFamilyProperties();
  queue_family = *compute_family(families);
  timestamp_valid_bits = families[queue_family].timestampValidBits;

  const auto extensions = guarded([&] { return pd.enumerateDeviceExtensionProperties(); });
  std::vector<const char*> extension_names;
  // The spec requires enabling it where a driver offers it (portability implementations).
  if (has_extension(extensions, "VK_KHR_portability_subset")) {
    extension_names.push_back("VK_KHR_portability_subset");
  }
  const float priority = 1.0f;
  const vk::DeviceQueueCreateInfo queue_info{
      .queueFamilyIndex = queue_family, .queueCount = 1, .pQueuePriorities = &priority};
  const vk::PhysicalDeviceFeatures features{.shaderInt64 = VK_TRUE};  // retarget.comp, ik.comp
  const vk::DeviceCreateInfo create_info{
      .queueCreateInfoCount = 1,
      .pQueueCreateInfos = &queue_info,
      .enabledExtensionCount = static_cast<std::uint32_t>(extension_names.size()),
      .ppEnabledExtensionNames = extension_names.data(),
      .pEnabledFeatures = &features,
  };
  device = guarded([&] { return vk::raii::Device(pd, create_info); });
  queue = guarded([&] { return vk::raii::Queue(device, queue_family, 0); });
}

}  // namespace vkx

std::uint64_t vulkan_validation_messages() {
  return g_validation_messages.load();
}

std::vector<DeviceInfo> list_vulkan_devices(const VulkanOptions& options) {
  return vkx::Instance(options).devices();
}

std::string format_devices(const std::vector<DeviceInfo>& devices) {
  std::string s;
  for (const DeviceInfo& d : devices) {
    const auto triple = [](const std::array<std::uint32_t, 3>& a) {
      return std::to_string(a[0]) + " x " + std::to_string(a[1]) + " x " + std::to_string(a[2]);
    };
    s += (d.chosen ? "* " : "  ") + std::to_string(d.index) + ": " + d.name + "\n";
    s += "    type: " + d.type + ", Vulkan " + d.api_version + "\n";
    s += "    driver: " + (d.driver_name.empty() ? "(unknown)" : d.driver_name) +
         (d.driver_info.empty() ? "" : " " + d.driver_info) + "\n";
    s += "    maxStorageBufferRange: " + std::to_string(d.max_storage_buffer_range) + " bytes\n";
    s += "    maxComputeWorkGroupCount: " + triple(d.max_compute_work_group_count) + "\n";
    s += "    maxComputeWorkGroupSize: " + triple(d.max_compute_work_group_size) + "\n";
    s += "    maxComputeWorkGroupInvocations: " +
         std::to_string(d.max_compute_work_group_invocations) + "\n";
    s += "    subgroup size: " + std::to_string(d.subgroup_size) +
         ", shaderFloat64: " + (d.shader_float64 ? "yes" : "no") + "\n";
    s += "    " + d.reason + "\n";
  }
  return s;
}

}  // namespace massreach
