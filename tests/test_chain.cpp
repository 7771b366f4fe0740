// Arm chains cut from skeletons, joint limits, and the actor's root transform.
#include <cmath>
#include <filesystem>
#include <functional>
#include <random>
#include <string>
#include <tuple>
#include <vector>

#include <catch2/catch.hpp>
#include <glm/geometric.hpp>
#include <glm/gtc/matrix_transform.hpp>
#include <glm/gtc/quaternion.hpp>

#include "massreach/error.hpp"
#include "massreach/ik.hpp"
#include "massreach/skeleton.hpp"
#include "support.hpp"

using namespace massreach;
using namespace massreach::test;
using Catch::Matchers::Contains;
namespace fs = std::filesystem;

namespace {

constexpr double kPi = 3.14159265358979323846;

std::vector<std::string> dof_names(const ChainModel& chain) {
  std::vector<std::string> names;
  for (const ChainDof& d : chain.dofs) names.push_back(d.name);
  return names;
}

// The chain's own composition, written out here rather than taken from the solver: translate by
// each DOF's offset, rotate about its axis, and finally step to the effector.
struct ChainPoints {
  std::vector<glm::dvec3> dof_origins;
  glm::dvec3 effector{0.0};
};

ChainPoints compose(const ChainModel& chain, const glm::dmat4& base, const std::vector<double>& q) {
  ChainPoints p;
  glm::dmat4 m = base;
  for (std::size_t i = 0; i < chain.dofs.size(); ++i) {
    const ChainDof& d = chain.dofs[i];
    m = glm::translate(m, d.offset);
    p.dof_origins.push_back(glm::dvec3(m[3]));
    glm::dvec3 axis(0.0);
    axis[d.axis] = 1.0;
    m = glm::rotate(m, q[i], axis);
  }
  p.effector = glm::dvec3(m * glm::dvec4(chain.effector_offset, 1.0));
  return p;
}

// The skeleton's frame of channel values for chain joint values q (radians), the rest zero.
std::vector<double> frame_for(const Skeleton& s, const ChainModel& chain,
                              const std::vector<double>& q) {
  std::vector<double> values(s.channel_count, 0.0);
  for (std::size_t i = 0; i < chain.dofs.size(); ++i) {
    values[chain.dofs[i].channel] = q[i] * 180.0 / kPi;
  }
  return values;
}

glm::dvec3 joint_at(const Skeleton& s, const std::vector<double>& values, const std::string& name) {
  const int j = s.find(name);
  REQUIRE(j >= 0);
  return glm::dvec3(forward_kinematics(s, values)[j][3]);
}

std::vector<double> rest_of(const ChainModel& chain) {
  std::vector<double> q;
  for (const ChainDof& d : chain.dofs) q.push_back(d.rest);
  return q;
}

std::size_t dof_index(const ChainModel& chain, const std::string& name) {
  for (std::size_t i = 0; i < chain.dofs.size(); ++i) {
    if (chain.dofs[i].name == name) return i;
  }
  FAIL("no DOF " << name);
  return 0;
}

void require_input_error(const std::function<void()>& f, const std::string& file,
                         const std::string& place, const std::string& what) {
  try {
    f();
    FAIL("no error");
  } catch (const InputError& e) {
    INFO(e.what());
    CHECK(e.file() == file);
    CHECK(e.place() == place);
    CHECK_THAT(e.what(), Contains(file) && Contains(place) && Contains(what));
  }
}

}  // namespace

