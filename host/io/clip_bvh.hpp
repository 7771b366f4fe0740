#pragma once
// A solved clip as a BVH animation of the whole skeleton.
#include <filesystem>
#include <span>

#include "massreach/ik.hpp"
#include "massreach/job.hpp"
#include "massreach/skeleton.hpp"

namespace massreach {

// The root placed at the actor's pose, the chain's DOFs animated from `joints` (frames x dofs,
// radians), every other channel at `body_pose` (a value per channel of `skeleton`, BVH layout,
// degrees; empty: the zero pose; see massreach/body_pose.hpp), at `frame_time` seconds per frame.
// Every joint that has rotation channels is written with all three, in its own order with the
// missing axes after it at zero, so that every BVH importer (Blender takes only 0 or 3) reads the
// same motion; the chain's position channels stay at zero, as the IK takes them.
void write_clip_bvh(const std::filesystem::path& path, const Skeleton& skeleton,
                    const ChainModel& chain, const Actor& actor, std::span<const float> joints,
                    double frame_time, std::span<const double> body_pose = {});

}  // namespace massreach
