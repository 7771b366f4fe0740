#include "massreach/clip_order.hpp"

#include <algorithm>
#include <numeric>
#include <utility>

#include <glm/geometric.hpp>

namespace massreach {

void difficulty_order(const JobPlan& plan, ClipRange range, std::vector<std::uint32_t>& order) {
  const RetargetPlan& retarget = plan.retarget;
  order.resize(range.count);
  std::iota(order.begin(), order.end(), 0u);
  if (!plan.ik || range.count < 2) return;
  const ChainModel& chain = plan.ik->chain;
  std::vector<double> middle;
  for (const ChainDof& dof : chain.dofs) middle.push_back(0.5 * (dof.lower + dof.upper));
  const glm::dvec3 pivot = chain.dofs.empty() ? glm::dvec3(0.0) : chain.dofs.front().offset;
  const glm::dvec3 centre = effector_position(chain, glm::dmat4(1.0), middle) - pivot;
  if (glm::length(centre) == 0.0) return;
  const glm::dvec3 centre_direction = glm::normalize(centre);
  // Per position (frames, -cos angle): ascending is from short to long, and from the centre out.
  std::vector<std::pair<std::uint32_t, double>> keys(range.count);
  for (std::uint64_t k = 0; k < range.count; ++k) {
    const std::uint64_t clip = range.first + k;
    const std::uint32_t frames = retarget.clip_frames(clip);
    double key = 0.0;
    if (frames > 0) {
      const std::uint64_t target = retarget.target_of(clip);
      const std::uint64_t last = retarget.demo_first_point[retarget.demo_of(clip)] + frames - 1;
      const glm::dvec3 world = decode(retarget.target_frames[target], retarget.local_points[last]);
      // The base is rigid (IkPlan): its inverse is the transposed rotation.
      const glm::dmat4& base = plan.ik->target_base[target];
      const glm::dvec3 local = glm::transpose(glm::dmat3(base)) * (world - glm::dvec3(base[3]));
      const glm::dvec3 from_pivot = local - pivot;
      const double distance = glm::length(from_pivot);
      if (distance > 0.0) key = -glm::dot(from_pivot, centre_direction) / distance;
    }
    keys[k] = {frames, key};
  }
  std::stable_sort(order.begin(), order.end(),
                   [&](std::uint32_t a, std::uint32_t b) { return keys[a] < keys[b]; });
}

}  // namespace massreach