TEST_CASE("make_chain cuts the arm out of the CMU, Boxing and built-in skeletons", "[cpu][chain]") {
  const Skeleton cmu = read_bvh(kBvhDir / "01_01.bvh").skeleton;
  // The effector is the wrist's origin: RightHand's own channels do not move it.
  const ChainModel c = make_chain(cmu, "01_01.bvh", "RightArm", "RightHand");
  CHECK(dof_names(c) == std::vector<std::string>{"RightArm.Zrotation", "RightArm.Yrotation",
                                                 "RightArm.Xrotation", "RightForeArm.Zrotation",
                                                 "RightForeArm.Yrotation",
                                                 "RightForeArm.Xrotation"});
  const int arm = cmu.find("RightArm"), forearm = cmu.find("RightForeArm");
  CHECK(c.dofs[0].joint == arm);
  CHECK(c.dofs[0].channel == cmu.joints[arm].first_channel);
  CHECK(c.dofs[4].channel == cmu.joints[forearm].first_channel + 1);
  CHECK(c.dofs[0].axis == 2);
  CHECK(c.dofs[1].axis == 1);
  CHECK(c.dofs[2].axis == 0);
  CHECK(c.dofs[0].offset == cmu.joints[arm].offset);
  CHECK(c.dofs[1].offset == glm::dvec3(0.0));
  CHECK(c.dofs[3].offset == cmu.joints[forearm].offset);
  CHECK(c.effector_offset == cmu.joints[cmu.find("RightHand")].offset);
  CHECK(c.base_joint == arm);
  CHECK(c.effector_joint == cmu.find("RightHand"));

  const Skeleton boxing = read_bvh(kBvhDir / "Boxing_Toes.bvh").skeleton;
  const ChainModel b = make_chain(boxing, "Boxing_Toes.bvh", "RightShoulder", "RightWrist");
  CHECK(dof_names(b) == std::vector<std::string>{"RightShoulder.Zrotation",
                                                 "RightShoulder.Xrotation",
                                                 "RightShoulder.Yrotation", "RightElbow.Zrotation",
                                                 "RightElbow.Xrotation", "RightElbow.Yrotation"});
  CHECK(make_chain(boxing, "Boxing_Toes.bvh", "RightCollar", "RightWrist_end").dofs.size() == 12);

  const Skeleton human = default_human();
  const ChainModel h = make_chain(human, "human", "RightArm", "RightHand_end");
  CHECK(dof_names(h) == std::vector<std::string>{"RightArm.Zrotation", "RightArm.Yrotation",
                                                 "RightArm.Xrotation", "RightForeArm.Yrotation",
                                                 "RightForeArm.Xrotation", "RightHand.Zrotation",
                                                 "RightHand.Yrotation"});
  CHECK(make_chain(human, "human", "LeftArm", "LeftHand_end").dofs.size() == 7);
}

TEST_CASE("the chain at zero and other poses matches forward kinematics", "[cpu][chain]") {
  const Skeleton cmu = read_bvh(kBvhDir / "01_01.bvh").skeleton;
  const Skeleton boxing = read_bvh(kBvhDir / "Boxing_Toes.bvh").skeleton;
  const Skeleton human = default_human();
  struct Case {
    const Skeleton* s;
    const char* base;
    const char* effector;
  };
  for (const Case& k :
       {Case{&cmu, "RightArm", "RightHand"}, Case{&cmu, "LeftShoulder", "LFingers"},
        Case{&cmu, "Spine", "RightHand"}, Case{&boxing, "RightCollar", "RightWrist_end"},
        Case{&human, "RightArm", "RightHand_end"}, Case{&human, "Chest", "LeftHand_end"}}) {
    INFO(k.base << ":" << k.effector);
    const ChainModel chain = make_chain(*k.s, "test", k.base, k.effector);
    const glm::dmat4 base =
        actor_root(glm::dvec3(0.0), glm::dquat(1, 0, 0, 0)) * chain.base_in_root;
    std::vector<double> q(chain.dofs.size(), 0.0);
    CHECK(glm::distance(compose(chain, base, q).effector,
                        joint_at(*k.s, frame_for(*k.s, chain, q), k.effector)) < 1e-12);
    // Bent: each DOF at its own angle, so a wrong channel, axis or order shows.
    for (std::size_t i = 0; i < q.size(); ++i) q[i] = 0.3 + 0.17 * static_cast<double>(i);
    const std::vector<double> values = frame_for(*k.s, chain, q);
    const ChainPoints p = compose(chain, base, q);
    CHECK(glm::distance(p.effector, joint_at(*k.s, values, k.effector)) < 1e-9);
    CHECK(glm::distance(p.dof_origins[0],
                        joint_at(*k.s, values, k.s->joints[chain.dofs[0].joint].name)) < 1e-9);
  }
  // The actor's root pose stands in for the root's channels.
  const ChainModel chain = make_chain(human, "human", "RightArm", "RightHand_end");
  std::vector<double> values(human.channel_count, 0.0);
  values[0] = 1.0, values[1] = kDefaultHumanPelvisHeight, values[2] = -2.0;
  values[4] = 90.0;  // Hips Yrotation
  const glm::dquat turn = glm::angleAxis(kPi / 2, glm::dvec3(0, 1, 0));
  const glm::dmat4 base =
      actor_root(glm::dvec3(1.0, kDefaultHumanPelvisHeight, -2.0), turn) * chain.base_in_root;
  CHECK(glm::distance(compose(chain, base, std::vector<double>(7, 0.0)).effector,
                      joint_at(human, values, "RightHand_end")) < 1e-12);
}

