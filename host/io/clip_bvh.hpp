#pragma once
// A solved clip as a BVH animation of the whole skeleton.
#include <filesystem>
#include <span>

#include "massreach/ik.hpp"
#include "massreach/job.hpp"
#include "massreach/skeleton.hpp"

namespace massreach {

// The root placed at the actor's pose, the chain's DOFs animated from `joints` (frames x dofs,
// radians), every other channel at the base pose (zero), at `frame_time` seconds per frame.
void write_clip_bvh(const std::filesystem::path& path, const Skeleton& skeleton,
                    const ChainModel& chain, const Actor& actor, std::span<const float> joints,
                    double frame_time);

}  // namespace massreach
