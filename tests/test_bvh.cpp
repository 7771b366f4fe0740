// BVH reading and writing, forward kinematics and the built-in virtual human.
#include <sys/stat.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>

#include <catch2/catch.hpp>
#include <glm/gtc/matrix_transform.hpp>

#include "massreach/error.hpp"
#include "massreach/skeleton.hpp"
#include "support.hpp"

using namespace massreach;
using namespace massreach::test;
namespace fs = std::filesystem;

namespace {

// What the file says, counted straight from its lines rather than through read_bvh.
struct LineCounts {
  std::size_t joints = 0;  // ROOT, JOINT and End Site
  std::size_t end_sites = 0;
  std::size_t channels = 0;
  std::size_t claimed_frames = 0;
  std::size_t rows = 0;
};

LineCounts count_lines(const fs::path& path) {
  std::ifstream in(path);
  LineCounts c;
  std::string line;
  bool motion = false, rows = false;
  while (std::getline(in, line)) {
    std::istringstream words(line);
    std::string first;
    words >> first;
    if (rows && !first.empty()) ++c.rows;
    if (first == "ROOT" || first == "JOINT") ++c.joints;
    if (first == "End") ++c.joints, ++c.end_sites;
    if (first == "CHANNELS") {
      std::size_t n = 0;
      words >> n;
      c.channels += n;
    }
    if (first == "MOTION") motion = true;
    if (motion && first == "Frames:") words >> c.claimed_frames;
    if (motion && first == "Frame") rows = true;
  }
  return c;
}

std::size_t channel_joints(const Skeleton& s) {
  std::size_t n = 0;
  for (const Joint& j : s.joints) n += j.channels.empty() ? 0 : 1;
  return n;
}

// A small valid BVH; tests break one thing in it at a time. Line 6 is "JOINT Arm", 8 its OFFSET,
// 9 its CHANNELS, 12 the end site's OFFSET, 15 the root's "}", 17 "Frames:", 18 "Frame Time:",
// 19 and 20 the rows.
std::string small_bvh(const std::string& frames = "2", const std::string& frame_time = "0.04",
                      const std::string& rows = "0 1 2 10 20 30 5\n1 2 3 11 21 31 6\n") {
  return "HIERARCHY\n"
         "ROOT Hips\n"
         "{\n"
         "\tOFFSET 0 0 0\n"
         "\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
         "\tJOINT Arm\n"
         "\t{\n"
         "\t\tOFFSET 1 0 0\n"
         "\t\tCHANNELS 1 Zrotation\n"
         "\t\tEnd Site\n"
         "\t\t{\n"
         "\t\t\tOFFSET 0.5 0 0\n"
         "\t\t}\n"
         "\t}\n"
         "}\n"
         "MOTION\n"
         "Frames: " +
         frames + "\nFrame Time: " + frame_time + "\n" + rows;
}

// Reading `text` fails at `line` with a message holding `what`, naming the file.
void require_error(const std::string& text, int line, const std::string& what) {
  TempDir dir;
  const fs::path path = dir / "bad.bvh";
  write_text(path, text);
  try {
    read_bvh(path);
    FAIL("read_bvh accepted the file");
  } catch (const InputError& e) {
    INFO(e.what());
    CHECK(e.file() == path.string());
    CHECK(e.place() == "line " + std::to_string(line));
    CHECK(std::string(e.what()).find(path.string() + ": line " + std::to_string(line)) == 0);
    CHECK(std::string(e.what()).find(what) != std::string::npos);
  }
}

std::string replace(std::string text, const std::string& from, const std::string& to) {
  const auto at = text.find(from);
  REQUIRE(at != std::string::npos);
  return text.replace(at, from.size(), to);
}

glm::dvec3 origin(const glm::dmat4& m) {
  return glm::dvec3(m[3]);
}

}  // namespace

