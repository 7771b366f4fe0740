// Motion-capture takes: forward kinematics of the followed joints, and one Demo per frame range.
#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <string>
#include <system_error>

#include <glm/gtc/quaternion.hpp>
#include <glm/mat3x3.hpp>

#include "massreach/body_pose.hpp"
#include "massreach/error.hpp"
#include "massreach/take.hpp"

namespace massreach {

namespace {

std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return s;
}

// The joints an arm is made of, for messages: names that say arm, shoulder, collar, elbow, wrist
// or hand; every joint when none does.
std::string arm_joints(const Skeleton& skeleton) {
  std::string listed;
  std::string all;
  for (const Joint& joint : skeleton.joints) {
    const std::string name = lower(joint.name);
    if (!all.empty()) all += ", ";
    all += joint.name;
    for (const char* part : {"arm", "shoulder", "collar", "clavicle", "elbow", "wrist", "hand"}) {
      if (name.find(part) != std::string::npos) {
        if (!listed.empty()) listed += ", ";
        listed += joint.name;
        break;
      }
    }
  }
  return listed.empty() ? all : listed;
}

int require_joint(const Skeleton& skeleton, const std::string& name, const char* role,
                  const std::string& file) {
  const int j = skeleton.find(name);
  if (j < 0) {
    throw InputError(file, "hierarchy",
                     std::string("no ") + role + " joint \"" + name +
                         "\" (the take's arm joints: " + arm_joints(skeleton) + ")");
  }
  return j;
}

bool is_ancestor(const Skeleton& skeleton, int ancestor, int joint) {
  for (int j = joint; j >= 0; j = skeleton.joints[j].parent) {
    if (j == ancestor) return true;
  }
  return false;
}

std::uint64_t frame_number(const std::string& text, const std::string& option,
                           const std::string& whole) {
  std::uint64_t value = 0;
  const auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), value);
  if (text.empty() || ec != std::errc() || end != text.data() + text.size()) {
    throw InputError(option, whole, "expected A:B, two frame numbers (B inclusive)");
  }
  return value;
}

}  // namespace

double parse_units(const std::string& text, const std::string& option) {
  if (text == "m") return 1.0;
  if (text == "cm") return 0.01;
  if (text == "mm") return 0.001;
  if (text == "inch") return 0.0254;
  double value = 0.0;
  const auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), value);
  if (text.empty() || ec != std::errc() || end != text.data() + text.size() ||
      !std::isfinite(value) || !(value > 0.0)) {
    throw InputError(option, text,
                     "expected metres per unit: m, cm, mm, inch or a positive number");
  }
  return value;
}

FrameRange parse_frame_range(const std::string& text, const std::string& option) {
  const auto colon = text.find(':');
  if (colon == std::string::npos) {
    throw InputError(option, text, "expected A:B, two frame numbers (B inclusive)");
  }
  const FrameRange range{frame_number(text.substr(0, colon), option, text),
                         frame_number(text.substr(colon + 1), option, text)};
  if (range.last <= range.first) {
    throw InputError(option, text, "the last frame must come after the first");
  }
  return range;
}

