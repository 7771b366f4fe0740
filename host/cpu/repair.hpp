#pragma once
// The steps of repair_clip (massreach/ik.hpp), shared by the CPU reference, which solves each
// stretch as it goes, and the Vulkan backend, which solves the stretches of many clips at once
// on the GPU and splices them here.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <span>
#include <vector>

#include <glm/geometric.hpp>

#include "cpu/reach_map.hpp"
#include "massreach/ik.hpp"

namespace massreach::repair {

inline bool missed(IkStatus s) {
  return s == IkStatus::IterationCap || s == IkStatus::LimitBound;
}

// Whether every DOF of `a` lies within the velocity bound of `b` (no bound when frame_time <= 0).
inline bool within_bound(const ChainModel& chain, double frame_time, std::span<const double> a,
                         std::span<const double> b) {
  if (frame_time <= 0.0) return true;
  for (std::size_t k = 0; k < chain.dofs.size(); ++k) {
    if (std::abs(a[k] - b[k]) > chain.dofs[k].max_velocity * frame_time) return false;
  }
  return true;
}

// Which frame of a clip to repair next: the missed frames in order, past the pause after an
// anchor that did not converge, while the budget lasts. A missed frame whose target the reach map
// finds no sampled effector position near is ruled out as an anchor unsolved, and pauses the
// repairs as a failed anchor does.
struct Cursor {
  std::size_t next = 1;
  std::uint32_t tried = 0;
  bool has_failed = false;
  glm::dvec3 failed_target{0.0};
  std::uint64_t ruled_out = 0;

  // The next frame to repair, or solves.size() when there is none. `base` is the clip's chain
  // base (the reach map's frame).
  std::size_t candidate(std::span<const glm::dvec3> targets, std::span<const FrameSolve> solves,
                        std::uint32_t budget, double reach, const ReachMap& map,
                        const glm::dmat4& base) {
    for (; next < solves.size() && tried < budget; ++next) {
      if (!missed(solves[next].status)) continue;
      if (has_failed && glm::length(targets[next] - failed_target) <= kIkRetryTravel * reach) {
        continue;
      }
      if (!map.near(base, targets[next])) {
        has_failed = true;
        failed_target = targets[next];
        ++ruled_out;
        continue;
      }
      return next;
    }
    return solves.size();
  }
  void anchor_failed(const glm::dvec3& target) {
    has_failed = true;
    failed_target = target;
    ++next;
  }
  void attempted() {
    ++tried;
    ++next;
  }
};

// One repair at frame `at`, whose anchor (`anchor_pose`, `anchored`) converged: the backward
// stretch's frames come from back(f, pose) for f = at - 1, at - 2, ... in that order and the
// forward stretch's from ahead(f, pose) for f = at + 1, ..., each writing its posture and
// returning its solve. The backward stretch ends where it meets the clip's path within the bound
// (or at frame 0, which must then be within the bound of `start` when it is held), the forward
// one where it rejoins the clip's path. The splice replaces joints and solves when more frames
// converge. Either stretch ends early once the splice is hopeless: when the frames it converged
// less those the old path converged there, the anchor's 1 included, plus every frame still to
// come that the old path did not converge (the most they can add), is not positive, the splice
// cannot be kept, so the frames after are not solved (the same splices are kept; the CPU
// reference's stretches are shorter, the Vulkan backend's are solved whole and read as far). The
// iterations of work the final postures do not show go to frame `at`. `spliced` and
// `spliced_solves` are scratch. Returns whether the splice was kept.
template <class Back, class Ahead>
bool splice(const ChainModel& chain, double frame_time, std::span<const double> start,
            ClipStart from, std::span<double> joints, std::span<FrameSolve> solves, std::size_t at,
            std::span<const double> anchor_pose, const FrameSolve& anchored,
            std::vector<double>& spliced, std::vector<FrameSolve>& spliced_solves, const Back& back,
            const Ahead& ahead) {
  const std::size_t dofs = chain.dofs.size();
  const std::size_t frames = solves.size();
  const auto pose = [dofs](auto& all, std::size_t f) {
    return std::span(all).subspan(f * dofs, dofs);
  };
  const auto converged = [](const FrameSolve& s) { return s.status == IkStatus::Converged; };
  const auto converged_from = [&](std::span<const FrameSolve> s, std::size_t first) {
    return std::count_if(s.begin() + std::ptrdiff_t(first), s.end(), converged);
  };
  const auto iterations_over = [](std::span<const FrameSolve> s, std::size_t first,
                                  std::size_t end) {
    std::uint64_t sum = 0;
    for (std::size_t f = first; f < end; ++f) sum += s[f].iterations;
    return sum;
  };
  spliced.assign(joints.begin(), joints.end());
  spliced_solves.assign(solves.begin(), solves.end());
  spliced_solves[at] = anchored;
  spliced_solves[at].from = SolvedFrom::LimitsOnly;
  std::copy(anchor_pose.begin(), anchor_pose.end(), pose(spliced, at).begin());

  // The splice's frames converged less the old path's there (the anchor's: 1, a frame the old path
  // missed), and the old path's frames not converged below and above those solved.
  std::int64_t gain = 1;
  std::int64_t below = std::count_if(solves.begin(), solves.begin() + std::ptrdiff_t(at),
                                     [&](const FrameSolve& s) { return !converged(s); });
  std::int64_t above = std::count_if(solves.begin() + std::ptrdiff_t(at) + 1, solves.end(),
                                     [&](const FrameSolve& s) { return !converged(s); });
  bool hopeless = false;
  std::size_t first = at;
  bool met = false;
  while (first > 0 && !met && !hopeless) {
    --first;
    const std::span<double> q = pose(spliced, first);
    spliced_solves[first] = back(first, q);
    spliced_solves[first].from = SolvedFrom::Next;
    gain += std::int64_t{converged(spliced_solves[first])} - std::int64_t{converged(solves[first])};
    below -= !converged(solves[first]);
    met = first == 0 ? from == ClipStart::Rest || within_bound(chain, frame_time, q, start)
                     : within_bound(chain, frame_time, q, pose(joints, first - 1));
    hopeless = !met && gain + below + above <= 0;
  }
  // Forward from the anchor until the path rejoins the clip's: at a frame that converged there,
  // within the bound of the new posture before it (its status holds in any box).
  std::size_t last = at;
  while (met && !hopeless && last + 1 < frames) {
    if (converged(solves[last + 1]) &&
        within_bound(chain, frame_time, pose(spliced, last), pose(joints, last + 1))) {
      break;
    }
    ++last;
    spliced_solves[last] = ahead(last, pose(spliced, last));
    spliced_solves[last].from = SolvedFrom::Previous;
    gain += std::int64_t{converged(spliced_solves[last])} - std::int64_t{converged(solves[last])};
    above -= !converged(solves[last]);
    hopeless = gain + above <= 0;
  }

  // The work either way, so that the iterations still add up to all of it.
  const std::uint64_t old_work = iterations_over(solves, first, last + 1);
  const std::uint64_t new_work = iterations_over(spliced_solves, first, met ? last + 1 : at + 1);
  if (met && !hopeless && converged_from(spliced_solves, first) > converged_from(solves, first)) {
    spliced_solves[at].iterations += static_cast<std::uint32_t>(old_work);
    std::copy(spliced.begin(), spliced.end(), joints.begin());
    std::copy(spliced_solves.begin(), spliced_solves.end(), solves.begin());
    return true;
  }
  solves[at].iterations += static_cast<std::uint32_t>(new_work);
  return false;
}

}  // namespace massreach::repair