TEST_CASE("read_bvh reads the CMU and Boxing takes as their lines and assimp say", "[cpu][bvh]") {
  for (const char* name : {"01_01.bvh", "Boxing_Toes.bvh"}) {
    const fs::path path = kBvhDir / name;
    INFO(path);
    const LineCounts lines = count_lines(path);
    const BvhFile bvh = read_bvh(path);
    CHECK(bvh.skeleton.joints.size() == lines.joints);
    CHECK(bvh.skeleton.channel_count == lines.channels);
    std::size_t end_sites = 0, channels = 0;
    for (const Joint& j : bvh.skeleton.joints) {
      end_sites += j.end_site ? 1 : 0;
      CHECK(j.first_channel == channels);
      channels += j.channels.size();
      if (j.end_site) CHECK(j.name == bvh.skeleton.joints[j.parent].name + "_end");
    }
    CHECK(end_sites == lines.end_sites);
    // The header's count wins: Boxing_Toes.bvh holds one row more than it claims, and assimp too
    // reads the claimed number.
    CHECK(bvh.motion.frame_count == lines.claimed_frames);
    CHECK(lines.rows >= lines.claimed_frames);
    CHECK(bvh.motion.values.size() == bvh.motion.frame_count * bvh.skeleton.channel_count);
    if (have_command("assimp")) {
      const AssimpView a = assimp_view(path);
      CHECK(a.nodes == static_cast<long>(bvh.skeleton.joints.size()));
      CHECK(a.animation_channels == static_cast<long>(channel_joints(bvh.skeleton)));
      CHECK(a.keys == static_cast<long>(bvh.motion.frame_count));
      CHECK(a.ticks_per_second == Approx(1.0 / bvh.motion.frame_time).epsilon(1e-5));
    }
  }
  const BvhFile cmu = read_bvh(kBvhDir / "01_01.bvh");
  CHECK(cmu.skeleton.joints.size() == 38);  // 31 joints and 7 end sites
  CHECK(cmu.skeleton.channel_count == 96);
  CHECK(cmu.motion.frame_count == 2752);
  CHECK(cmu.motion.frame_time == Approx(0.0083333));
  const int forearm = cmu.skeleton.find("RightForeArm");
  REQUIRE(forearm >= 0);
  CHECK(cmu.skeleton.joints[cmu.skeleton.joints[forearm].parent].name == "RightArm");
  CHECK(cmu.skeleton.joints[forearm].offset == glm::dvec3(-5.24190, 0, 0));
  CHECK(cmu.skeleton.find("NoSuchJoint") == -1);
  const BvhFile boxing = read_bvh(kBvhDir / "Boxing_Toes.bvh");
  CHECK(boxing.skeleton.joints.size() == 26);
  CHECK(boxing.skeleton.channel_count == 66);
  CHECK(boxing.motion.frame_count == 3069);
  CHECK(boxing.motion.frame_time == 0.01);
}

TEST_CASE("read_bvh reads a take from a pipe as from its file", "[cpu][bvh]") {
  // A stream that cannot tell its size is read to its end.
  const TempDir dir;
  const fs::path take = kBvhDir / "Boxing_Toes.bvh";
  const fs::path pipe = dir / "take.bvh";
  REQUIRE(mkfifo(pipe.c_str(), 0600) == 0);
  std::thread writer([&] {
    std::ofstream out(pipe, std::ios::binary);
    out << std::ifstream(take, std::ios::binary).rdbuf();
  });
  const BvhFile piped = read_bvh(pipe);
  writer.join();
  const BvhFile file = read_bvh(take);
  CHECK(piped.skeleton.joints.size() == file.skeleton.joints.size());
  CHECK(piped.motion.frame_count == file.motion.frame_count);
  CHECK(piped.motion.values == file.motion.values);
}