TEST_CASE("make_chain names the joint it cannot use", "[cpu][chain]") {
  const Skeleton human = default_human();
  SECTION("unknown names suggest the nearest") {
    require_input_error([&] { make_chain(human, "human.bvh", "RightForarm", "RightHand_end"); },
                        "human.bvh", "joint \"RightForarm\"", "nearest: RightForeArm");
    require_input_error([&] { make_chain(human, "human.bvh", "RightArm", "righthand_END"); },
                        "human.bvh", "joint \"righthand_END\"", "nearest: RightHand_end, ");
  }
  SECTION("base not an ancestor of the effector") {
    require_input_error([&] { make_chain(human, "human.bvh", "LeftArm", "RightHand_end"); },
                        "human.bvh", "joint \"LeftArm\"", "not an ancestor");
    require_input_error([&] { make_chain(human, "human.bvh", "RightHand", "RightHand"); },
                        "human.bvh", "joint \"RightHand\"", "not an ancestor");
  }
  SECTION("no rotation DOFs") {
    Skeleton s;
    s.joints.push_back({"Root", -1, {0, 0, 0}, {Channel::Xposition}, false, 0});
    s.joints.push_back({"Bone", 0, {0, 1, 0}, {}, false, 1});
    s.joints.push_back({"Bone_end", 1, {0, 1, 0}, {}, true, 1});
    s.channel_count = 1;
    require_input_error([&] { make_chain(s, "flat.bvh", "Root", "Bone_end"); }, "flat.bvh",
                        "joint \"Root\"", "no rotation channels");
  }
  SECTION("more DOFs than kMaxChainDofs") {
    require_input_error([&] { make_chain(human, "human.bvh", "Hips", "RightHand_end"); },
                        "human.bvh", "joint \"Hips\"", "18 rotation DOFs, more than 16");
  }
}

TEST_CASE("joints without rotations fold into the next offset", "[cpu][chain]") {
  Skeleton s;
  s.joints.push_back({"Root", -1, {0, 5, 0}, {Channel::Xposition, Channel::Zrotation}, false, 0});
  s.joints.push_back({"A", 0, {1, 0, 0}, {Channel::Xposition, Channel::Yrotation}, false, 2});
  s.joints.push_back({"Fixed", 1, {0, 2, 0}, {}, false, 4});
  s.joints.push_back({"B", 2, {0, 0, 3}, {Channel::Xrotation}, false, 4});
  s.joints.push_back({"Tip", 3, {0, 0, 4}, {}, false, 5});
  s.channel_count = 5;
  const ChainModel chain = make_chain(s, "t", "A", "Tip");
  REQUIRE(chain.dofs.size() == 2);
  CHECK(chain.dofs[0].channel == 3);
  CHECK(chain.dofs[1].offset == glm::dvec3(0, 2, 3));
  CHECK(chain.effector_offset == glm::dvec3(0, 0, 4));
  CHECK(glm::dvec3(chain.base_in_root[3]) == glm::dvec3(0, 5, 0));
  // A chain ending past a fixed joint carries it into the effector offset.
  CHECK(make_chain(s, "t", "Root", "B").effector_offset == glm::dvec3(0, 2, 3));
}

