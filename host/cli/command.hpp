#pragma once
// One file per subcommand (host/cli/NAME.cpp): each adds its options to the app and returns the
// function that runs it once the command line is parsed. main.cpp lists them and maps errors to
// exit codes.
#include <functional>

#include <CLI/CLI.hpp>

namespace massreach::cli {

// Exit codes, documented in README.md.
inline constexpr int kExitFailure = 1;
inline constexpr int kExitBadInput = 2;
inline constexpr int kExitNoVulkan = 3;
inline constexpr int kExitVerifyFailed = 4;

// A subcommand added to the app, and what runs it once parsed: returns the exit code; errors are
// thrown (massreach::InputError for bad input) and mapped to exit codes in main().
struct Command {
  CLI::App* app = nullptr;
  std::function<int()> run;
};

Command add_retarget_command(CLI::App& app);
Command add_devices_command(CLI::App& app);
Command add_sequence_command(CLI::App& app);
Command add_experiment_command(CLI::App& app);

}  // namespace massreach::cli
