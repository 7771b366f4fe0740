#pragma once
// The plain description of a retargeting job, read by both backends.
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <glm/gtc/quaternion.hpp>
#include <glm/vec3.hpp>

namespace massreach {

struct ObjectPose {
  glm::dvec3 position{0.0};
  glm::dquat orientation{1.0, 0.0, 0.0, 0.0};  // w, x, y, z
};

// Where a demo was cut from: a motion-capture take and its frames (first to last, inclusive).
struct DemoSource {
  std::string file;
  std::uint64_t first_frame = 0;
  std::uint64_t last_frame = 0;
};

// One recorded reach: hand positions over time, with the situation it was recorded in.
struct Demo {
  std::string name;
  std::vector<double> time;      // seconds, strictly increasing
  std::vector<glm::dvec3> hand;  // world positions, one per time sample
  glm::dvec3 shoulder{0.0};
  ObjectPose object;
  // The effector's world rotation per time sample (empty when the file has none): the
  // orientation targets of orientation-aware IK (IkSettings::orientation_weight).
  std::vector<glm::dquat> hand_orientation;
  std::optional<DemoSource> source;
};

struct DemoSet {
  glm::dvec3 up{0.0, 1.0, 0.0};
  std::vector<Demo> demos;
};

// Root pose of the virtual human in a target situation.
struct Actor {
  glm::dvec3 root_position{0.0};
  glm::dquat root_orientation{1.0, 0.0, 0.0, 0.0};
};

// A new situation to replay every demonstration in. Shoulder and hand start may be left out when
// a skeleton is given: they then come from the actor's own pose by forward kinematics.
struct Target {
  ObjectPose object;
  std::optional<glm::dvec3> shoulder;
  std::optional<glm::dvec3> hand;
  std::optional<Actor> actor;
};

struct TargetSet {
  std::vector<Target> targets;
};

enum class FrameKind { ObjectShoulder, ObjectHand };
enum class AxisMode { Up, Object };

struct RetargetOptions {
  FrameKind frame = FrameKind::ObjectShoulder;
  AxisMode axis = AxisMode::Up;
  bool scale = true;
};

const char* to_string(FrameKind kind);  // "object-shoulder" / "object-hand"
const char* to_string(AxisMode axis);   // "up" / "object"

}  // namespace massreach