TEST_CASE("read_bvh takes CRLF, tabs, runs of spaces and any channel count and order",
          "[cpu][bvh]") {
  TempDir dir;
  const fs::path path = dir / "odd.bvh";
  write_text(
      path,
      "HIERARCHY\r\nROOT   Root\r\n{ \r\n  OFFSET\t1  2\t 3\r\n  CHANNELS 3 Yrotation Xposition "
      "Zrotation\r\n  JOINT Still\r\n  {\r\n\tOFFSET 0 1 0\r\n\tCHANNELS 0\r\n\tEnd Site\r\n"
      "\t{\r\n\t\tOFFSET 0 +1e0 .5\r\n\t}\r\n  }\r\n}\r\nMOTION\r\nFrames:\t2\r\n"
      "Frame   Time:  0.5\r\n10  -1\t20\r\n 11 -2 21 \r\n\r\n");
  const BvhFile bvh = read_bvh(path);
  REQUIRE(bvh.skeleton.joints.size() == 3);
  const Joint& root = bvh.skeleton.joints[0];
  CHECK(root.offset == glm::dvec3(1, 2, 3));
  CHECK(root.channels ==
        std::vector<Channel>{Channel::Yrotation, Channel::Xposition, Channel::Zrotation});
  CHECK(bvh.skeleton.joints[1].channels.empty());
  CHECK(bvh.skeleton.joints[2].name == "Still_end");
  CHECK(bvh.skeleton.joints[2].end_site);
  CHECK(bvh.skeleton.joints[2].offset == glm::dvec3(0, 1, 0.5));
  CHECK(bvh.motion.frame_count == 2);
  CHECK(bvh.motion.frame_time == 0.5);
  CHECK(bvh.motion.values == std::vector<double>{10, -1, 20, 11, -2, 21});
}

TEST_CASE("read_bvh names the file and the line of each malformed input", "[cpu][bvh]") {
  const std::string good = small_bvh();
  SECTION("truncated inside a joint") {
    require_error(good.substr(0, good.find("\t\tEnd Site")), 9, "truncated");
  }
  SECTION("truncated before the frame time") {
    require_error(good.substr(0, good.find("Frame Time")), 17, "truncated");
  }
  SECTION("a brace too many") {
    require_error(replace(good, "}\nMOTION", "}\n}\nMOTION"), 16, "unbalanced braces");
  }
  SECTION("a brace too few") {
    require_error(replace(good, "\t}\n}\nMOTION", "\t}\nMOTION"), 15, "unbalanced braces");
  }
  SECTION("unknown keyword") {
    require_error(replace(good, "\tOFFSET 1 0 0", "\tOFSET 1 0 0"), 8, "unknown keyword \"OFSET\"");
  }
  SECTION("bad number") {
    require_error(replace(good, "OFFSET 1 0 0", "OFFSET 1 0x 0"), 8, "bad number \"0x\"");
  }
  SECTION("NaN and inf") {
    require_error(small_bvh("2", "0.04", "0 1 2 10 20 30 5\n1 2 nan 11 21 31 6\n"), 20,
                  "not finite");
    require_error(replace(good, "OFFSET 0.5 0 0", "OFFSET inf 0 0"), 12, "not finite");
  }
  SECTION("channel count not matching the names") {
    require_error(replace(good, "CHANNELS 1 Zrotation", "CHANNELS 2 Zrotation"), 9,
                  "CHANNELS says 2 but names 1");
    require_error(replace(good, "CHANNELS 1 Zrotation", "CHANNELS 1 Zrotation Wrotation"), 9,
                  "unknown channel");
    require_error(replace(good, "CHANNELS 1 Zrotation", "CHANNELS 7 Zrotation"), 9, "not 0 to 6");
  }
  SECTION("a row with the wrong value count") {
    require_error(small_bvh("2", "0.04", "0 1 2 10 20 30 5\n1 2 3 11 21 31\n"), 20,
                  "frame 1 has 6 values, expected 7");
  }
  SECTION("Frames: claims more than the file holds") {
    require_error(small_bvh("3"), 17, "Frames: claims 3 frames but the file holds 2");
  }
  SECTION("non-positive frame time") {
    require_error(small_bvh("2", "0"), 18, "frame time must be positive");
    require_error(small_bvh("2", "-0.01"), 18, "frame time must be positive");
  }
  SECTION("duplicate joint names") {
    require_error(replace(good, "JOINT Arm", "JOINT Hips"), 6, "duplicate joint name \"Hips\"");
  }
}

