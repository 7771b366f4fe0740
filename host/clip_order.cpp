#include "massreach/clip_order.hpp"

#include <algorithm>
#include <cstdint>
#include <numeric>
#include <tuple>

#include <glm/geometric.hpp>

#include "massreach/error.hpp"

namespace massreach {

void difficulty_order(const JobPlan& plan, ClipRange range, std::vector<std::uint32_t>& order) {
  const RetargetPlan& retarget = plan.retarget;
  order.resize(range.count);
  std::iota(order.begin(), order.end(), 0u);
  if (!plan.ik || range.count < 2) return;
  if (range.count > UINT32_MAX) throw Error("difficulty_order: a chunk of 2^32 clips or more");
  const ChainModel& chain = plan.ik->chain;
  std::vector<double> middle;
  for (const ChainDof& dof : chain.dofs) middle.push_back(0.5 * (dof.lower + dof.upper));
  const glm::dvec3 pivot = chain.dofs.empty() ? glm::dvec3(0.0) : chain.dofs.front().offset;
  const glm::dvec3 centre = effector_position(chain, glm::dmat4(1.0), middle) - pivot;
  if (glm::length(centre) == 0.0) return;
  const glm::dvec3 centre_direction = glm::normalize(centre);
  // Sorted by (frames, -cos angle, position), descending: from long to short, and from far off the
  // centre direction in; the position makes every key distinct, so the order is deterministic.
  struct Entry {
    std::uint32_t frames;
    double key;
    std::uint32_t position;
  };
  std::vector<Entry> entries(range.count);
  // Clip = demo * target_count + target: walked without a division per clip.
  std::uint64_t demo = retarget.demo_of(range.first);
  std::uint64_t target = retarget.target_of(range.first);
  for (std::uint32_t k = 0; k < range.count; ++k) {
    const std::uint64_t first_point = retarget.demo_first_point[demo];
    const auto frames =
        static_cast<std::uint32_t>(retarget.demo_first_point[demo + 1] - first_point);
    double key = 0.0;
    if (frames > 0) {
      const glm::dvec3 world =
          decode(retarget.target_frames[target], retarget.local_points[first_point + frames - 1]);
      const glm::dvec3 local = in_base_frame(plan.ik->target_base[target], world);
      const glm::dvec3 from_pivot = local - pivot;
      const double distance = glm::length(from_pivot);
      if (distance > 0.0) key = -glm::dot(from_pivot, centre_direction) / distance;
    }
    entries[k] = {frames, key, k};
    if (++target == retarget.target_count) {
      target = 0;
      ++demo;
    }
  }
  std::sort(entries.begin(), entries.end(), [](const Entry& a, const Entry& b) {
    return std::tie(a.frames, a.key, a.position) > std::tie(b.frames, b.key, b.position);
  });
  for (std::uint64_t i = 0; i < range.count; ++i) order[i] = entries[i].position;
}

}  // namespace massreach
