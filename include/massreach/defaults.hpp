#pragma once
// The built-in job: what `massreach retarget` runs when no demos or targets are given.
#include "massreach/job.hpp"

namespace massreach {

// Minimum-jerk reaches (Flash & Hogan 1985) through a via point, 120 Hz, each towards a different
// object, recorded by an actor built like the built-in human, standing at the origin facing +Z.
DemoSet default_demos();

// A grid of object positions and orientations within reach of the built-in human standing at the
// origin; shoulder and start hand are left to its forward kinematics.
TargetSet default_targets();

}  // namespace massreach