TEST_CASE("write_bvh round-trips through read_bvh", "[cpu][bvh]") {
  TempDir dir;
  for (const char* name : {"01_01.bvh", "Boxing_Toes.bvh"}) {
    const BvhFile original = read_bvh(kBvhDir / name);
    const fs::path copy = dir / name;
    write_bvh(copy, original.skeleton, original.motion);
    const BvhFile back = read_bvh(copy);
    REQUIRE(back.skeleton.joints.size() == original.skeleton.joints.size());
    for (std::size_t j = 0; j < back.skeleton.joints.size(); ++j) {
      const Joint& a = original.skeleton.joints[j];
      const Joint& b = back.skeleton.joints[j];
      CHECK(a.name == b.name);
      CHECK(a.parent == b.parent);
      CHECK(a.offset == b.offset);  // the source prints fewer than nine digits: exact
      CHECK(a.channels == b.channels);
      CHECK(a.end_site == b.end_site);
      CHECK(a.first_channel == b.first_channel);
    }
    CHECK(back.motion.frame_count == original.motion.frame_count);
    CHECK(back.motion.frame_time == original.motion.frame_time);
    CHECK(back.motion.values == original.motion.values);
    // Writing what was read back gives the same bytes.
    const fs::path again = dir / (std::string("again-") + name);
    write_bvh(again, back.skeleton, back.motion);
    CHECK(read_text(again) == read_text(copy));
  }
  // Values with more digits than BVH holds come back to nine significant digits.
  Skeleton s = default_human();
  Motion m;
  m.frame_count = 1;
  m.frame_time = 1.0 / 120.0;
  m.values.assign(s.channel_count, 1.0 / 3.0);
  write_bvh(dir / "third.bvh", s, m);
  const BvhFile third = read_bvh(dir / "third.bvh");
  for (double v : third.motion.values) CHECK(v == Approx(1.0 / 3.0).epsilon(1e-9));
  CHECK(third.motion.frame_time == Approx(1.0 / 120.0).epsilon(1e-9));
}

TEST_CASE("write_bvh output opens in assimp as the same skeleton and animation", "[cpu][bvh]") {
  if (!have_command("assimp")) {
    WARN("assimp (Debian assimp-utils) is not installed: not checked");
    return;
  }
  TempDir dir;
  for (const char* name : {"01_01.bvh", "Boxing_Toes.bvh"}) {
    INFO(name);
    const BvhFile original = read_bvh(kBvhDir / name);
    const fs::path copy = dir / name;
    write_bvh(copy, original.skeleton, original.motion);
    const AssimpView theirs = assimp_view(kBvhDir / name);
    const AssimpView ours = assimp_view(copy);
    CHECK(ours.nodes == static_cast<long>(original.skeleton.joints.size()));
    CHECK(ours.nodes == theirs.nodes);
    CHECK(ours.bones == theirs.bones);
    CHECK(ours.animations == 1);
    CHECK(ours.animation_channels == theirs.animation_channels);
    CHECK(ours.keys == static_cast<long>(original.motion.frame_count));
    CHECK(ours.duration == Approx(static_cast<double>(original.motion.frame_count - 1)));
    CHECK(ours.ticks_per_second == Approx(1.0 / original.motion.frame_time).epsilon(1e-6));
  }
  // The built-in human, with joints of 1, 2, 3 and 6 channels.
  const Skeleton human = default_human();
  Motion m;
  m.frame_count = 5;
  m.frame_time = 0.02;
  m.values.assign(m.frame_count * human.channel_count, 0.0);
  const fs::path path = dir / "human.bvh";
  write_bvh(path, human, m);
  const AssimpView v = assimp_view(path);
  CHECK(v.nodes == static_cast<long>(human.joints.size()));
  CHECK(v.animations == 1);
  CHECK(v.animation_channels == static_cast<long>(channel_joints(human)));
  CHECK(v.keys == 5);
  CHECK(v.duration == Approx(4.0));
  CHECK(v.ticks_per_second == Approx(50.0));
}

TEST_CASE("write_bvh reports what it cannot write", "[cpu][bvh]") {
  TempDir dir;
  const Skeleton s = default_human();
  Motion m;
  m.frame_count = 1;
  m.values.assign(s.channel_count, 0.0);
  CHECK_THROWS_AS(write_bvh(dir / "missing" / "x.bvh", s, m), Error);
  m.values.pop_back();
  CHECK_THROWS_WITH(write_bvh(dir / "short.bvh", s, m), Catch::Contains("expected"));
  m.values.push_back(std::nan(""));
  CHECK_THROWS_WITH(write_bvh(dir / "nan.bvh", s, m), Catch::Contains("non-finite"));
}

