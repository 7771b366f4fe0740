#pragma once
// The built-in job: what `massreach retarget` runs when no demos or targets are given.
#include "massreach/job.hpp"

namespace massreach {

// Minimum-jerk reaches (Flash & Hogan 1985) through a via point, 120 Hz, recorded by an actor at
// the origin facing +Z, each towards a different object.
DemoSet default_demos();

// A grid of object positions and orientations in front of an actor at the origin; shoulder and
// start hand are left to the virtual human's forward kinematics.
TargetSet default_targets();

}  // namespace massreach