TakeSamples sample_take(const BvhFile& take, const std::string& file, const TakeJoints& joints) {
  const Skeleton& skeleton = take.skeleton;
  std::string effector_name = joints.effector;
  std::string shoulder_name = joints.shoulder;
  if (effector_name.empty() || shoulder_name.empty()) {
    const auto known = known_arm_chain(skeleton, false);
    if (!known) {
      throw InputError(file, "hierarchy",
                       "no known right-arm joint names; give --shoulder and --effector (the "
                       "take's arm joints: " +
                           arm_joints(skeleton) + ")");
    }
    if (shoulder_name.empty()) shoulder_name = known->first;
    if (effector_name.empty()) effector_name = known->second;
  }
  const int effector = require_joint(skeleton, effector_name, "effector", file);
  const int shoulder = require_joint(skeleton, shoulder_name, "shoulder", file);
  if (effector == shoulder || !is_ancestor(skeleton, shoulder, effector)) {
    throw InputError(file, "hierarchy",
                     "shoulder \"" + shoulder_name + "\" is not an ancestor of effector \"" +
                         effector_name + "\"");
  }
  if (!(joints.metres_per_unit > 0.0) || !std::isfinite(joints.metres_per_unit)) {
    throw InputError(file, "units", "metres per unit must be a positive number");
  }

  const Motion& motion = take.motion;
  TakeSamples samples;
  samples.frame_time = motion.frame_time;
  samples.effector.reserve(motion.frame_count);
  samples.shoulder.reserve(motion.frame_count);
  samples.effector_rotation.reserve(motion.frame_count);
  for (std::uint64_t f = 0; f < motion.frame_count; ++f) {
    // FK in the take's units: position channels are in them too; only positions scale to metres.
    const std::vector<glm::dmat4> world =
        forward_kinematics(skeleton, motion_frame(skeleton, motion, file, f));
    samples.effector.emplace_back(glm::dvec3(world[effector][3]) * joints.metres_per_unit);
    samples.shoulder.emplace_back(glm::dvec3(world[shoulder][3]) * joints.metres_per_unit);
    glm::dquat q = glm::normalize(glm::quat_cast(glm::dmat3(world[effector])));
    // q and -q are the same rotation: keep the sign continuous from frame to frame.
    const bool flip = samples.effector_rotation.empty()
                          ? q.w < 0.0
                          : glm::dot(q, samples.effector_rotation.back()) < 0.0;
    samples.effector_rotation.push_back(flip ? -q : q);
  }
  return samples;
}

DemoSet take_demos(const TakeSamples& samples, const std::vector<FrameRange>& ranges,
                   const std::filesystem::path& take_file, const std::vector<ObjectPose>* objects,
                   const std::string& objects_file) {
  const std::string file = take_file.string();
  if (objects != nullptr && objects->size() != ranges.size()) {
    throw InputError(objects_file, "targets",
                     std::to_string(objects->size()) + " objects given for the " +
                         std::to_string(ranges.size()) + " reach(es) found in " + file +
                         ": give one per reach");
  }
  DemoSet set;
  for (std::size_t r = 0; r < ranges.size(); ++r) {
    const FrameRange range = ranges[r];
    if (range.last <= range.first || range.last >= samples.effector.size()) {
      std::string what = "frames ";
      what += std::to_string(range.first);
      what += ':';
      what += std::to_string(range.last);
      what += " are not a range of at least 2 of the take's " +
              std::to_string(samples.effector.size()) + " frames";
      throw InputError(file, "frames", what);
    }
    Demo demo;
    demo.name = take_file.stem().string();
    demo.name += ':';
    demo.name += std::to_string(range.first);
    demo.name += '-';
    demo.name += std::to_string(range.last);
    for (std::uint64_t f = range.first; f <= range.last; ++f) {
      demo.time.push_back(static_cast<double>(f - range.first) * samples.frame_time);
      demo.hand.push_back(samples.effector[f]);
      demo.hand_orientation.push_back(samples.effector_rotation[f]);
    }
    demo.shoulder = samples.shoulder[range.first];
    if (objects != nullptr) {
      demo.object = (*objects)[r];
    } else {
      demo.object.position = samples.effector[range.last];
    }
    demo.source = DemoSource{file, range.first, range.last};
    set.demos.push_back(std::move(demo));
  }
  return set;
}

DemoSet read_take_demos(const std::filesystem::path& take_file, const TakeOptions& options,
                        const std::vector<ObjectPose>* objects) {
  const std::string file = take_file.string();
  const TakeSamples samples = sample_take(read_bvh(take_file), file, options.joints);
  std::vector<FrameRange> ranges;
  if (options.frames) {
    ranges.push_back(*options.frames);
  } else {
    ranges = segment_reaches(segment_profile(samples, options.rules), samples.frame_time,
                             options.rules, file);
  }
  return take_demos(samples, ranges, take_file, objects);
}

}  // namespace massreach
