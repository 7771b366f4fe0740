// The pose of the joints the IK does not move: the natural standing pose of each known skeleton,
// a frame of a take, and the chain's base following whichever is chosen.
#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include <catch2/catch.hpp>
#include <glm/gtc/quaternion.hpp>

#include "massreach/body_pose.hpp"
#include "massreach/error.hpp"
#include "massreach/ik.hpp"
#include "massreach/skeleton.hpp"
#include "support.hpp"

using namespace massreach;
using namespace massreach::test;

namespace {

constexpr double kDegrees = 180.0 / 3.14159265358979323846;

struct Known {
  const char* name;
  Skeleton skeleton;
};

std::vector<Known> known_skeletons() {
  Skeleton cmu = read_bvh(kBvhDir / "01_01.bvh").skeleton;
  scale_skeleton(cmu, 0.056444);
  Skeleton boxing = read_bvh(kBvhDir / "Boxing_Toes.bvh").skeleton;
  scale_skeleton(boxing, 0.01);
  return {{"built-in human", default_human()}, {"CMU", cmu}, {"Boxing_Toes", boxing}};
}

glm::dvec3 at(const std::vector<glm::dmat4>& world, const Skeleton& s, const std::string& joint) {
  const int j = s.find(joint);
  REQUIRE(j >= 0);
  return glm::dvec3(world[j][3]);
}

// The hip joint and the ankle two joints below it.
std::pair<std::string, std::string> leg(const Skeleton& s, const std::string& side) {
  if (s.find(side + "UpLeg") >= 0) return {side + "UpLeg", side + "Foot"};
  return {side + "Hip", side + "Ankle"};
}

}  // namespace

TEST_CASE("the natural body pose stands: arms hanging at the sides, legs straight down",
          "[cpu][body]") {
  for (const Known& known : known_skeletons()) {
    INFO(known.name);
    const Skeleton& s = known.skeleton;
    const std::vector<double> natural = natural_body_pose(s);
    REQUIRE(natural.size() == s.channel_count);
    const std::vector<glm::dmat4> world = forward_kinematics(s, natural);
    const std::vector<glm::dmat4> zero =
        forward_kinematics(s, std::vector<double>(s.channel_count, 0.0));
    for (const bool left : {true, false}) {
      const auto arm = known_arm_chain(s, left);
      REQUIRE(arm);
      INFO(arm->first << ":" << arm->second);
      const ChainModel chain = make_chain(s, "test", arm->first, arm->second);
      const double reach = chain_reach(chain);
      const glm::dvec3 shoulder = at(world, s, arm->first), hand = at(world, s, arm->second);
      // In the T-pose of the zero pose the hand is level with the shoulder, a reach away; here it
      // hangs well below it, not far out to the side.
      CHECK(at(zero, s, arm->second).y == Approx(at(zero, s, arm->first).y).margin(0.02));
      CHECK(hand.y < shoulder.y - 0.6 * reach);
      CHECK(std::abs(hand.x - shoulder.x) < 0.35 * reach);

      const auto [hip, ankle] = leg(s, left ? "Left" : "Right");
      const glm::dvec3 down = at(world, s, ankle) - at(world, s, hip);
      INFO(hip << " to " << ankle << ": " << down.x << ", " << down.y << ", " << down.z);
      CHECK(std::hypot(down.x, down.z) < 1e-9);
      CHECK(down.y < 0.0);
      // The foot keeps the zero pose's world orientation.
      const int foot = s.find(ankle);
      for (int col = 0; col < 3; ++col) {
        for (int row = 0; row < 3; ++row) {
          CHECK(world[foot][col][row] == Approx(zero[foot][col][row]).margin(1e-9));
        }
      }
    }
  }
}