TEST_CASE("apply_limits reads massreach.limits/1 in degrees", "[cpu][chain]") {
  TempDir dir;
  const Skeleton human = default_human();
  const ChainModel original = make_chain(human, "human", "RightArm", "RightHand_end");
  const fs::path path = dir / "limits.json";
  const auto write = [&](const std::string& text) { write_text(path, text); };

  write(R"({"format": "massreach.limits/1", "dofs": {
      "RightArm.Zrotation": {"lower": -90, "upper": 120, "rest": 10, "max_velocity": 360},
      "RightForeArm.Yrotation": {"upper": 100}}})");
  ChainModel chain = original;
  apply_limits(chain, path);
  CHECK(chain.dofs[0].lower == Approx(-kPi / 2));
  CHECK(chain.dofs[0].upper == Approx(120 * kPi / 180));
  CHECK(chain.dofs[0].rest == Approx(10 * kPi / 180));
  CHECK(chain.dofs[3].upper == Approx(100 * kPi / 180));
  CHECK(chain.dofs[3].lower == original.dofs[3].lower);  // missing entries keep their values
  CHECK(chain.dofs[1].upper == original.dofs[1].upper);
  CHECK(chain.dofs[0].max_velocity == Approx(2 * kPi));  // degrees per second in the file
  CHECK(chain.dofs[3].max_velocity == original.dofs[3].max_velocity);

  const std::string file = path.string();
  const auto fails = [&](const std::string& text, const std::string& place,
                         const std::string& what) {
    write(text);
    ChainModel c = original;
    require_input_error([&] { apply_limits(c, path); }, file, place, what);
    // A bad file changes nothing, not even the entries before the bad one.
    for (std::size_t i = 0; i < c.dofs.size(); ++i) {
      CHECK(c.dofs[i].lower == original.dofs[i].lower);
      CHECK(c.dofs[i].upper == original.dofs[i].upper);
      CHECK(c.dofs[i].rest == original.dofs[i].rest);
      CHECK(c.dofs[i].max_velocity == original.dofs[i].max_velocity);
    }
  };
  fails(R"({"format": "massreach.limits/2", "dofs": {}})", "format",
        "expected \"massreach.limits/1\", found \"massreach.limits/2\"");
  fails(R"({"dofs": {}})", "format", "required field is missing");
  fails(R"({"format": "massreach.limits/1"})", "dofs", "required field is missing");
  fails(R"({"format": "massreach.limits/1", "dofs": [1]})", "dofs",
        "expected an object, found an array of 1");
  fails(R"(["massreach.limits/1"])", "top level", "expected an object, found an array of 1");
  fails(R"({"format": "massreach.limits/1", "dofs": {}, "extra": 1})", "extra",
        "unknown field (expected one of: format, dofs, body)");
  // Entries are read in key order: RightArm.Xrotation is applied to the copy before the
  // misspelt RightArm.Zrot fails.
  fails(R"({"format": "massreach.limits/1", "dofs": {"RightArm.Xrotation": {"upper": 5},
        "RightArm.Zrot": {}}})",
        "dofs.RightArm.Zrot", "not a DOF of this chain; nearest: RightArm.Zrotation");
  fails(R"({"format": "massreach.limits/1", "dofs": {"RightArm.Zrotation": 90}})",
        "dofs.RightArm.Zrotation", "expected an object, found a number (90)");
  fails(
      R"({"format": "massreach.limits/1", "dofs": {"RightArm.Zrotation": {"lower": 10, "upper": -10, "rest": 0}}})",
      "dofs.RightArm.Zrotation",
      "expected lower <= rest <= upper, found lower 10, rest 0, upper -10 (degrees)");
  fails(
      R"({"format": "massreach.limits/1", "dofs": {"RightArm.Zrotation": {"lower": -90, "upper": 90, "rest": 200}}})",
      "dofs.RightArm.Zrotation",
      "expected lower <= rest <= upper, found lower -90, rest 200, upper 90 (degrees)");
  fails(R"({"format": "massreach.limits/1", "dofs": {"RightArm.Zrotation": {"upper": "90"}}})",
        "dofs.RightArm.Zrotation.upper", "expected a number, found a string \"90\"");
  fails(R"({"format": "massreach.limits/1", "dofs": {"RightArm.Zrotation": {"uper": 90}}})",
        "dofs.RightArm.Zrotation.uper",
        "unknown field (expected one of: lower, upper, rest, max_velocity)");
  fails(R"({"format": "massreach.limits/1", "dofs": {"RightArm.Zrotation": {"max_velocity": 0}}})",
        "dofs.RightArm.Zrotation.max_velocity", "expected degrees per second above 0");
  fails(R"({"format": "massreach.limits/1", "dofs": {"RightArm.Zrotation": {"max_velocity": -5}}})",
        "dofs.RightArm.Zrotation.max_velocity", "expected degrees per second above 0");
  fails(
      "{\"format\": \"massreach.limits/1\",\n \"dofs\": {\"RightArm.Zrotation\": {\"upper\": "
      "1e999}}}",
      "line 2, column 43", "invalid JSON");
  fails(
      "{\"format\": \"massreach.limits/1\",\n \"dofs\": {\n  \"RightArm.Zrotation\": {\"upper\": "
      "90,}}}",
      "line 3, column 38", "invalid JSON");
  const fs::path absent = dir / "absent.json";
  ChainModel c = original;
  require_input_error([&] { apply_limits(c, absent); }, absent.string(), "file", "cannot open");
}

