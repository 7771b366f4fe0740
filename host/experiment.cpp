#include "massreach/experiment.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <optional>
#include <string>

#include <glm/geometric.hpp>
#include <glm/gtc/quaternion.hpp>
#include <glm/trigonometric.hpp>
#include <nlohmann/json.hpp>

#include "io/json_output.hpp"
#include "io/result_dir.hpp"
#include "massreach/body_pose.hpp"
#include "massreach/defaults.hpp"
#include "massreach/error.hpp"
#include "massreach/io.hpp"
#include "massreach/plan.hpp"
#include "massreach/skeleton.hpp"
#include "massreach/take.hpp"
#include "massreach/verify.hpp"

namespace massreach {

namespace {

constexpr double kDegrees = 180.0 / 3.14159265358979323846;

using Matrix4 = std::array<std::array<double, 4>, 4>;

// Largest eigenvalue of a symmetric 4x4 matrix and its unit eigenvector, by cyclic Jacobi
// rotations (exact to rounding for any spectrum, unlike power iteration on close eigenvalues).
std::pair<double, std::array<double, 4>> largest_eigenpair(Matrix4 a) {
  Matrix4 v{};
  for (int i = 0; i < 4; ++i) v[i][i] = 1.0;
  for (int sweep = 0; sweep < 50; ++sweep) {
    double off = 0.0;
    for (int p = 0; p < 4; ++p) {
      for (int q = p + 1; q < 4; ++q) off += a[p][q] * a[p][q];
    }
    if (off < 1e-30) break;
    for (int p = 0; p < 4; ++p) {
      for (int q = p + 1; q < 4; ++q) {
        if (a[p][q] == 0.0) continue;
        const double theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
        const double t =
            (theta >= 0 ? 1.0 : -1.0) / (std::abs(theta) + std::sqrt(theta * theta + 1));
        const double c = 1.0 / std::sqrt(t * t + 1.0);
        const double s = t * c;
        for (int k = 0; k < 4; ++k) {  // a <- a J
          const double akp = a[k][p], akq = a[k][q];
          a[k][p] = c * akp - s * akq;
          a[k][q] = s * akp + c * akq;
        }
        for (int k = 0; k < 4; ++k) {  // a <- J^T a
          const double apk = a[p][k], aqk = a[q][k];
          a[p][k] = c * apk - s * aqk;
          a[q][k] = s * apk + c * aqk;
        }
        for (int k = 0; k < 4; ++k) {  // v <- v J
          const double vkp = v[k][p], vkq = v[k][q];
          v[k][p] = c * vkp - s * vkq;
          v[k][q] = s * vkp + c * vkq;
        }
      }
    }
  }
  int best = 0;
  for (int i = 1; i < 4; ++i) {
    if (a[i][i] > a[best][best]) best = i;
  }
  return {a[best][best], {v[0][best], v[1][best], v[2][best], v[3][best]}};
}

// The path centred on its mean point and scaled to unit RMS radius (a point stays a point).
std::vector<glm::dvec3> normalised(std::span<const glm::dvec3> path) {
  glm::dvec3 centre(0.0);
  for (const glm::dvec3& p : path) centre += p;
  centre /= static_cast<double>(path.size());
  double squares = 0.0;
  for (const glm::dvec3& p : path) squares += glm::dot(p - centre, p - centre);
  const double radius = std::sqrt(squares / static_cast<double>(path.size()));
  const double scale = radius > 1e-12 ? 1.0 / radius : 1.0;
  std::vector<glm::dvec3> out;
  out.reserve(path.size());
  for (const glm::dvec3& p : path) out.push_back((p - centre) * scale);
  return out;
}

}  // namespace

PathShape compare_path_shape(std::span<const glm::dvec3> path,
                             std::span<const glm::dvec3> reference) {
  if (path.size() != reference.size() || path.size() < 2) {
    throw Error("compare_path_shape: the paths need the same length, at least 2 (found " +
                std::to_string(path.size()) + " and " + std::to_string(reference.size()) + ")");
  }
  const std::vector<glm::dvec3> a = normalised(path);
  const std::vector<glm::dvec3> b = normalised(reference);
  const double n = static_cast<double>(a.size());
  double squares = 0.0, norms = 0.0;
  glm::dmat3 s(0.0);  // s[col][row]: S_xy = sum a_x b_y at s[y][x]
  for (std::size_t i = 0; i < a.size(); ++i) {
    squares += glm::dot(a[i] - b[i], a[i] - b[i]);
    norms += glm::dot(a[i], a[i]) + glm::dot(b[i], b[i]);
    for (int x = 0; x < 3; ++x) {
      for (int y = 0; y < 3; ++y) s[y][x] += a[i][x] * b[i][y];
    }
  }
  const auto S = [&](int x, int y) { return s[y][x]; };
  // Horn (1987): max over rotations of sum b . R a is the largest eigenvalue of N, the rotation's
  // quaternion its eigenvector.
  const Matrix4 horn = {{
      {S(0, 0) + S(1, 1) + S(2, 2), S(1, 2) - S(2, 1), S(2, 0) - S(0, 2), S(0, 1) - S(1, 0)},
      {S(1, 2) - S(2, 1), S(0, 0) - S(1, 1) - S(2, 2), S(0, 1) + S(1, 0), S(2, 0) + S(0, 2)},
      {S(2, 0) - S(0, 2), S(0, 1) + S(1, 0), -S(0, 0) + S(1, 1) - S(2, 2), S(1, 2) + S(2, 1)},
      {S(0, 1) - S(1, 0), S(2, 0) + S(0, 2), S(1, 2) + S(2, 1), -S(0, 0) - S(1, 1) + S(2, 2)},
  }};
  const auto [lambda, q] = largest_eigenpair(horn);
  PathShape shape;
  shape.normalised_rms = std::sqrt(squares / n);
  shape.procrustes_rms = std::sqrt(std::max(0.0, norms - 2.0 * lambda) / n);
  shape.rotation_deg = 2.0 * std::acos(std::min(1.0, std::abs(q[0]))) * kDegrees;
  return shape;
}

namespace {

// The body's horizontal right: from the left shoulder to the right one in `pose` (skeleton units
// do not matter for a direction), nullopt for a skeleton of no known arm naming.
std::optional<glm::dvec3> body_right(const Skeleton& skeleton, const std::vector<double>& pose,
                                     const glm::dvec3& up) {
  const auto right = known_arm_chain(skeleton, false);
  const auto left = known_arm_chain(skeleton, true);
  if (!right || !left) return std::nullopt;
  const std::vector<glm::dmat4> world = forward_kinematics(skeleton, pose);
  glm::dvec3 across = glm::dvec3(world[skeleton.find(right->first)][3]) -
                      glm::dvec3(world[skeleton.find(left->first)][3]);
  across -= glm::dot(across, up) * up;
  if (glm::length(across) < 1e-9) return std::nullopt;
  return glm::normalize(across);
}

// The segments from `base` down to `effector`, end to end, in skeleton units.
double segment_length(const Skeleton& skeleton, const std::string& base,
                      const std::string& effector) {
  const int top = skeleton.find(base);
  double length = 0.0;
  for (int j = skeleton.find(effector); j >= 0 && j != top; j = skeleton.joints[j].parent) {
    length += glm::length(skeleton.joints[j].offset);
  }
  return length;
}

double extension_gain(const Demo& demo) {
  return glm::length(demo.hand.back() - demo.shoulder) -
         glm::length(demo.hand.front() - demo.shoulder);
}

glm::dvec3 turned(const glm::dvec3& v, double degrees, const glm::dvec3& axis) {
  return glm::angleAxis(glm::radians(degrees), axis) * v;
}

}  // namespace

Figure2Setup figure2_setup(const Figure2Options& options) {
  Figure2Setup s;
  s.human = default_human();
  s.chain = make_chain(s.human, "(built-in human)", "RightArm", "RightHand_end");
  apply_default_limits(s.chain, s.human);
  s.body_pose = natural_body_pose(s.human);
  follow_body_pose(s.chain, s.human, s.body_pose);
  s.actor = Actor{{0.0, kDefaultHumanPelvisHeight, 0.0}, {1.0, 0.0, 0.0, 0.0}};
  s.base = chain_base(s.chain, s.actor);
  s.rest_hand = effector_position(s.chain, s.base, rest_posture(s.chain));
  s.shoulder = glm::dvec3(s.base * glm::dvec4(s.chain.dofs[0].offset, 1.0));
  s.arm_length = segment_length(s.human, "RightArm", "RightHand_end");
  const glm::dvec3 up(0.0, 1.0, 0.0);
  const glm::dvec3 human_right = *body_right(s.human, s.body_pose, up);  // the root is not turned

  glm::dvec3 demo_right = human_right;
  double demo_arm = s.arm_length;  // the built-in reach is the built-in human's
  const std::string take_file = options.take.string();
  if (std::filesystem::exists(options.take)) {
    TakeOptions take;
    take.joints.metres_per_unit = options.take_units;
    DemoSet reaches = read_take_demos(options.take, take);
    for (std::size_t r = 1; r < reaches.demos.size(); ++r) {
      if (extension_gain(reaches.demos[r]) > extension_gain(reaches.demos[s.reach_index])) {
        s.reach_index = r;
      }
    }
    s.from_take = true;
    s.take_file = take_file;
    s.reaches_found = reaches.demos.size();
    s.demos.up = reaches.up;
    s.demos.demos = {reaches.demos[s.reach_index]};
    const BvhFile bvh = read_bvh(options.take);
    const std::vector<double> first =
        motion_frame(bvh.skeleton, bvh.motion, take_file, s.demos.demos[0].source->first_frame);
    if (const auto right = body_right(bvh.skeleton, first, up)) demo_right = *right;
    const auto arm = *known_arm_chain(bvh.skeleton, false);  // read_take_demos needed it
    demo_arm = segment_length(bvh.skeleton, arm.first, arm.second) * options.take_units;
  } else if (options.take_required) {
    throw InputError(take_file, "file", "no such take");
  } else {
    s.fallback = "no take at " + take_file;
    if (take_file == kFigure2Take) s.fallback += " (Debian's assimp-testmodels installs it)";
    s.demos = default_demos();
    s.demos.demos.resize(1);  // the forward reach
  }
  const Demo& demo = s.demos.demos[0];
  s.extension = extension_gain(demo);

  // Place the demonstration on the virtual human: the turn about up that takes the
  // demonstrator's right to the virtual human's, and the arm-length ratio.
  const double turn = std::atan2(glm::dot(glm::cross(demo_right, human_right), up),
                                 glm::dot(demo_right, human_right));
  s.placement_turn_deg = turn * kDegrees;
  // The arm-length ratio, less where the recorded object would land beyond kFigure2MaxReach of the
  // virtual human's arm (a demonstrator who steps into the reach; the virtual human stands).
  const double recorded_distance = glm::length(demo.object.position - demo.shoulder);
  if (!(recorded_distance > 1e-6)) {
    throw InputError(s.from_take ? take_file : "(built-in)", demo.name,
                     "the reach ends at its shoulder: no direction to place the objects in");
  }
  s.placement_scale =
      std::min(s.arm_length / demo_arm, kFigure2MaxReach * s.arm_length / recorded_distance);
  const glm::dquat rotation = glm::angleAxis(turn, up);
  const auto place = [&](const glm::dvec3& p) {
    return s.shoulder + s.placement_scale * (rotation * (p - demo.shoulder));
  };
  for (const glm::dvec3& p : demo.hand) s.placed_hand.push_back(place(p));
  s.placed_object = place(demo.object.position);

  const glm::dvec3 reach = s.placed_object - s.shoulder;
  const double distance = glm::length(reach);
  const glm::dvec3 direction = glm::normalize(reach);
  glm::dvec3 across = glm::cross(direction, up);
  across = glm::length(across) > 1e-6 ? glm::normalize(across) : -human_right;
  for (const auto& [degrees, axis] : {std::pair{kFigure2SideTurnDeg, up},
                                      {kFigure2LiftDeg, across},
                                      {-kFigure2SideTurnDeg, up},
                                      {-kFigure2LiftDeg, across}}) {
    s.objects.push_back(s.shoulder + distance * turned(direction, degrees, axis));
  }
  return s;
}

namespace {

constexpr std::array<FrameKind, 2> kFrames = {FrameKind::ObjectShoulder, FrameKind::ObjectHand};

nlohmann::json json_vec(const glm::dvec3& v) {
  return {v.x, v.y, v.z};
}

nlohmann::json json_shape(const PathShape& s) {
  return {{"normalised_rms", s.normalised_rms},
          {"procrustes_rms", s.procrustes_rms},
          {"rotation_deg", s.rotation_deg}};
}

nlohmann::json json_verify(const VerifyReport& v) {
  return {{"clips", v.clips},
          {"points", v.frames},
          {"passed", v.passed()},
          {"hand_max", v.hand.max},
          {"hand_mean", v.hand.mean},
          {"effector_max", v.effector.max},
          {"effector_mean", v.effector.mean},
          {"joints_max", v.joints.max},
          {"status_matches", v.status_matches}};
}

std::vector<glm::dvec3> points(std::span<const float> xyz) {
  std::vector<glm::dvec3> out(xyz.size() / 3);
  for (std::size_t i = 0; i < out.size(); ++i) {
    out[i] = {xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]};
  }
  return out;
}

}  // namespace

