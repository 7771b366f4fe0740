// massreach targets: generated target sets for crowds (grids or seeded samples within reach).
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <string>
#include <vector>

#include "cli/command.hpp"
#include "cli/options.hpp"
#include "massreach/error.hpp"
#include "massreach/skeleton.hpp"
#include "massreach/targets.hpp"

namespace massreach::cli {
namespace {

struct TargetsArgs {
  std::string out = "targets.json";
  std::string grid;  // R,A,E
  std::uint64_t samples = 0;
  std::string reach = "0.3:0.9";
  double sector = 180.0;
  std::string elevation = "-60:60";
  std::string actors;
  std::string actor_grid = "1,1";
  double actor_spacing = 1.5;
  double actor_height = kDefaultHumanPelvisHeight;
  std::string orientation = "1,0,0,0";
  std::uint64_t seed = 1;
  std::string skeleton;
  double skeleton_units = 1.0;
  std::string chain;
};

// `text` split at `separator` into exactly `count` numbers, or InputError naming `option`.
std::vector<double> numbers(const std::string& option, const std::string& text, char separator,
                            std::size_t count) {
  std::vector<double> values;
  std::size_t begin = 0;
  while (begin <= text.size()) {
    const std::size_t end = std::min(text.find(separator, begin), text.size());
    const std::string part = text.substr(begin, end - begin);
    char* stop = nullptr;
    const double v = std::strtod(part.c_str(), &stop);
    if (part.empty() || *stop != '\0' || !std::isfinite(v)) {
      throw InputError(option, text, "'" + part + "' is not a number");
    }
    values.push_back(v);
    begin = end + 1;
  }
  if (values.size() != count) {
    throw InputError(option, text,
                     "expected " + std::to_string(count) + " numbers separated by '" +
                         std::string(1, separator) + "'");
  }
  return values;
}

std::uint32_t positive_count(const std::string& option, const std::string& text, double v) {
  if (v < 1 || v > 1e6 || v != std::floor(v)) {
    throw InputError(option, text, "counts must be whole numbers from 1 to 1000000");
  }
  return static_cast<std::uint32_t>(v);
}

int run_targets(const TargetsArgs& args) {
  TargetSpec spec;
  const std::vector<double> reach = numbers("--reach", args.reach, ':', 2);
  spec.shell.min_fraction = reach[0];
  spec.shell.max_fraction = reach[1];
  spec.shell.sector_degrees = args.sector;
  const std::vector<double> elevation = numbers("--elevation", args.elevation, ':', 2);
  spec.shell.min_elevation_degrees = elevation[0];
  spec.shell.max_elevation_degrees = elevation[1];
  if (!args.grid.empty()) {
    const std::vector<double> g = numbers("--grid", args.grid, ',', 3);
    for (int k = 0; k < 3; ++k) spec.grid[k] = positive_count("--grid", args.grid, g[k]);
  }
  spec.samples = args.samples;
  if (args.orientation == "random") {
    spec.random_orientation = true;
  } else {
    const std::vector<double> q = numbers("--orientation", args.orientation, ',', 4);
    const glm::dquat fixed(q[0], q[1], q[2], q[3]);
    if (glm::length(fixed) < 1e-12) {
      throw InputError("--orientation", args.orientation, "a zero quaternion is no rotation");
    }
    spec.orientation = glm::normalize(fixed);
  }
  spec.seed = args.seed;

  std::vector<Actor> actors;
  if (!args.actors.empty()) {
    actors = read_actors(args.actors);
  } else {
    const std::vector<double> n = numbers("--actor-grid", args.actor_grid, ',', 2);
    actors = actor_grid(positive_count("--actor-grid", args.actor_grid, n[0]),
                        positive_count("--actor-grid", args.actor_grid, n[1]), args.actor_spacing,
                        args.actor_height);
  }
  const std::string skeleton_name = args.skeleton.empty() ? "(built-in human)" : args.skeleton;
  const Skeleton skeleton = load_skeleton(args.skeleton, args.skeleton_units);
  const ChainModel chain = load_chain(skeleton, skeleton_name, args.chain, "");
  const TargetSet targets = generate_targets(spec, chain, actors);
  write_targets(args.out, targets);
  std::printf("targets:  %zu (%zu actor(s) x %zu), reach %s of %.3f m (%s), sector %g deg -> %s\n",
              targets.targets.size(), actors.size(), targets.targets.size() / actors.size(),
              args.reach.c_str(), chain_reach(chain), skeleton_name.c_str(), args.sector,
              args.out.c_str());
  return 0;
}

}  // namespace

Command add_targets_command(CLI::App& app) {
  auto args = std::make_shared<TargetsArgs>();
  CLI::App* cmd = app.add_subcommand(
      "targets", "Generate a massreach.targets/1 set: object positions within the actors' reach");
  cmd->add_option("--out", args->out, "Targets file to write")->capture_default_str();
  cmd->add_option("--grid", args->grid, "R,A,E: a grid of distance x azimuth x elevation cells");
  cmd->add_option("--samples", args->samples, "N random positions per actor, uniform in volume");
  cmd->add_option("--reach", args->reach,
                  "MIN:MAX distance from the shoulder, as fractions of the arm's length")
      ->capture_default_str();
  cmd->add_option("--sector", args->sector,
                  "Degrees of azimuth centred on the actor's facing (360: all around)")
      ->capture_default_str();
  cmd->add_option("--elevation", args->elevation,
                  "MIN:MAX degrees above the shoulder's horizontal plane")
      ->capture_default_str();
  cmd->add_option("--actors", args->actors, "massreach.actors/1 JSON of actor root poses");
  cmd->add_option("--actor-grid", args->actor_grid, "NX,NZ actors on the floor, facing +Z")
      ->capture_default_str();
  cmd->add_option("--actor-spacing", args->actor_spacing, "Metres between grid actors")
      ->capture_default_str();
  cmd->add_option("--actor-height", args->actor_height, "Root height of grid actors (m)")
      ->capture_default_str();
  cmd->add_option("--orientation", args->orientation,
                  "Object orientation: W,X,Y,Z for all, or random (uniform)")
      ->capture_default_str();
  cmd->add_option("--seed", args->seed, "Seed of the random samples and orientations")
      ->capture_default_str();
  cmd->add_option("--skeleton", args->skeleton, "BVH of the actor (default: the built-in human)");
  cmd->add_option("--skeleton-units", args->skeleton_units, "Metres per BVH unit")
      ->capture_default_str();
  cmd->add_option("--chain", args->chain, "BASE:EFFECTOR joint names (default: the right arm)");
  return {cmd, [args] { return run_targets(*args); }};
}

}  // namespace massreach::cli