TEST_CASE("default limits hold a natural rest and flex each elbow forward", "[cpu][chain]") {
  const Skeleton cmu = read_bvh(kBvhDir / "01_01.bvh").skeleton;
  const Skeleton boxing = read_bvh(kBvhDir / "Boxing_Toes.bvh").skeleton;
  const Skeleton human = default_human();
  struct Arm {
    const Skeleton* s;
    std::string shoulder, elbow, wrist, flexion;  // flexion: the elbow's main flexion DOF
    double flexion_sign;                          // + when flexing raises that DOF
  };
  const std::vector<Arm> arms{
      {&human, "RightArm", "RightForeArm", "RightHand", "RightForeArm.Yrotation", 1},
      {&human, "LeftArm", "LeftForeArm", "LeftHand", "LeftForeArm.Yrotation", -1},
      {&cmu, "RightArm", "RightForeArm", "RightHand", "RightForeArm.Zrotation", -1},
      {&cmu, "LeftArm", "LeftForeArm", "LeftHand", "LeftForeArm.Zrotation", 1},
      {&boxing, "RightShoulder", "RightElbow", "RightWrist", "RightElbow.Yrotation", 1},
      {&boxing, "LeftShoulder", "LeftElbow", "LeftWrist", "LeftElbow.Yrotation", -1},
  };
  for (const Arm& a : arms) {
    INFO(a.shoulder << " of a skeleton with " << a.s->joints.size() << " joints");
    ChainModel chain = make_chain(*a.s, "test", a.shoulder, a.wrist);
    apply_default_limits(chain, *a.s);
    for (const ChainDof& d : chain.dofs) {
      INFO(d.name);
      CHECK(d.lower <= d.rest);
      CHECK(d.rest <= d.upper);
      CHECK(d.upper - d.lower < 2 * kPi);  // every arm DOF got a human range
      // Human joint speeds: at most 12.5 degrees a frame at 120 Hz (a snap is 45 and more).
      CHECK(d.max_velocity >= 200 * kPi / 180);
      CHECK(d.max_velocity <= 1500 * kPi / 180);
    }
    CHECK(chain.dofs[dof_index(chain, a.flexion)].max_velocity == Approx(1500 * kPi / 180));
    const std::size_t f = dof_index(chain, a.flexion);
    const ChainDof& flex = chain.dofs[f];
    // The elbow flexes from straight (0) to 150 degrees on the side of its sign, never past.
    CHECK((a.flexion_sign > 0 ? flex.lower : -flex.upper) == Approx(0.0).margin(1e-12));
    CHECK((a.flexion_sign > 0 ? flex.upper : -flex.lower) == Approx(150 * kPi / 180));

    const auto pose = [&](const std::vector<double>& q) {
      const std::vector<double> values = frame_for(*a.s, chain, q);
      const glm::dvec3 s = joint_at(*a.s, values, a.shoulder), e = joint_at(*a.s, values, a.elbow),
                       w = joint_at(*a.s, values, a.wrist);
      const glm::dvec3 upper = glm::normalize(e - s), fore = glm::normalize(w - e);
      const double angle = std::acos(glm::clamp(glm::dot(upper, fore), -1.0, 1.0)) * 180 / kPi;
      // Where flexion took the forearm, across the upper arm.
      const glm::dvec3 across = glm::normalize(fore - glm::dot(fore, upper) * upper);
      return std::tuple{s, w, angle, across};
    };
    std::vector<double> q = rest_of(chain);
    const auto [s, w, angle, across] = pose(q);
    // Rest: the arm hangs with the hand below the shoulder and ahead of it, the elbow a little
    // bent, the forearm forward.
    CHECK(w.y < s.y);
    CHECK(w.z > s.z);
    CHECK(angle > 15);
    CHECK(angle < 60);
    CHECK(across.z > 0.7);
    // Flexing further (the main DOF to 90% of its range) bends the forearm up and forward in
    // front of the body, not back through the upper arm.
    q[f] = 0.9 * (a.flexion_sign > 0 ? flex.upper : flex.lower);
    const auto [s2, w2, angle2, across2] = pose(q);
    CHECK(angle2 > angle + 30);
    CHECK(across2.z > 0.5);
    CHECK(w2.z > s2.z);
  }
  // Names outside the known schemes keep the full circle.
  ChainModel spine = make_chain(human, "human", "Spine", "Neck");
  apply_default_limits(spine, human);
  for (const ChainDof& d : spine.dofs) {
    CHECK(d.lower == Approx(-kPi));
    CHECK(d.upper == Approx(kPi));
    CHECK(d.max_velocity == Approx(720 * kPi / 180));
  }
}

