// massreach devices: the Vulkan devices, their limits, and which one massreach would choose.
#include <cstdio>
#include <memory>
#include <string>

#include "cli/command.hpp"
#include "massreach/vulkan.hpp"

namespace massreach::cli {

Command add_devices_command(CLI::App& app) {
  auto device = std::make_shared<std::string>();
  CLI::App* cmd = app.add_subcommand(
      "devices", "List Vulkan devices, their limits, and which one massreach would choose");
  cmd->add_option("--device", *device, "Device override to evaluate (name or index)");
  return {cmd, [device] {
            std::fputs(
                format_devices(list_vulkan_devices(VulkanOptions{.device = *device})).c_str(),
                stdout);
            return 0;
          }};
}

}  // namespace massreach::cli
