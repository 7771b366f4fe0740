#pragma once
// Motion-capture takes as demonstrations: forward kinematics of a BVH take, reach segmentation of
// its effector path, and one massreach Demo per reach (README.md, "Takes").
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <glm/gtc/quaternion.hpp>
#include <glm/vec3.hpp>

#include "massreach/job.hpp"
#include "massreach/skeleton.hpp"

namespace massreach {

// Metres per BVH unit from "m", "cm", "mm", "inch" or a positive number. Throws InputError
// naming `option`.
double parse_units(const std::string& text, const std::string& option);

// The effector and shoulder of every frame of a take, in metres, by forward kinematics.
struct TakeSamples {
  double frame_time = 0.0;                    // seconds
  std::vector<glm::dvec3> effector;           // world positions, metres
  std::vector<glm::dvec3> shoulder;           // world positions, metres
  std::vector<glm::dquat> effector_rotation;  // world rotations [w, x, y, z]
};

// Which joints of the take to follow; empty names take the right arm of known_arm_chain()
// (massreach/body_pose.hpp).
struct TakeJoints {
  std::string effector;
  std::string shoulder;
  double metres_per_unit = 1.0;
};

// FK of every frame. Throws InputError naming `file` when a joint is missing (the message lists the
// take's arm joints) or the shoulder is not an ancestor of the effector.
TakeSamples sample_take(const BvhFile& take, const std::string& file, const TakeJoints& joints);

// The rules that find reaches in a take (defaults documented in README.md).
struct SegmentRules {
  double smoothing = 0.04;        // seconds, standard deviation of the Gaussian on the path
  double start_fraction = 0.15;   // a reach starts where speed rises above this x its peak
  double min_peak_speed = 0.5;    // m/s: slower peaks are not candidates
  double min_duration = 0.15;     // seconds
  double min_path = 0.15;         // metres along the smoothed path
  double min_extension = 0.10;    // metres gained in shoulder-to-effector distance
  double min_displacement = 0.0;  // metres from the start point to the end point
};

// The smoothed profiles segmentation works on, one value per frame.
struct SegmentProfile {
  std::vector<glm::dvec3> effector;  // smoothed, metres
  std::vector<double> speed;         // m/s
  std::vector<double> extension;     // metres, shoulder to smoothed effector
};
SegmentProfile segment_profile(const TakeSamples& samples, const SegmentRules& rules);

struct FrameRange {
  std::uint64_t first = 0;
  std::uint64_t last = 0;  // inclusive
};

// The reaches of a take, in time order. Throws InputError naming `file` when no candidate passes,
// saying how many each rule rejected.
std::vector<FrameRange> segment_reaches(const SegmentProfile& profile, double frame_time,
                                        const SegmentRules& rules, const std::string& file);

// One demo per range: name "STEM:FIRST-LAST", time from 0 at the take's frame time, hand and
// hand_orientation per frame, shoulder at the first frame, object at the last hand position
// (identity orientation) unless `objects` (read from `objects_file`) gives one per range.
DemoSet take_demos(const TakeSamples& samples, const std::vector<FrameRange>& ranges,
                   const std::filesystem::path& take_file,
                   const std::vector<ObjectPose>* objects = nullptr,
                   const std::string& objects_file = "objects");

// What `massreach segment` and `retarget --demos TAKE.bvh` do: read, FK, segment (or take
// `frames`), and build the demos.
struct TakeOptions {
  TakeJoints joints;
  SegmentRules rules;
  std::optional<FrameRange> frames;  // a range by hand instead of segmentation
};
DemoSet read_take_demos(const std::filesystem::path& take_file, const TakeOptions& options,
                        const std::vector<ObjectPose>* objects = nullptr);

// "A:B" as frame numbers (B inclusive). Throws InputError naming `option`.
FrameRange parse_frame_range(const std::string& text, const std::string& option);

}  // namespace massreach
