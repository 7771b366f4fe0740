// massreach merge: joins the results of the shards of one job into the unsharded result.
#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "cli/command.hpp"
#include "massreach/engine.hpp"

namespace massreach::cli {
namespace {

struct MergeArgs {
  std::string out;
  std::vector<std::string> shards;
};

int run_merge(const MergeArgs& args) {
  const std::vector<std::filesystem::path> dirs(args.shards.begin(), args.shards.end());
  const std::uint64_t clips = merge_shards(args.out, dirs);
  std::printf("merged:   %zu shard(s), %llu clips -> %s/\n", dirs.size(),
              static_cast<unsigned long long>(clips), args.out.c_str());
  return 0;
}

}  // namespace

Command add_merge_command(CLI::App& app) {
  auto args = std::make_shared<MergeArgs>();
  CLI::App* cmd = app.add_subcommand(
      "merge", "Join the results of retarget --shard I/N runs into the whole job's result");
  cmd->add_option("out", args->out, "Result directory to write")->required();
  cmd->add_option("shards", args->shards, "The shard result directories, all N of them")
      ->required();
  return {cmd, [args] { return run_merge(*args); }};
}

}  // namespace massreach::cli
