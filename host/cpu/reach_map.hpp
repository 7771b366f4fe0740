#pragma once
// Where a chain's effector can get to within its joint limits, sampled: which cells of a grid
// around the chain's first joint the effector of some sampled posture falls in. The repairs
// (README, "Repairs") use it to rule out anchors whose target lies far from every sampled position:
// their solves from rest and the seeds would fail (measured in docs/performance.md, "The repairs").
#include <cstdint>
#include <memory>
#include <vector>

#include <glm/mat4x4.hpp>
#include <glm/vec3.hpp>

#include "massreach/ik.hpp"

namespace massreach {

// Postures sampled, and the grid's cell edge as a fraction of chain_reach.
inline constexpr std::uint32_t kReachMapSamples = 100'000;
inline constexpr double kReachMapCell = 0.05;
// Each DOF of a sampled posture sits on its lower limit with this probability, on its upper one
// with the same, else anywhere between: the edge of the reachable set is where joints sit on their
// limits, and uniform postures left it so sparse that true anchors were ruled out.
inline constexpr double kReachMapOnLimit = 0.2;

class ReachMap {
 public:
  // Sampled on `threads` threads (0: all); the map is the same on any number.
  explicit ReachMap(const ChainModel& chain, unsigned threads = 0);

  // Whether some sampled effector position lies in the cell of `target` (world frame; `base` is the
  // chain's base, as in IkPlan::target_base) or in one of the 26 around it. A target for which
  // it does not lies at least a cell's edge from every sampled position.
  bool near(const glm::dmat4& base, const glm::dvec3& target) const;

 private:
  // Where cell `index` (its integer coordinates, as doubles) lies in occupied_, or -1 outside the
  // grid (a non-finite index too).
  std::int64_t offset(const glm::dvec3& index) const;

  glm::dvec3 corner_{0.0};  // of the grid, in the chain's base frame
  double cell_ = 0.0;
  int cells_ = 0;  // along each axis
  std::vector<std::uint8_t> occupied_;
};

// The map of `chain` (its offsets, axes and limits), built on all threads the first time it is
// asked for and kept for the next few chains asked for.
std::shared_ptr<const ReachMap> reach_map(const ChainModel& chain);

}  // namespace massreach
