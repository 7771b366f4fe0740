#include "massreach/experiment.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <string>

#include <glm/geometric.hpp>
#include <nlohmann/json.hpp>

#include "io/json_output.hpp"
#include "io/result_dir.hpp"
#include "massreach/body_pose.hpp"
#include "massreach/defaults.hpp"
#include "massreach/error.hpp"
#include "massreach/io.hpp"
#include "massreach/plan.hpp"
#include "massreach/skeleton.hpp"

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

std::vector<glm::dvec3> figure2_objects() {
  return {{-0.42, 1.02, 0.36}, {-0.30, 1.38, 0.42}, {0.06, 1.22, 0.42}, {-0.10, 0.94, 0.40}};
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
          {"points", v.points},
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

Figure2Result run_figure2(Backend& backend, const std::filesystem::path& out_dir,
                          const std::function<void(const std::filesystem::path&)>& before_commit) {
  ResultDirectory dir(out_dir);
  const Skeleton human = default_human();
  ChainModel chain = make_chain(human, "(built-in human)", "RightArm", "RightHand_end");
  apply_default_limits(chain, human);
  const std::vector<double> body_pose = natural_body_pose(human);
  follow_body_pose(chain, human, body_pose);
  const Actor actor{{0.0, kDefaultHumanPelvisHeight, 0.0}, {1.0, 0.0, 0.0, 0.0}};
  const glm::dmat4 base = chain_base(chain, actor);
  const glm::dvec3 rest_hand = effector_position(chain, base, rest_posture(chain));
  const glm::dvec3 shoulder(base * glm::dvec4(chain.dofs[0].offset, 1.0));

  DemoSet demos = default_demos();
  demos.demos.resize(1);  // the forward reach
  const Demo& demo = demos.demos[0];
  TargetSet targets;
  for (const glm::dvec3& object : figure2_objects()) {
    targets.targets.push_back(Target{{object, demo.object.orientation}, {}, {}, actor});
  }

  std::vector<float> demo_xyz;
  for (const glm::dvec3& p : demo.hand) {
    for (int k = 0; k < 3; ++k) demo_xyz.push_back(static_cast<float>(p[k]));
  }
  NpyWriter demo_npy(dir.path("demo.npy"), NpyType::Float32, {demo.hand.size(), 3});
  demo_npy.write(std::span<const float>(demo_xyz));
  demo_npy.finish();

  Figure2Result result;
  result.backend = backend.name();
  result.device = backend.device_name();
  nlohmann::json frames_json = nlohmann::json::object();
  for (std::size_t k = 0; k < kFrames.size(); ++k) {
    const RetargetOptions options{kFrames[k], AxisMode::Up, true};
    JobPlan plan;
    plan.retarget = make_retarget_plan(
        demos, resolve_situations(targets, "(figure 2)", options.frame, &chain), options);
    plan.ik = IkPlan{chain, IkSettings{}, std::vector<glm::dmat4>(targets.targets.size(), base)};
    RunOptions run;
    const std::string name = to_string(options.frame);
    run.out_dir = dir.path(name);
    run.demos_file = "(built-in: " + demo.name + ")";
    run.targets_file = "(figure 2 objects)";
    run.verify_clips = kAllClips;
    run.bvh_clips = kAllClips;
    run.skeleton = &human;
    run.body_pose = body_pose;
    run.target_actors.assign(targets.targets.size(), actor);
    result.verify[k] = run_job(plan, backend, run).verify;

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
      m.start_gap = glm::length(path.front() - rest_hand);
      m.end_error = glm::length(path.back() - m.object);
      m.ik_end_error = glm::length(effector.back() - m.object);
      m.shape = compare_path_shape(path, demo.hand);
      m.ik_shape = compare_path_shape(effector, demo.hand);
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
  for (const glm::dvec3& object : figure2_objects()) objects.push_back(json_vec(object));
  const nlohmann::json metrics = {
      {"format", "massreach.figure2/1"},
      {"backend", result.backend},
      {"device", result.device},
      {"demo",
       {{"name", demo.name},
        {"file", "demo.npy"},
        {"object", json_vec(demo.object.position)},
        {"shoulder", json_vec(demo.shoulder)},
        {"start", json_vec(demo.hand.front())}}},
      {"virtual_human",
       {{"skeleton", "(built-in human)"},
        {"actor", json_vec(actor.root_position)},
        {"shoulder", json_vec(shoulder)},
        {"hand", json_vec(rest_hand)}}},
      {"objects", objects},
      {"shape_measure",
       "each path and the demonstration are centred on their mean point and scaled to unit RMS "
       "radius; normalised_rms is the RMS distance between corresponding samples (position and "
       "scale removed), procrustes_rms the same after the best rotation (Horn), rotation_deg that "
       "rotation's angle; ik_shape measures the effector's path instead of the replayed one"},
      {"frames", frames_json}};
  write_json(dir.path("metrics.json"), metrics);
  before_commit(dir.staging());
  dir.commit();
  return result;
}

}  // namespace massreach
