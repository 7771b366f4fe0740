#pragma once
// Target sets for crowds (`massreach targets`): object positions on grids or seeded random
// samples within shells of an actor's reach, for several actors, written as massreach.targets/1.
#include <array>
#include <cstdint>
#include <filesystem>
#include <vector>

#include <glm/gtc/quaternion.hpp>

#include "massreach/ik.hpp"
#include "massreach/job.hpp"

namespace massreach {

// A portable deterministic generator (SplitMix64, Steele et al. 2014): the same seed gives the
// same numbers with every compiler and standard library, unlike std::uniform_real_distribution.
class SplitMix64 {
 public:
  explicit SplitMix64(std::uint64_t seed) : state_(seed) {}
  std::uint64_t next();
  double uniform();  // [0, 1), 53 random bits
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }

 private:
  std::uint64_t state_;
};

// Where objects go around each actor: distances from its shoulder (the chain's first joint) as
// fractions of the arm's length (chain_reach), azimuth within `sector_degrees` centred on the
// actor's facing (its +Z; 360: all around), elevation from the horizontal plane through the
// shoulder (degrees, within [-90, 90]).
struct ReachShell {
  double min_fraction = 0.3;
  double max_fraction = 0.9;
  double sector_degrees = 180.0;
  double min_elevation_degrees = -60.0;
  double max_elevation_degrees = 60.0;
};

struct TargetSpec {
  ReachShell shell;
  // Either a regular grid of cell centres (distance x azimuth x elevation counts, all > 0) ...
  std::array<std::uint32_t, 3> grid{0, 0, 0};
  // ... or this many samples uniform in the shell's volume, per actor (exactly one of the two).
  std::uint64_t samples = 0;
  bool random_orientation = false;  // uniform over rotations; else `orientation` for every object
  glm::dquat orientation{1.0, 0.0, 0.0, 0.0};
  std::uint64_t seed = 1;
};

// The actor's shoulder: the chain's first joint with the actor's root at its pose.
glm::dvec3 actor_shoulder(const ChainModel& chain, const Actor& actor);

// Every actor's targets, actor after actor, each with its `actor` set. Throws InputError
// ("targets: reach: ...") when the spec's ranges are empty or out of bounds.
TargetSet generate_targets(const TargetSpec& spec, const ChainModel& chain,
                           const std::vector<Actor>& actors);

// A grid of nx x nz actors `spacing` metres apart on the floor, centred on the origin, all facing
// +Z, the root `root_height` above the floor.
std::vector<Actor> actor_grid(std::uint32_t nx, std::uint32_t nz, double spacing,
                              double root_height);

// massreach.actors/1: {"format": "massreach.actors/1", "actors": [{"position": [x, y, z],
// "orientation": [w, x, y, z]}]} (orientation optional). Throws InputError naming the field.
std::vector<Actor> read_actors(const std::filesystem::path& path);

// Writes massreach.targets/1, one target per line; the same set gives the same bytes.
void write_targets(const std::filesystem::path& path, const TargetSet& targets);

}  // namespace massreach
