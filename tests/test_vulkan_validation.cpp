// The validation message counter the [gpu] tests rely on: it must see a real validation error.
// This is the one test file that includes Vulkan-Hpp (through vk/context.hpp).
#include <catch2/catch.hpp>

#include "massreach/vulkan.hpp"
#include "vk/context.hpp"

using namespace massreach;

TEST_CASE("the validation counter counts a deliberate validation error", "[gpu]") {
  VulkanOptions options;
  options.validation = true;
  const vkx::Context context(options);
  if (!context.validation_enabled()) {
    WARN("VK_LAYER_KHRONOS_validation is not installed: nothing to count");
    return;
  }
  const std::uint64_t before = vulkan_validation_messages();
  // A buffer without usage flags breaks VUID-VkBufferCreateInfo-usage-requiredbitmask; drivers
  // still create it, so only the layer notices.
  const vk::raii::Buffer buffer(context.device(), vk::BufferCreateInfo{.size = 16});
  CHECK(vulkan_validation_messages() > before);
}
