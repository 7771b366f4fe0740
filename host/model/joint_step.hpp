#pragma once
// What a clip's joint angles say about its motion, in float (GPU results) or double (the CPU
// reference).
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <span>

namespace massreach {

// The largest change of any DOF between consecutive frames of `joints` (frame after frame, `dofs`
// values each; radians): how far the arm turns in one frame at most.
template <typename T>
T max_joint_step(std::span<const T> joints, std::size_t dofs) {
  T largest = 0;
  for (std::size_t k = dofs; k < joints.size(); ++k) {
    largest = std::max(largest, std::abs(joints[k] - joints[k - dofs]));
  }
  return largest;
}

}  // namespace massreach