TEST_CASE("the natural pose straightens CMU's splayed legs and mirrors the arms", "[cpu][body]") {
  const std::vector<Known> known = known_skeletons();
  // CMU's zero pose splays the legs about 20 degrees: the pose had to turn them.
  const Skeleton& cmu = known[1].skeleton;
  const std::vector<glm::dmat4> zero =
      forward_kinematics(cmu, std::vector<double>(cmu.channel_count, 0.0));
  const glm::dvec3 splay = at(zero, cmu, "LeftFoot") - at(zero, cmu, "LeftUpLeg");
  CHECK(std::atan2(std::hypot(splay.x, splay.z), -splay.y) * kDegrees > 15.0);

  // The built-in human is symmetric: its left arm hangs as the mirror image of the right.
  const Skeleton& human = known[0].skeleton;
  const std::vector<glm::dmat4> world = forward_kinematics(human, natural_body_pose(human));
  const glm::dvec3 left = at(world, human, "LeftHand_end"),
                   right = at(world, human, "RightHand_end");
  CHECK(left.x == Approx(-right.x).margin(1e-12));
  CHECK(left.y == Approx(right.y).margin(1e-12));
  CHECK(left.z == Approx(right.z).margin(1e-12));
}

TEST_CASE("set_joint_rotation gives the joint's own channels the rotation asked for",
          "[cpu][body]") {
  std::mt19937_64 rng(7);
  const Skeleton human = default_human();
  const Joint& spine = human.joints[human.find("Spine")];  // Z X Y
  for (int i = 0; i < 50; ++i) {
    const glm::dmat3 r = glm::mat3_cast(random_rotation(rng));
    std::vector<double> pose(human.channel_count, 0.0);
    set_joint_rotation(spine, r, pose);
    const glm::dmat4 world = forward_kinematics(human, pose)[human.find("Spine")];
    for (int col = 0; col < 3; ++col) {
      for (int row = 0; row < 3; ++row) CHECK(world[col][row] == Approx(r[col][row]).margin(1e-9));
    }
  }
  // The right collar has Z and Y only: a turn about X does not fit it.
  std::vector<double> pose(human.channel_count, 0.0);
  const Joint& collar = human.joints[human.find("RightCollar")];
  set_joint_rotation(collar, glm::mat3_cast(glm::angleAxis(0.3, glm::dvec3(0, 1, 0))), pose);
  CHECK(pose[collar.first_channel + 1] == Approx(0.3 * kDegrees));
  CHECK_THROWS_AS(
      set_joint_rotation(collar, glm::mat3_cast(glm::angleAxis(0.3, glm::dvec3(1, 0, 0))), pose),
      Error);
}

TEST_CASE("a frame of a take poses the body, and the chain's base follows it", "[cpu][body]") {
  const BvhFile take = read_bvh(kBvhDir / "01_01.bvh");
  Skeleton cmu = take.skeleton;
  scale_skeleton(cmu, 0.056444);
  const std::vector<double> frame = motion_frame(cmu, take.motion, "01_01.bvh", 200);
  REQUIRE(frame.size() == cmu.channel_count);
  CHECK(frame[7] == take.motion.values[200 * cmu.channel_count + 7]);
  CHECK_THROWS_WITH(motion_frame(cmu, take.motion, "01_01.bvh", 2752),
                    Catch::Contains("01_01.bvh") && Catch::Contains("no frame 2752") &&
                        Catch::Contains("2752 frames"));

  ChainModel chain = make_chain(cmu, "test", "RightArm", "RightHand");
  const ChainModel zero_pose = chain;
  follow_body_pose(chain, cmu, frame);
  // With the root's channels at zero, the chain's effector by the chain model and by FK of the
  // whole skeleton in that pose agree: the base sits where the pose puts the arm.
  std::vector<double> pose = frame;
  std::fill_n(pose.begin(), cmu.joints.front().channels.size(), 0.0);
  std::vector<double> q;
  for (const ChainDof& dof : chain.dofs) q.push_back(pose[dof.channel] / kDegrees);
  const glm::dvec3 by_fk(forward_kinematics(cmu, pose)[chain.effector_joint][3]);
  CHECK(glm::length(effector_position(chain, chain.base_in_root, q) - by_fk) < 1e-12);
  // The take bends the spine at that frame: the zero-pose base would miss by centimetres.
  CHECK(glm::length(effector_position(zero_pose, zero_pose.base_in_root, q) - by_fk) > 0.01);
}