TEST_CASE("forward_kinematics follows the BVH convention", "[cpu][bvh]") {
  // World = parent * T(offset + positions) * R(first listed) * R(second) ...; degrees.
  Skeleton s;
  s.joints.push_back(
      {"Root",
       -1,
       {1, 2, 3},
       {Channel::Zrotation, Channel::Xposition, Channel::Xrotation, Channel::Yposition},
       false,
       0});
  s.joints.push_back({"Child", 0, {0, 0, 2}, {Channel::Yrotation}, false, 4});
  s.channel_count = 5;
  const std::vector<double> values{30, 0.5, 40, -1, 50};
  const auto world = forward_kinematics(s, values);
  const glm::dmat4 I(1.0);
  const glm::dmat4 root = glm::translate(I, glm::dvec3(1.5, 1, 3)) *
                          glm::rotate(I, glm::radians(30.0), glm::dvec3(0, 0, 1)) *
                          glm::rotate(I, glm::radians(40.0), glm::dvec3(1, 0, 0));
  const glm::dmat4 child = root * glm::translate(I, glm::dvec3(0, 0, 2)) *
                           glm::rotate(I, glm::radians(50.0), glm::dvec3(0, 1, 0));
  for (int c = 0; c < 4; ++c) {
    for (int r = 0; r < 4; ++r) {
      CHECK(world[0][c][r] == Approx(root[c][r]).margin(1e-12));
      CHECK(world[1][c][r] == Approx(child[c][r]).margin(1e-12));
    }
  }
  CHECK_THROWS_AS(forward_kinematics(s, {1, 2}), Error);
}

TEST_CASE("default_human has adult proportions and a T-pose at zero", "[cpu][bvh]") {
  const Skeleton s = default_human();
  const auto at = [&](const std::vector<double>& values, const char* name) {
    const int j = s.find(name);
    REQUIRE(j >= 0);
    return origin(forward_kinematics(s, values)[j]) + glm::dvec3(0, kDefaultHumanPelvisHeight, 0);
  };
  std::vector<double> zero(s.channel_count, 0.0);
  // Standing on the floor: toes at it, head top at 1.75 m, shoulders at 1.41 m, 0.40 m apart.
  CHECK(at(zero, "RightFoot_end").y == Approx(0.0).margin(1e-12));
  CHECK(at(zero, "Head_end").y == Approx(1.75));
  const glm::dvec3 right = at(zero, "RightArm"), left = at(zero, "LeftArm");
  CHECK(right.y == Approx(1.41));
  CHECK(glm::distance(right, left) == Approx(0.40));
  CHECK(right.x < 0);  // facing +Z with +Y up, the right side is -X
  // T-pose: the right arm runs out along -X at shoulder height.
  const glm::dvec3 elbow = at(zero, "RightForeArm"), wrist = at(zero, "RightHand"),
                   palm = at(zero, "RightHand_end");
  CHECK(glm::distance(right, elbow) == Approx(0.30));
  CHECK(glm::distance(elbow, wrist) == Approx(0.26));
  CHECK(palm.y == Approx(1.41));
  CHECK(palm.x == Approx(right.x - 0.30 - 0.26 - 0.09));
  // Arm dropped to the side (shoulder Zrotation +90): the wrist hangs at about hip level.
  std::vector<double> hanging = zero;
  hanging[s.joints[s.find("RightArm")].first_channel] = 90.0;
  CHECK(at(hanging, "RightHand").y == Approx(1.41 - 0.56));
  CHECK(at(hanging, "RightHand").x == Approx(right.x));
  CHECK(at(hanging, "RightHand_end").y < at(zero, "RightUpLeg").y);
  // Root position channels move the whole body.
  std::vector<double> moved = zero;
  moved[0] = 2.0;
  CHECK(at(moved, "Head_end").x == Approx(2.0));
}