TEST_CASE("actor_root is T(position) R(orientation)", "[cpu][chain]") {
  const glm::dquat r = glm::angleAxis(0.7, glm::normalize(glm::dvec3(1, 2, 3)));
  const glm::dmat4 m = actor_root(glm::dvec3(4, 5, 6), r);
  const glm::dvec3 p(0.3, -0.2, 0.9);
  const glm::dvec3 expected = glm::dvec3(4, 5, 6) + r * p;
  CHECK(glm::distance(glm::dvec3(m * glm::dvec4(p, 1.0)), expected) < 1e-12);
}

TEST_CASE("with the effector's rotation the chain's last frame is the effector joint's frame",
          "[cpu][chain][orientation]") {
  // Orientation-aware IK solves for the rotation the takes record (the effector joint's world
  // rotation): the wrist's channels join the chain and leave the effector point where it was.
  Skeleton cmu = read_bvh(kBvhDir / "01_01.bvh").skeleton;
  const ChainModel point = make_chain(cmu, "01_01.bvh", "RightArm", "RightHand");
  const ChainModel frame = make_chain(cmu, "01_01.bvh", "RightArm", "RightHand", true);
  const int hand = cmu.find("RightHand");
  REQUIRE(frame.dofs.size() == point.dofs.size() + 3);
  CHECK(frame.dofs.back().joint == hand);
  CHECK(frame.dofs[point.dofs.size()].offset == cmu.joints[hand].offset);
  CHECK(frame.effector_offset == glm::dvec3(0.0));
  // An end site has no channels: its chain is the same either way.
  const Skeleton human = default_human();
  const ChainModel to_end = make_chain(human, "t", "RightArm", "RightHand_end");
  const ChainModel to_end_frame = make_chain(human, "t", "RightArm", "RightHand_end", true);
  CHECK(dof_names(to_end_frame) == dof_names(to_end));
  CHECK(to_end_frame.effector_offset == to_end.effector_offset);

  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> angle(-1.0, 1.0);
  const glm::dmat4 base = chain_base(frame, Actor{});
  for (int i = 0; i < 20; ++i) {
    std::vector<double> pose(cmu.channel_count, 0.0), q;
    for (const ChainDof& dof : frame.dofs) {
      q.push_back(angle(rng));
      pose[dof.channel] = q.back() * 180.0 / kPi;
    }
    const std::vector<glm::dmat4> world = forward_kinematics(cmu, pose);
    const glm::dquat expected = glm::quat_cast(glm::dmat3(world[hand]));
    CHECK(rotation_angle(effector_rotation(frame, base, q), expected) < 1e-9);
    CHECK(glm::length(effector_position(frame, base, q) - glm::dvec3(world[hand][3])) < 1e-9);
    const std::vector<double> arm_only(q.begin(), q.begin() + std::ptrdiff_t(point.dofs.size()));
    CHECK(glm::length(effector_position(point, base, arm_only) -
                      effector_position(frame, base, q)) < 1e-9);
  }
}