Figure2Result run_figure2(const Figure2Setup& setup, Backend& backend,
                          const std::filesystem::path& out_dir,
                          const std::function<void(const std::filesystem::path&)>& before_commit) {
  ResultDirectory dir(out_dir);
  const ChainModel& chain = setup.chain;
  const Actor& actor = setup.actor;
  const glm::dmat4& base = setup.base;
  const DemoSet& demos = setup.demos;
  const Demo& demo = demos.demos[0];
  TargetSet targets;
  for (const glm::dvec3& object : setup.objects) {
    targets.targets.push_back(Target{{object, demo.object.orientation}, {}, {}, actor});
  }

  std::vector<float> demo_xyz;
  for (const glm::dvec3& p : setup.placed_hand) {
    for (int k = 0; k < 3; ++k) demo_xyz.push_back(static_cast<float>(p[k]));
  }
  NpyWriter demo_npy(dir.path("demo.npy"), NpyType::Float32, {setup.placed_hand.size(), 3});
  demo_npy.write(std::span<const float>(demo_xyz));
  demo_npy.finish();

  Figure2Result result;
  result.backend = backend.name();
  result.device = backend.device_name();
  nlohmann::json frames_json = nlohmann::json::object();
  for (std::size_t k = 0; k < kFrames.size(); ++k) {
    const RetargetOptions options{kFrames[k], AxisMode::Up, true};
    // The job as prepare_job would make it, so that the independent reference checks it.
    PreparedJob job;
    job.spec.options = options;
    job.spec.ik = true;
    job.demos = demos;
    job.targets = targets;
    job.situations = resolve_situations(targets, "(figure 2)", options.frame, &chain);
    job.plan.retarget = make_retarget_plan(demos, job.situations, options);
    job.plan.ik =
        IkPlan{chain, IkSettings{}, std::vector<glm::dmat4>(targets.targets.size(), base)};
    const JobPlan& plan = job.plan;
    ReferenceCheck check(job, kAllClips, VerifyRules{});
    RunOptions run;
    const std::string name = to_string(options.frame);
    run.out_dir = dir.path(name);
    run.verify = &check;
    run.bvh_clips = kAllClips;
    run.skeleton = &setup.human;
    run.body_pose = setup.body_pose;
    run.target_actors.assign(targets.targets.size(), actor);
    run_job(plan, backend, run);
    result.verify[k] = check.report();

    const std::vector<glm::dvec3> hand = points(read_npy(run.out_dir / "hand.npy").floats());
    const NpyArray joints = read_npy(run.out_dir / "joints.npy");
    const NpyArray status = read_npy(run.out_dir / "ik_status.npy");
    const std::size_t dofs = chain.dofs.size();
    nlohmann::json replays = nlohmann::json::array();
    for (std::size_t t = 0; t < targets.targets.size(); ++t) {
      const std::uint64_t first = plan.retarget.clip_first_point(t);
      const std::uint32_t count = plan.retarget.clip_frames(t);
      const std::span<const glm::dvec3> path(hand.data() + first, count);
      std::vector<glm::dvec3> effector(count);
      std::vector<double> q(dofs);
      ReplayMetrics m;
      for (std::uint32_t f = 0; f < count; ++f) {
        for (std::size_t d = 0; d < dofs; ++d) q[d] = joints.floats()[(first + f) * dofs + d];
        effector[f] = effector_position(chain, base, q);
        m.converged_frames += status.bytes()[first + f] == 0 ? 1 : 0;
      }
      m.frame = options.frame;
      m.object = targets.targets[t].object.position;
      m.frames = count;
      m.start_gap = glm::length(path.front() - setup.rest_hand);
      m.end_error = glm::length(path.back() - m.object);
      m.ik_end_error = glm::length(effector.back() - m.object);
      m.shape = compare_path_shape(path, setup.placed_hand);
      m.ik_shape = compare_path_shape(effector, setup.placed_hand);
      replays.push_back({{"object", json_vec(m.object)},
                         {"start", json_vec(path.front())},
                         {"start_gap", m.start_gap},
                         {"end_error", m.end_error},
                         {"ik_end_error", m.ik_end_error},
                         {"shape", json_shape(m.shape)},
                         {"ik_shape", json_shape(m.ik_shape)},
                         {"frames", m.frames},
                         {"converged_frames", m.converged_frames},
                         {"frame_offset", first}});
      result.replays.push_back(m);
    }
    frames_json[name] = {
        {"dir", name}, {"replays", replays}, {"verify", json_verify(result.verify[k])}};
  }

  nlohmann::json objects = nlohmann::json::array();
  for (const glm::dvec3& object : setup.objects) objects.push_back(json_vec(object));
  nlohmann::json source = {
      {"take", setup.from_take ? nlohmann::json(setup.take_file) : nlohmann::json(nullptr)},
      {"fallback", setup.from_take ? nlohmann::json(nullptr) : nlohmann::json(setup.fallback)},
      {"extension", setup.extension},
      {"recorded_object", json_vec(demo.object.position)},
      {"recorded_shoulder", json_vec(demo.shoulder)},
      {"placement_turn_deg", setup.placement_turn_deg},
      {"placement_scale", setup.placement_scale}};
  if (setup.from_take) {
    source["frames"] = {demo.source->first_frame, demo.source->last_frame};
    source["reach"] = setup.reach_index;
    source["reaches_found"] = setup.reaches_found;
  }
  const nlohmann::json metrics = {
      {"format", "massreach.figure2/1"},
      {"backend", result.backend},
      {"device", result.device},
      {"demo",
       {{"name", demo.name},
        {"kind", setup.from_take ? "take" : "built-in"},
        {"source", source},
        {"file", "demo.npy"},
        {"frames", demo.hand.size()},
        {"frame_time", demo.time.size() > 1 ? demo.time[1] - demo.time[0] : 0.0},
        {"object", json_vec(setup.placed_object)},
        {"shoulder", json_vec(setup.shoulder)},
        {"start", json_vec(setup.placed_hand.front())}}},
      {"virtual_human",
       {{"skeleton", "(built-in human)"},
        {"actor", json_vec(actor.root_position)},
        {"shoulder", json_vec(setup.shoulder)},
        {"hand", json_vec(setup.rest_hand)},
        {"arm_length", setup.arm_length}}},
      {"objects", objects},
      {"shape_measure",
       "each path and the demonstration are centred on their mean point and scaled to unit RMS "
       "radius; the demonstration is the one placed on the virtual human (demo.npy); "
       "normalised_rms is the RMS distance between corresponding samples (position and "
       "scale removed), procrustes_rms the same after the best rotation (Horn), rotation_deg that "
       "rotation's angle; ik_shape measures the effector's path instead of the replayed one"},
      {"frames", frames_json}};
  write_json(dir.path("metrics.json"), metrics);
  before_commit(dir.staging());
  dir.commit();
  return result;
}

}  // namespace massreach
