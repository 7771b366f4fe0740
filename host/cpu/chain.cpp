// Arm chains cut out of a skeleton, their joint limits, and the actor's root transform.
#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include <glm/geometric.hpp>
#include <glm/gtc/matrix_transform.hpp>
#include <nlohmann/json.hpp>

#include "io/json_fields.hpp"
#include "massreach/error.hpp"
#include "massreach/ik.hpp"

namespace massreach {

namespace {

// Levenshtein distance, ignoring case: "rightarm" should find "RightArm" first.
std::size_t edit_distance(std::string_view a, std::string_view b) {
  std::vector<std::size_t> row(b.size() + 1);
  for (std::size_t j = 0; j <= b.size(); ++j) row[j] = j;
  for (std::size_t i = 1; i <= a.size(); ++i) {
    std::size_t diagonal = row[0];
    row[0] = i;
    for (std::size_t j = 1; j <= b.size(); ++j) {
      const bool same = std::tolower(static_cast<unsigned char>(a[i - 1])) ==
                        std::tolower(static_cast<unsigned char>(b[j - 1]));
      const std::size_t next = std::min({row[j] + 1, row[j - 1] + 1, diagonal + (same ? 0 : 1)});
      diagonal = row[j];
      row[j] = next;
    }
  }
  return row[b.size()];
}

// "; nearest: A, B, C" with the (up to) three closest candidates.
std::string nearest(std::string_view name, const std::vector<std::string>& candidates) {
  std::vector<std::pair<std::size_t, std::string>> scored;
  for (const std::string& c : candidates) scored.emplace_back(edit_distance(name, c), c);
  std::sort(scored.begin(), scored.end());
  std::string out;
  for (std::size_t i = 0; i < scored.size() && i < 3; ++i) {
    out += (i == 0 ? "; nearest: " : ", ") + scored[i].second;
  }
  return out;
}

std::string joint_place(std::string_view name) {
  return "joint \"" + std::string(name) + "\"";
}

int find_joint(const Skeleton& skeleton, const std::string& file, const std::string& name) {
  const int j = skeleton.find(name);
  if (j >= 0) return j;
  std::vector<std::string> names;
  for (const Joint& joint : skeleton.joints) names.push_back(joint.name);
  throw InputError(file, joint_place(name), "unknown joint" + nearest(name, names));
}

bool is_rotation(Channel c) {
  return static_cast<int>(c) >= static_cast<int>(Channel::Xrotation);
}
int rotation_axis(Channel c) {
  return static_cast<int>(c) - static_cast<int>(Channel::Xrotation);
}

constexpr double kPi = 3.14159265358979323846;
double radians(double degrees) {
  return degrees * kPi / 180.0;
}

// A limit in radians as the degrees a message shows: "-90", "57.2958".
std::string shown_degrees(double rad) {
  char text[32];
  std::snprintf(text, sizeof text, "%g", rad * 180.0 / kPi);
  return text;
}

}  // namespace

glm::dmat4 actor_root(const glm::dvec3& position, const glm::dquat& orientation) {
  return glm::translate(glm::dmat4(1.0), position) * glm::mat4_cast(orientation);
}

glm::dmat4 chain_base(const ChainModel& chain, const Actor& actor) {
  return actor_root(actor.root_position, actor.root_orientation) * chain.base_in_root;
}

std::vector<double> rest_posture(const ChainModel& chain) {
  std::vector<double> q;
  q.reserve(chain.dofs.size());
  for (const ChainDof& dof : chain.dofs) q.push_back(dof.rest);
  return q;
}

// Position channels of chain joints are taken at zero (folded into the offsets), and joints
// without rotation channels only carry their offset on to the next DOF or the effector: the IK
// moves rotations only.
ChainModel make_chain(const Skeleton& skeleton, const std::string& file, const std::string& base,
                      const std::string& effector) {
  ChainModel chain;
  chain.base_joint = find_joint(skeleton, file, base);
  chain.effector_joint = find_joint(skeleton, file, effector);

  std::vector<int> path;  // effector's parent up to the base
  for (int j = skeleton.joints[chain.effector_joint].parent; j >= 0;
       j = skeleton.joints[j].parent) {
    path.push_back(j);
    if (j == chain.base_joint) break;
  }
  if (path.empty() || path.back() != chain.base_joint) {
    throw InputError(file, joint_place(base),
                     "\"" + base + "\" is not an ancestor of the effector \"" + effector + "\"");
  }
  std::reverse(path.begin(), path.end());

  glm::dvec3 carried(0.0);  // offsets of joints that add no DOF, waiting for the next one
  for (int j : path) {
    const Joint& joint = skeleton.joints[j];
    carried += joint.offset;
    for (std::size_t c = 0; c < joint.channels.size(); ++c) {
      if (!is_rotation(joint.channels[c])) continue;
      ChainDof dof;
      dof.name = joint.name + "." + to_string(joint.channels[c]);
      dof.joint = j;
      dof.channel = joint.first_channel + static_cast<std::uint32_t>(c);
      dof.offset = carried;
      dof.axis = rotation_axis(joint.channels[c]);
      chain.dofs.push_back(std::move(dof));
      carried = glm::dvec3(0.0);
    }
  }
  chain.effector_offset = carried + skeleton.joints[chain.effector_joint].offset;

  if (chain.dofs.empty()) {
    throw InputError(file, joint_place(base),
                     "the chain " + base + ":" + effector + " has no rotation channels");
  }
  if (chain.dofs.size() > kMaxChainDofs) {
    throw InputError(file, joint_place(base),
                     "the chain " + base + ":" + effector + " has " +
                         std::to_string(chain.dofs.size()) + " rotation DOFs, more than " +
                         std::to_string(kMaxChainDofs));
  }

  // At the zero pose every joint above the base is a pure translation. The root's offset counts,
  // its channels do not: actor_root() stands in for them. (actor_root turns the root offset with
  // the actor; FK does not. They agree when that offset is zero, as in every skeleton here.)
  glm::dvec3 above(0.0);
  for (int j = skeleton.joints[chain.base_joint].parent; j >= 0; j = skeleton.joints[j].parent) {
    above += skeleton.joints[j].offset;
  }
  chain.base_in_root = glm::translate(glm::dmat4(1.0), above);
  return chain;
}

void apply_limits(ChainModel& chain, const std::filesystem::path& limits_file) {
  namespace jf = json_fields;
  const jf::Context root{limits_file.string(), {}};
  const nlohmann::json doc = jf::parse_document(limits_file, "massreach.limits/1");
  // "body" is the rest posture of the joints outside the chain (apply_body_rest).
  jf::only_fields(doc, {"format", "dofs", "body"}, root);
  const jf::Context dofs_ctx = root.field("dofs");
  const nlohmann::json& dofs = jf::object(jf::require(doc, "dofs", root), dofs_ctx);

  std::vector<std::string> names;
  for (const ChainDof& dof : chain.dofs) names.push_back(dof.name);
  // Applied to a copy so a bad file leaves the chain as it was.
  std::vector<ChainDof> updated = chain.dofs;
  for (const auto& item : dofs.items()) {
    const jf::Context dof_ctx = dofs_ctx.field(item.key());
    const auto it = std::find(names.begin(), names.end(), item.key());
    if (it == names.end()) dof_ctx.fail("not a DOF of this chain" + nearest(item.key(), names));
    ChainDof& dof = updated[static_cast<std::size_t>(it - names.begin())];
    jf::only_fields(item.value(), {"lower", "upper", "rest", "max_velocity"}, dof_ctx);
    for (const auto& [key, target] :
         {std::pair{"lower", &dof.lower}, std::pair{"upper", &dof.upper},
          std::pair{"rest", &dof.rest}}) {
      if (const nlohmann::json* value = jf::optional(item.value(), key, dof_ctx)) {
        *target = radians(jf::number(*value, dof_ctx.field(key)));
      }
    }
    if (const nlohmann::json* value = jf::optional(item.value(), "max_velocity", dof_ctx)) {
      const double degrees_per_second = jf::number(*value, dof_ctx.field("max_velocity"));
      if (!(degrees_per_second > 0.0)) {
        dof_ctx.field("max_velocity").fail("expected degrees per second above 0");
      }
      dof.max_velocity = radians(degrees_per_second);
    }
    if (!(dof.lower <= dof.rest && dof.rest <= dof.upper)) {
      dof_ctx.fail("expected lower <= rest <= upper, found lower " + shown_degrees(dof.lower) +
                   ", rest " + shown_degrees(dof.rest) + ", upper " + shown_degrees(dof.upper) +
                   " (degrees)");
    }
  }
  chain.dofs = std::move(updated);
}

namespace {

// Human-arm limits in degrees for the right side, per naming scheme and channel. Signs follow
// each skeleton's own axes, checked by FK against its T-pose (tests/test_chain.cpp). The left arm
// is the mirror image in X, which negates Y and Z rotations.
struct DofLimit {
  const char* joint;
  Channel channel;
  double lower, upper, rest;
  double max_velocity;  // degrees per second
};

// Peak joint speeds of fast human arm motion, in degrees per second: the recorded punches of
// Boxing_Toes.bvh turn the shoulder's channels at up to 1640 and the elbow's at up to 2200, the
// collar's at up to 1020 (frame-to-frame differences at 100 Hz). Bounds at reaching speeds (half
// these) held the arm behind the replayed path on a fifth of that take's frames. At 120 Hz these
// allow 5 to 12.5 degrees a frame: well short of the one-frame snaps of 45 degrees and more that
// the bound exists to stop. The shoulder girdle moves least, the elbow and wrist most.
constexpr double kCollarSpeed = 600;
constexpr double kShoulderSpeed = 1200;
constexpr double kElbowSpeed = 1500;
constexpr double kWristSpeed = 1500;

// default_human(): T-pose, palms down. Z adducts the arm (+ is down), Y swings it forward; the
// elbow flexes about Y and twists about X; the wrist flexes about Z (+ toward the palm, down) and
// deviates about Y (+ toward the thumb, forward). Rest: arm hanging 15 degrees out and forward,
// elbow bent 30 degrees.
constexpr DofLimit kDefaultHuman[] = {
    {"RightCollar", Channel::Zrotation, -30, 10, 0, kCollarSpeed},
    {"RightCollar", Channel::Yrotation, -20, 20, 0, kCollarSpeed},
    {"RightArm", Channel::Zrotation, -90, 100, 75, kShoulderSpeed},
    {"RightArm", Channel::Yrotation, -60, 150, 15, kShoulderSpeed},
    {"RightArm", Channel::Xrotation, -90, 90, 0, kShoulderSpeed},
    {"RightForeArm", Channel::Yrotation, 0, 150, 30, kElbowSpeed},
    {"RightForeArm", Channel::Xrotation, -85, 85, 0, kElbowSpeed},
    {"RightHand", Channel::Zrotation, -70, 80, 0, kWristSpeed},
    {"RightHand", Channel::Yrotation, -35, 20, 0, kWristSpeed},
};

// CMU (01_01.bvh): the elbow is a hinge about a tilted axis that BVH spells as Z (- is flexion),
// Y (0..60, with it) and X (0..-110, with it); the ranges and the rest hold the recorded takes.
// The wrist's only recorded channel is X; RThumb points forward, so the palm is down.
constexpr DofLimit kCmu[] = {
    {"RightShoulder", Channel::Zrotation, -30, 10, 0, kCollarSpeed},
    {"RightShoulder", Channel::Yrotation, -20, 20, 0, kCollarSpeed},
    {"RightShoulder", Channel::Xrotation, -10, 10, 0, kCollarSpeed},
    {"RightArm", Channel::Zrotation, -90, 100, 75, kShoulderSpeed},
    {"RightArm", Channel::Yrotation, -60, 150, 10, kShoulderSpeed},
    {"RightArm", Channel::Xrotation, -90, 90, 20, kShoulderSpeed},
    {"RightForeArm", Channel::Zrotation, -150, 0, -18, kElbowSpeed},
    {"RightForeArm", Channel::Yrotation, 0, 60, 28, kElbowSpeed},
    {"RightForeArm", Channel::Xrotation, -110, 10, -5, kElbowSpeed},
    {"RightHand", Channel::Zrotation, -70, 80, 0, kWristSpeed},
    {"RightHand", Channel::Yrotation, -35, 20, 0, kWristSpeed},
    {"RightHand", Channel::Xrotation, -45, 45, 0, kWristSpeed},
};

// Boxing_Toes.bvh: the elbow flexes about Y (+), forward and inward; its Z is no human DOF and is
// held near zero. The palm direction is not recorded, so the wrist is symmetric.
constexpr DofLimit kBoxing[] = {
    {"RightCollar", Channel::Zrotation, -30, 15, 0, kCollarSpeed},
    {"RightCollar", Channel::Yrotation, -20, 25, 0, kCollarSpeed},
    {"RightCollar", Channel::Xrotation, -10, 10, 0, kCollarSpeed},
    {"RightShoulder", Channel::Zrotation, -90, 100, 75, kShoulderSpeed},
    {"RightShoulder", Channel::Xrotation, -90, 90, 0, kShoulderSpeed},
    {"RightShoulder", Channel::Yrotation, -60, 150, 15, kShoulderSpeed},
    {"RightElbow", Channel::Zrotation, -10, 10, 0, kElbowSpeed},
    {"RightElbow", Channel::Xrotation, -85, 85, 0, kElbowSpeed},
    {"RightElbow", Channel::Yrotation, 0, 150, 30, kElbowSpeed},
    {"RightWrist", Channel::Zrotation, -75, 75, 0, kWristSpeed},
    {"RightWrist", Channel::Yrotation, -30, 30, 0, kWristSpeed},
    {"RightWrist", Channel::Xrotation, -45, 45, 0, kWristSpeed},
};

std::span<const DofLimit> scheme_of(const Skeleton& skeleton) {
  const auto has = [&](const char* name) { return skeleton.find(name) >= 0; };
  if (has("RightElbow") || has("LeftElbow")) return kBoxing;
  if (has("RightForeArm") || has("LeftForeArm")) {
    if (has("RightCollar") || has("LeftCollar")) return kDefaultHuman;
    return kCmu;
  }
  return {};
}

}  // namespace

void apply_default_limits(ChainModel& chain, const Skeleton& skeleton) {
  const std::span<const DofLimit> table = scheme_of(skeleton);
  for (ChainDof& dof : chain.dofs) {
    const Joint& joint = skeleton.joints[dof.joint];
    const Channel channel = joint.channels[dof.channel - joint.first_channel];
    const bool left = joint.name.starts_with("Left");
    const std::string right_name = left ? "Right" + joint.name.substr(4) : joint.name;
    dof.lower = -kPi;
    dof.upper = kPi;
    dof.rest = 0.0;
    dof.max_velocity = ChainDof{}.max_velocity;
    for (const DofLimit& limit : table) {
      if (right_name != limit.joint || channel != limit.channel) continue;
      const bool mirror = left && channel != Channel::Xrotation;
      dof.lower = radians(mirror ? -limit.upper : limit.lower);
      dof.upper = radians(mirror ? -limit.lower : limit.upper);
      dof.rest = radians(mirror ? -limit.rest : limit.rest);
      dof.max_velocity = radians(limit.max_velocity);
    }
  }
}

namespace {

// "X,Y,Z": three finite numbers, or nullopt.
std::optional<glm::dvec3> parse_point(const std::string& text) {
  glm::dvec3 point(0.0);
  const char* at = text.data();
  const char* const end = text.data() + text.size();
  for (int i = 0; i < 3; ++i) {
    if (i > 0) {
      if (at == end || *at != ',') return std::nullopt;
      ++at;
    }
    const auto [stop, ec] = std::from_chars(at, end, point[i]);
    if (ec != std::errc() || !std::isfinite(point[i])) return std::nullopt;
    at = stop;
  }
  if (at != end) return std::nullopt;
  return point;
}

bool names_elbow(std::string joint) {
  std::transform(joint.begin(), joint.end(), joint.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return joint.ends_with("forearm") || joint.ends_with("elbow") || joint.ends_with("lowerarm");
}

}  // namespace

ElbowHint make_elbow_hint(const ChainModel& chain, const std::string& hint,
                          const std::string& option) {
  ElbowHint result;
  if (hint.empty()) return result;
  const std::optional<glm::dvec3> point = parse_point(hint);
  if (hint != "down" && hint != "out" && !point) {
    throw InputError(option, hint, "expected down, out or a point X,Y,Z (metres, root frame)");
  }
  const auto elbow = std::find_if(chain.dofs.begin(), chain.dofs.end(), [](const ChainDof& dof) {
    return names_elbow(dof.name.substr(0, dof.name.rfind('.')));
  });
  if (elbow == chain.dofs.end()) {
    throw InputError(option, hint,
                     "the chain has no elbow: no joint named *ForeArm, *Elbow or *lowerarm");
  }
  if (elbow == chain.dofs.begin()) {
    throw InputError(option, hint,
                     "the chain starts at the elbow: no DOF of it moves the elbow (start the "
                     "--chain above it)");
  }
  result.dof = static_cast<std::uint32_t>(elbow - chain.dofs.begin());
  // Root frame to base frame: base_in_root is rigid.
  const glm::dmat3 to_base = glm::transpose(glm::dmat3(chain.base_in_root));
  const glm::dvec3 base_origin(chain.base_in_root[3]);
  if (point) {
    result.kind = ElbowHint::Kind::Point;
    result.value = to_base * (*point - base_origin);
    return result;
  }
  result.kind = ElbowHint::Kind::Direction;
  if (hint == "down") {
    result.value = to_base * glm::dvec3(0.0, -1.0, 0.0);
    return result;
  }
  const double side = glm::dvec3(chain.base_in_root * glm::dvec4(chain.dofs[0].offset, 1.0)).x;
  if (std::abs(side) < 1e-6) {
    throw InputError(option, hint,
                     "the chain's first joint lies on the body's mid-plane (root x = 0): out has "
                     "no side");
  }
  result.value = to_base * glm::dvec3(side > 0.0 ? 1.0 : -1.0, 0.0, 0.0);
  return result;
}

}  // namespace massreach
