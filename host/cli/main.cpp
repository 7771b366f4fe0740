// The massreach command: one subcommand per file in host/cli/, errors mapped to exit codes here.
#include <cstdio>
#include <exception>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "cli/command.hpp"
#include "massreach/error.hpp"
#include "massreach/interrupt.hpp"
#include "massreach/vulkan.hpp"

int main(int argc, char** argv) {
  using namespace massreach;
  using namespace massreach::cli;
  CLI::App app{"massreach: retarget recorded reaching motions to new targets in bulk"};
  app.require_subcommand(1);

  const std::vector<Command> commands = {
      add_retarget_command(app), add_devices_command(app),  add_targets_command(app),
      add_merge_command(app),    add_sequence_command(app), add_experiment_command(app),
      add_segment_command(app),  add_verify_command(app),   add_compare_command(app),
  };

  try {
    app.parse(argc, argv);
    for (const Command& command : commands) {
      if (!command.app->parsed()) continue;
      // Only commands whose work checks for a signal (run_job once per chunk, play_sequence once
      // per reach) take SIGINT and SIGTERM as a request to stop; the others end at once, as by
      // default.
      const std::string& name = command.app->get_name();
      if (name == "retarget" || name == "experiment" || name == "sequence") {
        install_interrupt_handlers();
      }
      return command.run();
    }
  } catch (const CLI::ParseError& e) {
    // Help and version exit 0; every malformed command line is bad input.
    return app.exit(e) == 0 ? 0 : kExitBadInput;
  } catch (const VulkanUnavailable& e) {
    std::fprintf(stderr, "massreach: Vulkan unavailable: %s\n(--backend cpu runs without it)\n",
                 e.what());
    return kExitNoVulkan;
  } catch (const Interrupted& e) {
    std::fprintf(stderr,
                 "massreach: %s: stopped; what this run wrote was removed, any earlier result is "
                 "untouched\n",
                 e.what());
    return e.exit_code();
  } catch (const VulkanError& e) {
    std::fprintf(stderr, "massreach: error: %s\n", e.what());
    if (e.result() == "ErrorDeviceLost") {
      std::fprintf(stderr,
                   "massreach: the Vulkan device was lost (driver crash, GPU reset or timeout); "
                   "the job stopped, any earlier result is untouched\n");
    }
    return kExitFailure;
  } catch (const InputError& e) {
    std::fprintf(stderr, "massreach: error: %s\n", e.what());
    return kExitBadInput;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "massreach: error: %s\n", e.what());
    return kExitFailure;
  }
  return 0;
}
