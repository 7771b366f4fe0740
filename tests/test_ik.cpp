// The damped-least-squares IK solver of the CPU reference (DESIGN.md s.2).
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <functional>
#include <numeric>
#include <optional>
#include <random>
#include <span>
#include <string>
#include <vector>

#include <catch2/catch.hpp>
#include <glm/geometric.hpp>
#include <glm/gtc/matrix_transform.hpp>
#include <glm/gtc/quaternion.hpp>

#include "cpu/ik_solver.hpp"
#include "cpu/repair.hpp"
#include "massreach/backend.hpp"
#include "massreach/defaults.hpp"
#include "massreach/ik.hpp"
#include "support.hpp"

using namespace massreach;

namespace {

constexpr double kPi = 3.14159265358979323846;

ChainDof dof(int axis, glm::dvec3 offset, double lower, double upper, double rest) {
  ChainDof d;
  d.axis = axis;
  d.offset = offset;
  d.lower = lower;
  d.upper = upper;
  d.rest = rest;
  return d;
}

// A 7-DOF human right arm hanging along -Y, facing +Z: shoulder Z (abduction), Y (twist), X
// (flexion); elbow X (flexion), Y (pronation); wrist X, Z. Reach 0.66 m.
ChainModel human_arm() {
  ChainModel chain;
  chain.dofs = {dof(2, {0.02, 0.05, 0.0}, -1.0, 2.6, 0.3), dof(1, {0, 0, 0}, -1.4, 1.4, 0.0),
                dof(0, {0, 0, 0}, -2.8, 0.8, -0.3),        dof(0, {0, -0.30, 0}, -2.6, 0.0, -0.6),
                dof(1, {0, 0, 0}, -1.4, 1.4, 0.0),         dof(0, {0, -0.27, 0}, -1.2, 1.2, 0.0),
                dof(2, {0, 0, 0}, -0.5, 0.4, 0.0)};
  chain.effector_offset = {0.0, -0.09, 0.0};
  return chain;
}

// The arm's parent frame in the world: rigid, turned and moved away from the origin.
glm::dmat4 arm_base() {
  return glm::rotate(glm::translate(glm::dmat4(1.0), {0.4, 1.4, -2.0}), 0.7, {0.0, 1.0, 0.0});
}

ChainModel random_chain(std::mt19937_64& rng, std::size_t n) {
  std::uniform_real_distribution<double> u(-0.3, 0.3);
  std::uniform_int_distribution<int> axis(0, 2);
  ChainModel chain;
  for (std::size_t k = 0; k < n; ++k) {
    chain.dofs.push_back(dof(axis(rng), {u(rng), u(rng), u(rng)}, -2.5, 2.5, 0.0));
  }
  chain.effector_offset = {u(rng), u(rng), u(rng)};
  return chain;
}

std::vector<double> random_pose(std::mt19937_64& rng, const ChainModel& chain) {
  std::vector<double> q;
  for (const ChainDof& d : chain.dofs)
    q.push_back(std::uniform_real_distribution(d.lower, d.upper)(rng));
  return q;
}

bool within_limits(const ChainModel& chain, const std::vector<double>& q) {
  for (std::size_t k = 0; k < q.size(); ++k) {
    if (!(q[k] >= chain.dofs[k].lower && q[k] <= chain.dofs[k].upper)) return false;
  }
  return true;
}

// The chain semantics spelled out with 4x4 matrices, independent of the solver's FK: the world
// transform of the chain's last frame.
glm::dmat4 reference_last_frame(const ChainModel& chain, const glm::dmat4& base,
                                const std::vector<double>& q) {
  glm::dmat4 frame = base;
  for (std::size_t k = 0; k < q.size(); ++k) {
    glm::dvec3 axis(0.0);
    axis[chain.dofs[k].axis] = 1.0;
    frame = glm::rotate(glm::translate(frame, chain.dofs[k].offset), q[k], axis);
  }
  return frame;
}

glm::dvec3 reference_effector(const ChainModel& chain, const glm::dmat4& base,
                              const std::vector<double>& q) {
  return glm::dvec3(reference_last_frame(chain, base, q) * glm::dvec4(chain.effector_offset, 1.0));
}

// Clips of smooth random joint paths inside the limits, 120 Hz; their FK are the targets, so
// every target is reachable. Each joint swings within `amplitude` x its range about the middle.
struct Trajectories {
  std::vector<std::vector<glm::dvec3>> clips;
  double max_joint_step = 0.0;  // of the generating paths, radians per frame
};

// Smooth random joint paths inside the limits, sampled at 120 Hz: per clip, per frame, the DOFs'
// values (two sine waves per DOF around the middle of its range, `amplitude` of its half-range).
std::vector<std::vector<std::vector<double>>> smooth_joint_paths(const ChainModel& chain,
                                                                 std::uint64_t seed, int clip_count,
                                                                 int frames, double amplitude) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> freq(0.05, 0.4);  // Hz
  std::uniform_real_distribution<double> phase(0.0, 2.0 * kPi);
  std::vector<std::vector<std::vector<double>>> out;
  for (int c = 0; c < clip_count; ++c) {
    struct Path {
      double f1, p1, f2, p2;
    };
    std::vector<Path> paths;
    for (std::size_t k = 0; k < chain.dofs.size(); ++k) {
      paths.push_back({freq(rng), phase(rng), freq(rng), phase(rng)});
    }
    std::vector<std::vector<double>> clip;
    for (int f = 0; f < frames; ++f) {
      const double t = f / 120.0;
      std::vector<double> q(chain.dofs.size());
      for (std::size_t k = 0; k < q.size(); ++k) {
        const ChainDof& d = chain.dofs[k];
        const Path& p = paths[k];
        const double wave =
            0.6 * std::sin(2 * kPi * p.f1 * t + p.p1) + 0.4 * std::sin(2 * kPi * p.f2 * t + p.p2);
        q[k] = 0.5 * (d.lower + d.upper) + 0.5 * amplitude * (d.upper - d.lower) * wave;
      }
      clip.push_back(std::move(q));
    }
    out.push_back(std::move(clip));
  }
  return out;
}

// Effector paths of smooth_joint_paths: every target is reachable.
Trajectories reachable_trajectories(const ChainModel& chain, const glm::dmat4& base,
                                    std::uint64_t seed, int clip_count, int frames,
                                    double amplitude) {
  Trajectories out;
  for (const auto& path : smooth_joint_paths(chain, seed, clip_count, frames, amplitude)) {
    std::vector<glm::dvec3> clip;
    for (std::size_t f = 0; f < path.size(); ++f) {
      for (std::size_t k = 0; f > 0 && k < path[f].size(); ++k) {
        out.max_joint_step = std::max(out.max_joint_step, std::abs(path[f][k] - path[f - 1][k]));
      }
      clip.push_back(effector_position(chain, base, path[f]));
    }
    out.clips.push_back(std::move(clip));
  }
  return out;
}

struct Run {
  std::vector<double> q;  // frames x dofs
  std::vector<double> error;
  std::vector<IkStatus> status;
  std::vector<std::uint32_t> iterations;
};

constexpr double kFrameTime = 1.0 / 120.0;

// Solves every clip with solve_clip (120 Hz), each from the rest posture.
Run solve_all(const ChainModel& chain, const IkSettings& settings, const glm::dmat4& base,
              const Trajectories& trajectories) {
  Run run;
  IkWorkspace ws;
  for (const auto& clip : trajectories.clips) {
    std::vector<double> joints(clip.size() * chain.dofs.size());
    std::vector<FrameSolve> solves(clip.size());
    solve_clip(chain, settings, base, clip, kFrameTime, rest_posture(chain), joints, solves, ws);
    run.q.insert(run.q.end(), joints.begin(), joints.end());
    for (const FrameSolve& s : solves) {
      run.error.push_back(s.error);
      run.status.push_back(s.status);
      run.iterations.push_back(s.iterations);
    }
  }
  return run;
}

// The velocity bound of every frame after a clip's first: no DOF moves more than max_velocity x
// frame_time (plus rounding) from one frame to the next. Returns the frames that break it.
std::size_t velocity_violations(const ChainModel& chain, std::span<const double> q,
                                std::span<const std::size_t> clip_frames, double frame_time,
                                double slack) {
  const std::size_t n = chain.dofs.size();
  std::size_t broken = 0, frame = 0;
  for (const std::size_t frames : clip_frames) {
    for (std::size_t f = 0; f < frames; ++f, ++frame) {
      for (std::size_t k = 0; f > 0 && k < n; ++k) {
        const double step = std::abs(q[frame * n + k] - q[(frame - 1) * n + k]);
        if (step > chain.dofs[k].max_velocity * frame_time + slack) {
          ++broken;
          break;
        }
      }
    }
  }
  return broken;
}

TEST_CASE("forward kinematics follows the chain semantics", "[cpu][ik]") {
  std::mt19937_64 rng(11);
  for (int i = 0; i < 200; ++i) {
    const ChainModel chain = i == 0 ? human_arm() : random_chain(rng, 1 + i % kMaxChainDofs);
    const glm::dmat4 base = arm_base();
    const std::vector<double> q = random_pose(rng, chain);
    const glm::dvec3 d = effector_position(chain, base, q) - reference_effector(chain, base, q);
    CHECK(glm::length(d) < 1e-12);
  }
}

TEST_CASE("the analytic Jacobian matches central differences", "[cpu][ik]") {
  std::mt19937_64 rng(12);
  IkWorkspace ws;
  double worst = 0.0;
  for (int i = 0; i < 300; ++i) {
    const ChainModel chain = i % 3 == 0 ? human_arm() : random_chain(rng, 1 + i % kMaxChainDofs);
    // Any affine base: the Jacobian does not assume a rigid one.
    const glm::dmat4 base = glm::scale(arm_base(), {1.0, 1.3, 0.8});
    std::vector<double> q = random_pose(rng, chain);
    const std::size_t n = q.size();
    std::vector<double> jacobian(3 * n);
    position_jacobian(chain, base, q, ws, jacobian);
    double scale = 0.0;
    for (double v : jacobian) scale = std::max(scale, std::abs(v));
    const double h = 1e-5;
    for (std::size_t k = 0; k < n; ++k) {
      const double qk = q[k];
      q[k] = qk + h;
      const glm::dvec3 plus = effector_position(chain, base, q);
      q[k] = qk - h;
      const glm::dvec3 minus = effector_position(chain, base, q);
      q[k] = qk;
      const glm::dvec3 fd = (plus - minus) / (2.0 * h);
      for (int r = 0; r < 3; ++r) {
        worst = std::max(worst, std::abs(jacobian[r * n + k] - fd[r]) / std::max(scale, 1e-3));
      }
    }
  }
  std::printf("jacobian vs central differences: worst relative difference %.3g\n", worst);
  CHECK(worst < 1e-6);
}

struct Summary {
  double within = 0.0;          // fraction of frames with the effector within 1e-4 m of the target
  double iterations = 0.0;      // per frame
  double max_joint_step = 0.0;  // between consecutive frames of a clip, radians
  bool limits_held = true;
  std::size_t velocity_violations = 0;  // frames where a DOF moved faster than its bound
  std::array<std::size_t, 4> statuses{};
};

Summary summarise(const char* name, const ChainModel& chain, const glm::dmat4& base,
                  const Trajectories& trajectories, const Run& run) {
  const std::size_t n = chain.dofs.size();
  Summary out;
  std::size_t frame = 0, within = 0;
  for (const auto& clip : trajectories.clips) {
    for (std::size_t f = 0; f < clip.size(); ++f, ++frame) {
      const std::vector<double> q(run.q.begin() + frame * n, run.q.begin() + (frame + 1) * n);
      const double reached = glm::length(effector_position(chain, base, q) - clip[f]);
      CHECK(std::abs(reached - run.error[frame]) < 1e-9);  // the reported error is the true one
      within += reached <= 1e-4;
      out.limits_held = out.limits_held && within_limits(chain, q);
      ++out.statuses[static_cast<std::size_t>(run.status[frame])];
      out.iterations += run.iterations[frame];
      // The first frame of a clip starts from rest, not from a neighbouring frame.
      for (std::size_t k = 0; f > 0 && k < n; ++k) {
        out.max_joint_step =
            std::max(out.max_joint_step, std::abs(q[k] - run.q[(frame - 1) * n + k]));
      }
    }
  }
  out.within = double(within) / double(frame);
  out.iterations /= double(frame);
  std::vector<std::size_t> frames;
  for (const auto& clip : trajectories.clips) frames.push_back(clip.size());
  out.velocity_violations = velocity_violations(chain, run.q, frames, kFrameTime, 1e-12);
  std::printf(
      "%s: %zu frames, %.5f within 1e-4 m, %.3f iterations/frame, max joint step %.4f rad/frame "
      "(input paths %.4f); converged %zu, iteration-cap %zu, unreachable %zu, limit-bound %zu\n",
      name, frame, out.within, out.iterations, out.max_joint_step, trajectories.max_joint_step,
      out.statuses[0], out.statuses[1], out.statuses[2], out.statuses[3]);
  return out;
}

// Every IK case: the limits hold, and the velocity bound on every frame, so no flips: no DOF
// jumps more than max_velocity x frame time (6 degrees here) between frames. The largest step
// is printed beside the joint paths' that made the targets.
void check_continuity(const Summary& s, const Trajectories& trajectories) {
  CHECK(s.limits_held);
  CHECK(s.velocity_violations == 0);
  CHECK(s.max_joint_step <= 0.1047197552);  // 720 degrees per second at 120 Hz
  CHECK(trajectories.max_joint_step < 0.1047197552);
}

}  // namespace

TEST_CASE("reachable smooth trajectories are tracked within 1e-4 m", "[cpu][ik]") {
  const ChainModel chain = human_arm();
  const glm::dmat4 base = arm_base();
  // Joints swinging over the middle 60% of their ranges: the postures of ordinary reaching.
  const Trajectories trajectories = reachable_trajectories(chain, base, 13, 200, 480, 0.6);
  const Run run = solve_all(chain, IkSettings{}, base, trajectories);
  const Summary s = summarise("reachable, 60% of ranges", chain, base, trajectories, run);
  CHECK(s.within >= 0.999);
  check_continuity(s, trajectories);
}

TEST_CASE("trajectories that skirt the joint limits are mostly tracked", "[cpu][ik]") {
  // Joints swinging over 90% of their ranges: the solver's posture differs from the generating one
  // and can run into limits the generating one skirts; some frames end limit-bound there.
  const ChainModel chain = human_arm();
  const glm::dmat4 base = arm_base();
  const Trajectories trajectories = reachable_trajectories(chain, base, 13, 200, 480, 0.9);
  const Run run = solve_all(chain, IkSettings{}, base, trajectories);
  const Summary s = summarise("reachable, 90% of ranges", chain, base, trajectories, run);
  CHECK(s.within >= 0.98);
  check_continuity(s, trajectories);
  CHECK(s.statuses[static_cast<std::size_t>(IkStatus::Unreachable)] == 0);
}

TEST_CASE("trajectories pushed out of reach stretch the arm toward them", "[cpu][ik]") {
  const ChainModel chain = human_arm();
  const glm::dmat4 base = arm_base();
  const double reach = chain_reach(chain);
  const glm::dvec3 shoulder(base * glm::dvec4(chain.dofs[0].offset, 1.0));
  Trajectories trajectories = reachable_trajectories(chain, base, 17, 50, 480, 0.6);
  for (auto& clip : trajectories.clips) {
    for (glm::dvec3& p : clip) p = shoulder + 1.6 * (p - shoulder);
  }
  const Run run = solve_all(chain, IkSettings{}, base, trajectories);
  const Summary s = summarise("pushed out 1.6x", chain, base, trajectories, run);
  check_continuity(s, trajectories);
  std::size_t frame = 0;
  for (const auto& clip : trajectories.clips) {
    for (const glm::dvec3& p : clip) {
      const double dist = glm::length(p - shoulder);
      if (dist > reach) CHECK(run.status[frame] == IkStatus::Unreachable);
      CHECK(run.error[frame] >= dist - reach - 1e-12);
      ++frame;
    }
  }
}

TEST_CASE("the same input gives bit-identical output", "[cpu][ik]") {
  const ChainModel chain = human_arm();
  const glm::dmat4 base = arm_base();
  const Trajectories trajectories = reachable_trajectories(chain, base, 14, 20, 240, 0.9);
  const Run a = solve_all(chain, IkSettings{}, base, trajectories);
  const Run b = solve_all(chain, IkSettings{}, base, trajectories);
  REQUIRE(a.q.size() == b.q.size());
  CHECK(std::memcmp(a.q.data(), b.q.data(), a.q.size() * sizeof(double)) == 0);
  CHECK(std::memcmp(a.error.data(), b.error.data(), a.error.size() * sizeof(double)) == 0);
  CHECK(a.status == b.status);
  CHECK(a.iterations == b.iterations);
}

TEST_CASE("targets out of reach are unreachable and the arm stretches toward them", "[cpu][ik]") {
  const ChainModel chain = human_arm();
  const glm::dmat4 base = arm_base();
  const double reach = chain_reach(chain);
  REQUIRE(std::abs(reach - 0.66) < 1e-12);
  const glm::dvec3 shoulder(base * glm::dvec4(chain.dofs[0].offset, 1.0));
  std::mt19937_64 rng(15);
  std::normal_distribution<double> normal;
  std::uniform_real_distribution<double> distance(0.7, 3.0);
  IkWorkspace ws;
  std::vector<double> q;
  for (const ChainDof& d : chain.dofs) q.push_back(d.rest);
  double worst_excess = 0.0, iterations = 0.0;
  int close = 0;
  const int count = 2000;
  for (int i = 0; i < count; ++i) {
    // Directions in front of the actor (local +Z, turned by the base), where the straight arm
    // points within the shoulder's limits.
    glm::dvec3 local(normal(rng), normal(rng), std::abs(normal(rng)) + 0.5);
    local = glm::normalize(local);
    const glm::dvec3 direction = glm::dmat3(base) * local;
    const double dist = distance(rng);
    const FrameSolve s = solve_frame(chain, IkSettings{}, base, shoulder + dist * direction, q, ws);
    iterations += s.iterations;
    CHECK(s.status == IkStatus::Unreachable);
    CHECK(within_limits(chain, q));
    for (double v : q) CHECK(std::isfinite(v));
    CHECK(s.error >= dist - reach - 1e-12);
    worst_excess = std::max(worst_excess, s.error - (dist - reach));
    close += s.error - (dist - reach) < 1e-4;
  }
  std::printf(
      "unreachable, random jumps: %.4f within 1e-4 m of distance - reach, worst %.3g m, %.2f "
      "iterations/frame\n",
      double(close) / count, worst_excess, iterations / count);
  // The aim point is 1e-4 reach = 6.6e-5 m short of full stretch; a few directions need a wrist
  // or shoulder limit that keeps the arm from pointing straight at the target.
  CHECK(close >= 0.98 * count);
  CHECK(worst_excess < 5e-3);
}

TEST_CASE("a DOF pinned at a limit that blocks the target gives limit-bound", "[cpu][ik]") {
  IkWorkspace ws;
  SECTION("planar two-link arm whose shoulder cannot swing down") {
    ChainModel chain;
    chain.dofs = {dof(2, {0, 0, 0}, 0.0, 0.5, 0.2), dof(2, {0.5, 0, 0}, -0.2, 0.2, 0.0)};
    chain.effector_offset = {0.5, 0.0, 0.0};
    const glm::dvec3 target(0.9 * std::cos(-1.0), 0.9 * std::sin(-1.0), 0.0);  // within reach
    std::vector<double> q{0.2, 0.0};
    const FrameSolve s = solve_frame(chain, IkSettings{}, glm::dmat4(1.0), target, q, ws);
    CHECK(s.status == IkStatus::LimitBound);
    CHECK(q[0] == 0.0);  // pinned exactly on its lower limit
    CHECK(within_limits(chain, q));
    CHECK(s.error > 0.1);
  }
  SECTION("human arm asked to touch its own shoulder, beyond the elbow's flexion") {
    const ChainModel chain = human_arm();
    const glm::dmat4 base = arm_base();
    std::vector<double> q;
    for (const ChainDof& d : chain.dofs) q.push_back(d.rest);
    const glm::dvec3 target(base *
                            glm::dvec4(chain.dofs[0].offset + glm::dvec3(0, -0.03, 0.04), 1.0));
    const FrameSolve s = solve_frame(chain, IkSettings{}, base, target, q, ws);
    CHECK(s.status == IkStatus::LimitBound);
    CHECK(q[3] == chain.dofs[3].lower);  // the elbow at full flexion
    CHECK(within_limits(chain, q));
  }
}

TEST_CASE("a warm start within tolerance costs no iteration", "[cpu][ik]") {
  const ChainModel chain = human_arm();
  const glm::dmat4 base = arm_base();
  std::vector<double> q;
  for (const ChainDof& d : chain.dofs) q.push_back(d.rest);
  const std::vector<double> start = q;
  IkWorkspace ws;
  const FrameSolve s =
      solve_frame(chain, IkSettings{}, base, effector_position(chain, base, q), q, ws);
  CHECK(s.status == IkStatus::Converged);
  CHECK(s.iterations == 0);
  CHECK(q == start);
}

// A descent that never converges and records where each of search()'s starts begins and whether
// it was run as a restart.
struct RecordingDescent {
  std::size_t dofs = 0;
  std::vector<std::vector<double>> starts;
  std::vector<bool> restarts;
  void at(const double*) {}
  double run(const double* q, bool restart, std::uint32_t& iterations, bool& converged) {
    starts.emplace_back(q, q + dofs);
    restarts.push_back(restart);
    ++iterations;
    converged = false;
    return 1.0;
  }
};

TEST_CASE("the rest start is not run again from where the warm start began", "[cpu][ik]") {
  const ChainModel chain = human_arm();
  const std::size_t n = chain.dofs.size();
  const IkSettings settings;
  detail::Box<double> box;
  std::array<double, kMaxChainDofs> rest{};
  for (std::size_t k = 0; k < n; ++k) {
    box.lower[k] = chain.dofs[k].lower;
    box.upper[k] = chain.dofs[k].upper;
    rest[k] = chain.dofs[k].rest;
  }
  const auto run_search = [&](const std::array<double, kMaxChainDofs>& anchor,
                              std::uint32_t& budget) {
    RecordingDescent descent{n, {}, {}};
    std::array<double, kMaxChainDofs> q = anchor;
    std::uint32_t iterations = 0;
    bool converged = true;
    detail::search(chain, settings, box, anchor, /*retry=*/true, 2 + kIkSeedStarts, q.data(),
                   descent, iterations, budget, converged);
    CHECK_FALSE(converged);
    CHECK(iterations == descent.starts.size());
    // Only the warm start runs without the restarts' stagnation cut.
    REQUIRE_FALSE(descent.restarts.empty());
    CHECK_FALSE(descent.restarts.front());
    CHECK(std::all_of(descent.restarts.begin() + 1, descent.restarts.end(),
                      [](bool r) { return r; }));
    return descent.starts;
  };
  const auto posture = [n](const std::array<double, kMaxChainDofs>& a) {
    return std::vector<double>(a.begin(), a.begin() + std::ptrdiff_t(n));
  };
  const std::uint32_t full = kIkRestartBudget;
  // A clip's first frame starts at rest: the rest start would repeat the warm start's descent.
  std::uint32_t budget = full;
  const std::vector<std::vector<double>> from_rest = run_search(rest, budget);
  REQUIRE(from_rest.size() == 1 + kIkSeedStarts);
  CHECK(from_rest[0] == posture(rest));
  for (std::size_t s = 1; s < from_rest.size(); ++s) CHECK(from_rest[s] != posture(rest));
  // Charged as if it had run, so the clip's later frames keep the budget they had.
  CHECK(budget == full - (1 + kIkSeedStarts) * settings.max_iterations);

  // From elsewhere the rest start runs, second.
  std::array<double, kMaxChainDofs> elsewhere = rest;
  elsewhere[0] += 0.1;
  budget = full;
  const std::vector<std::vector<double>> from_elsewhere = run_search(elsewhere, budget);
  REQUIRE(from_elsewhere.size() == 2 + kIkSeedStarts);
  CHECK(from_elsewhere[0] == posture(elsewhere));
  CHECK(from_elsewhere[1] == posture(rest));
  CHECK(std::equal(from_elsewhere.begin() + 2, from_elsewhere.end(), from_rest.begin() + 1));
  CHECK(budget == full - (1 + kIkSeedStarts) * settings.max_iterations);
}

TEST_CASE(
    "a frame within the limits alone restarts from 3 seeds position-only and 4 with orientation",
    "[cpu][ik]") {
  // Targets within reach, on a spiral at 0.6 reach, whose position-only solve ends limit-bound: no
  // start reaches them inside the limits, so every start runs, and each restart is charged
  // max_iterations: the clip's budget tells how many ran. The rest start is charged as run on a
  // first frame (it repeats the warm start), the seeds after it.
  const ChainModel chain = human_arm();
  const glm::dmat4 base = arm_base();
  const IkSettings settings;
  IkSettings oriented = settings;
  oriented.orientation_weight = 0.3;
  // A world orientation to meet too: 3 rad about +Y.
  const glm::dquat turned = glm::angleAxis(3.0, glm::dvec3(0.0, 1.0, 0.0));
  const double reach = chain_reach(chain);
  const glm::dvec3 pivot = glm::dvec3(base * glm::dvec4(chain.dofs[0].offset, 1.0));
  IkWorkspace ws;
  std::size_t blocked = 0;
  for (int i = 0; i < 64; ++i) {
    const double azimuth = 0.1 * i, elevation = -1.2 + 0.04 * i;
    const glm::dvec3 direction(std::cos(elevation) * std::sin(azimuth), std::sin(elevation),
                               std::cos(elevation) * std::cos(azimuth));
    const glm::dvec3 target = pivot + 0.6 * reach * glm::dvec3(base * glm::dvec4(direction, 0.0));
    std::vector<double> q = rest_posture(chain);
    detail::ClipState position_clip;
    const FrameSolve position =
        detail::solve<double>(chain, settings, base, target, std::span(q), 0.0, position_clip,
                              ws.columns.data(), ws.joints.data());
    if (position.status != IkStatus::LimitBound) continue;
    ++blocked;
    CHECK(position_clip.budget ==
          kIkRestartBudget - (1 + kIkPositionSeedStarts) * settings.max_iterations);
    // The same frame orientation-aware: its position is still out of the limits' reach, so it
    // does not converge either, and every start runs.
    q = rest_posture(chain);
    detail::ClipState pose_clip;
    const FrameSolve pose =
        detail::solve<double>(chain, oriented, base, target, std::span(q), 0.0, pose_clip,
                              ws.columns.data(), ws.joints.data(), &turned, ws.axes.data());
    REQUIRE(pose.status != IkStatus::Converged);
    CHECK(pose_clip.budget == kIkRestartBudget - (1 + kIkSeedStarts) * settings.max_iterations);
  }
  std::printf("limit-bound targets among 64 at 0.6 reach: %zu\n", blocked);
  CHECK(blocked >= 4);
}

namespace {

// detail::descend from `start` toward `aim` inside `box`, its null-space pull toward `anchor`, for
// at most `cap` iterations (the uncut descent's path up to there, unless `restart` cuts it): the
// posture, its error and the iterations, and whether the posture is a stationary point of the box.
struct Descended {
  std::array<double, kMaxChainDofs> q{};
  double error = 0.0;
  std::uint32_t iterations = 0;
  bool stationary = false;
};
Descended descend_capped(const ChainModel& chain, const glm::dvec3& aim,
                         const detail::Box<double>& box,
                         const std::array<double, kMaxChainDofs>& start,
                         const std::array<double, kMaxChainDofs>& anchor, bool restart,
                         std::uint32_t cap) {
  const std::size_t n = chain.dofs.size();
  const double reach = chain_reach(chain);
  IkSettings capped;
  capped.max_iterations = cap;
  Descended d;
  d.q = start;
  std::array<glm::dvec3, kMaxChainDofs> columns, joints;
  glm::dvec3 effector = detail::forward(chain, d.q.data(), columns.data(), joints.data());
  double lambda = detail::kLambdaMin * reach;
  d.error = detail::descend(chain, capped, aim, box, anchor, reach, d.q.data(), effector,
                            columns.data(), joints.data(), restart, lambda, d.iterations);
  std::array<double, kMaxChainDofs> gradient{};
  const double threshold =
      detail::position_gradient(n, columns.data(), aim - effector, reach, gradient.data());
  d.stationary = detail::stationary_in_box(n, box, d.q.data(), gradient.data(), threshold);
  return d;
}

// One draw of a target around the chain's first joint, uniform in the ball of 0.9 x its reach (by
// rejection: none when the draw falls outside), many of them held by the limits.
std::optional<glm::dvec3> ball_target(std::mt19937& rng, const ChainModel& chain) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const glm::dvec3 offset{u(rng), u(rng), u(rng)};
  if (glm::length(offset) > 1.0) return std::nullopt;
  return chain.dofs[0].offset + 0.9 * chain_reach(chain) * offset;
}

}  // namespace

TEST_CASE("a restart ends at the first check where its error fell too little", "[cpu][ik]") {
  // detail::descend as a restart from each seed start, to targets around the shoulder within the
  // joint limits alone: its posture is the uncut descent's after as many iterations (the cut
  // leaves the path alone), and where the uncut one goes on, the restart stopped at a multiple of
  // kProgressWindow where the error fell by less than kMinProgress over the window, after every
  // earlier check found more.
  const ChainModel chain = human_arm();
  const std::size_t n = chain.dofs.size();
  const IkSettings settings;
  detail::Box<double> box;
  std::array<double, kMaxChainDofs> anchor{};
  for (std::size_t k = 0; k < n; ++k) {
    box.lower[k] = chain.dofs[k].lower;
    box.upper[k] = chain.dofs[k].upper;
    anchor[k] = chain.dofs[k].rest;
  }
  std::array<double, kMaxChainDofs> start{};
  glm::dvec3 aim(0.0);
  const auto descend = [&](bool restart, std::uint32_t cap) {
    return descend_capped(chain, aim, box, start, anchor, restart, cap);
  };
  std::mt19937 rng(5);
  std::size_t cut = 0;
  for (std::uint32_t i = 0; i < 300; ++i) {
    const std::optional<glm::dvec3> target = ball_target(rng, chain);
    if (!target) continue;
    aim = *target;
    const std::uint32_t seed = i % kIkSeedStarts;
    for (std::size_t k = 0; k < n; ++k) {
      start[k] = detail::seed_start(seed, k, box.lower[k], box.upper[k]);
    }
    const Descended restarted = descend(true, settings.max_iterations);
    const Descended same_length = descend(false, restarted.iterations);
    CHECK(restarted.q == same_length.q);
    CHECK(restarted.error == same_length.error);
    if (descend(false, settings.max_iterations).iterations == restarted.iterations) {
      continue;  // ended as the warm start's descent would
    }
    ++cut;
    const std::uint32_t window = detail::kProgressWindow;
    const double enough = 1.0 - detail::kMinProgress;
    CHECK(restarted.error > settings.tolerance);
    REQUIRE(restarted.iterations % window == 0);
    REQUIRE(restarted.iterations >= window);
    CHECK(restarted.error > enough * descend(false, restarted.iterations - window).error);
    for (std::uint32_t at = window; at < restarted.iterations; at += window) {
      CHECK(descend(false, at).error <= enough * descend(false, at - window).error);
    }
  }
  std::printf("restarts cut as stagnant: %zu\n", cut);
  CHECK(cut >= 20);
}

TEST_CASE("a descent ends at the first posture that is a stationary point of the box",
          "[cpu][ik]") {
  // detail::descend as a warm start from each seed start, to targets around the shoulder, within
  // the joint limits and a velocity box around the seed: where it ends short of the cap without
  // converging, its posture is a stationary point of the box (stationary_in_box) or the damping
  // walked past lambda_max; at none of the postures it passed after its second iteration was it
  // one (the uncut descent's posture after as many iterations), so it did not go on past one.
  const ChainModel chain = human_arm();
  const std::size_t n = chain.dofs.size();
  const IkSettings settings;
  std::mt19937 rng(9);
  std::size_t ended_stationary = 0;
  for (std::uint32_t i = 0; i < 300; ++i) {
    const std::optional<glm::dvec3> aim = ball_target(rng, chain);
    if (!aim) continue;
    detail::Box<double> box;
    std::array<double, kMaxChainDofs> seed{};
    for (std::size_t k = 0; k < n; ++k) {
      const ChainDof& dof = chain.dofs[k];
      seed[k] = detail::seed_start(i % kIkSeedStarts, k, dof.lower, dof.upper);
      box.lower[k] = std::max(dof.lower, seed[k] - 0.3);
      box.upper[k] = std::min(dof.upper, seed[k] + 0.3);
    }
    const auto descend = [&](std::uint32_t cap) {
      return descend_capped(chain, *aim, box, seed, seed, /*restart=*/false, cap);
    };
    const Descended full = descend(settings.max_iterations);
    if (full.error <= settings.tolerance || full.iterations == settings.max_iterations) continue;
    ended_stationary += full.stationary;
    for (std::uint32_t at = 2; at < full.iterations; ++at) {
      const Descended part = descend(at);
      CHECK(part.iterations == at);
      CHECK_FALSE(part.stationary);
    }
  }
  std::printf("descents ended at a stationary point of the box: %zu\n", ended_stationary);
  CHECK(ended_stationary >= 20);
}

TEST_CASE("a warm start outside the limits is clamped into them", "[cpu][ik]") {
  const ChainModel chain = human_arm();
  std::vector<double> q{5.0, -5.0, 5.0, 5.0, -5.0, 5.0, -5.0};
  IkWorkspace ws;
  solve_frame(chain, IkSettings{}, arm_base(), {0.0, 1.0, -1.7}, q, ws);
  CHECK(within_limits(chain, q));
}

TEST_CASE("the solver in float agrees with double on statuses", "[cpu][ik]") {
  // The GPU solves in float (shaders/ik_solve.glsl mirrors detail::solve); this runs the same
  // algorithm in float on the CPU to estimate how often float and double statuses agree.
  const ChainModel chain = human_arm();
  const glm::dmat4 base = arm_base();
  const IkSettings settings;
  const Trajectories trajectories = reachable_trajectories(chain, base, 16, 100, 480, 0.6);
  const Run reference = solve_all(chain, settings, base, trajectories);
  std::array<glm::vec3, kMaxChainDofs> columns, joints;
  std::size_t frame = 0, same = 0, within = 0;
  double worst_q = 0.0;
  for (const auto& clip : trajectories.clips) {
    std::vector<float> q;
    for (const ChainDof& d : chain.dofs) q.push_back(static_cast<float>(d.rest));
    detail::ClipState clip_state;
    for (std::size_t f = 0; f < clip.size(); ++f) {
      const float step_time = f > 0 ? static_cast<float>(kFrameTime) : 0.0f;
      const FrameSolve s =
          detail::solve<float>(chain, settings, base, clip[f], std::span(q), step_time, clip_state,
                               columns.data(), joints.data());
      same += s.status == reference.status[frame];
      within += s.error <= 1e-4;
      for (std::size_t k = 0; k < q.size(); ++k) {
        worst_q = std::max(worst_q, std::abs(double(q[k]) - reference.q[frame * q.size() + k]));
      }
      ++frame;
    }
  }
  std::printf(
      "float vs double: %.5f same status, %.5f within 1e-4 m in float, worst joint "
      "difference %.3g rad\n",
      double(same) / double(frame), double(within) / double(frame), worst_q);
  CHECK(double(same) / double(frame) >= 0.999);
  CHECK(double(within) / double(frame) >= 0.999);
}

namespace {

// d|target - effector|^2/2 / dq by central differences of reference_effector: independent of the
// solver's FK and Jacobian.
std::vector<double> error_gradient(const ChainModel& chain, const glm::dmat4& base,
                                   const glm::dvec3& target, std::vector<double> q) {
  std::vector<double> gradient(q.size());
  const glm::dvec3 residual = reference_effector(chain, base, q) - target;
  const double h = 1e-6;
  for (std::size_t k = 0; k < q.size(); ++k) {
    const double qk = q[k];
    q[k] = qk + h;
    const glm::dvec3 plus = reference_effector(chain, base, q);
    q[k] = qk - h;
    const glm::dvec3 minus = reference_effector(chain, base, q);
    q[k] = qk;
    gradient[k] = glm::dot((plus - minus) / (2.0 * h), residual);
  }
  return gradient;
}

// Solves A x = b for a small symmetric positive definite A (n x n, row-major) by Cholesky.
std::vector<double> solve_spd(std::vector<double> a, std::vector<double> b, std::size_t n) {
  for (std::size_t j = 0; j < n; ++j) {
    for (std::size_t k = 0; k < j; ++k) a[j * n + j] -= a[j * n + k] * a[j * n + k];
    a[j * n + j] = std::sqrt(a[j * n + j]);
    for (std::size_t i = j + 1; i < n; ++i) {
      for (std::size_t k = 0; k < j; ++k) a[i * n + j] -= a[i * n + k] * a[j * n + k];
      a[i * n + j] /= a[j * n + j];
    }
  }
  for (std::size_t i = 0; i < n; ++i) {
    for (std::size_t k = 0; k < i; ++k) b[i] -= a[i * n + k] * b[k];
    b[i] /= a[i * n + i];
  }
  for (std::size_t i = n; i-- > 0;) {
    for (std::size_t k = i + 1; k < n; ++k) b[i] -= a[k * n + i] * b[k];
    b[i] /= a[i * n + i];
  }
  return b;
}

// Bounds per DOF for the independent solve: the joint limits, or a frame's narrower box.
struct Bounds {
  std::vector<double> lower, upper;
};

Bounds joint_limits(const ChainModel& chain) {
  Bounds b;
  for (const ChainDof& d : chain.dofs) {
    b.lower.push_back(d.lower);
    b.upper.push_back(d.upper);
  }
  return b;
}

// The smallest |target - effector| that an independent bounded least-squares solve finds within
// `bounds`: projected Levenberg-Marquardt (Gauss-Newton on the free DOFs, a DOF leaving the
// active set when its gradient points inward) over finite differences of reference_effector,
// from each of `starts` (clamped into the bounds) in turn until one comes within `enough`.
double independent_least_squares(const ChainModel& chain, const glm::dmat4& base,
                                 const glm::dvec3& target,
                                 const std::vector<std::vector<double>>& starts, double enough,
                                 const Bounds& bounds) {
  const std::size_t n = chain.dofs.size();
  double best = INFINITY;
  for (const std::vector<double>& start : starts) {
    std::vector<double> q = start;
    for (std::size_t k = 0; k < n; ++k) q[k] = std::clamp(q[k], bounds.lower[k], bounds.upper[k]);
    double error = glm::length(reference_effector(chain, base, q) - target);
    double mu = 1e-3;
    for (int it = 0; it < 100 && error > 1e-7 && mu < 1e6; ++it) {
      const glm::dvec3 residual = reference_effector(chain, base, q) - target;
      std::vector<glm::dvec3> columns(n);
      const double h = 1e-6;
      for (std::size_t k = 0; k < n; ++k) {
        std::vector<double> plus = q, minus = q;
        plus[k] += h;
        minus[k] -= h;
        columns[k] =
            (reference_effector(chain, base, plus) - reference_effector(chain, base, minus)) /
            (2.0 * h);
      }
      std::vector<std::size_t> free;
      for (std::size_t k = 0; k < n; ++k) {
        const double g = glm::dot(columns[k], residual);
        const bool held = (q[k] <= bounds.lower[k] && g > 0) || (q[k] >= bounds.upper[k] && g < 0);
        if (!held) free.push_back(k);
      }
      const std::size_t m = free.size();
      std::vector<double> a(m * m), b(m);
      for (std::size_t i = 0; i < m; ++i) {
        b[i] = -glm::dot(columns[free[i]], residual);
        for (std::size_t j = 0; j < m; ++j) {
          a[i * m + j] = glm::dot(columns[free[i]], columns[free[j]]) + (i == j ? mu : 0.0);
        }
      }
      const std::vector<double> step = solve_spd(a, b, m);
      std::vector<double> trial = q;
      for (std::size_t i = 0; i < m; ++i) {
        const std::size_t k = free[i];
        trial[k] = std::clamp(q[k] + step[i], bounds.lower[k], bounds.upper[k]);
      }
      const double trial_error = glm::length(reference_effector(chain, base, trial) - target);
      if (trial_error < error) {
        q = trial;
        error = trial_error;
        mu = std::max(mu / 3.0, 1e-12);
      } else {
        mu *= 4.0;
      }
    }
    best = std::min(best, error);
    if (best <= enough) break;
  }
  return best;
}

// The rest posture, then postures drawn uniformly within the limits.
std::vector<std::vector<double>> independent_starts(const ChainModel& chain, int count) {
  std::mt19937_64 rng(99);
  std::vector<std::vector<double>> starts{rest_posture(chain)};
  while (int(starts.size()) < count) starts.push_back(random_pose(rng, chain));
  return starts;
}

}  // namespace

TEST_CASE("hard jobs: every status means what its definition says", "[cpu][ik]") {
  // Objects within 0.6 m of the shoulder, both frames: unreachable, limit-blocked and reachable
  // targets mixed. Each frame's status is checked against its definition (IkStatus) with the
  // test's own FK and finite-difference gradients; the box is rebuilt from the previous frame.
  std::array<std::size_t, 4> seen{};
  for (const FrameKind kind : {FrameKind::ObjectShoulder, FrameKind::ObjectHand}) {
    const JobPlan plan = spread_reach_plan(40, kind, 0.6, 21);  // default repairs: theirs too
    const ChainModel& chain = plan.ik->chain;
    const std::size_t n = chain.dofs.size();
    const double reach = chain_reach(chain);
    const double tolerance = plan.ik->settings.tolerance;
    IkWorkspace ws;
    ClipReference ref;
    std::array<std::size_t, 4> counts{}, wrong{};
    std::size_t velocity_broken = 0, outside_limits = 0;
    double worst_limit_bound = 0.0;  // largest projected gradient / (reach error)
    double weakest_cap = INFINITY;   // smallest over iteration-cap frames of the same
    for (std::uint64_t c = 0; c < plan.retarget.clip_count(); ++c) {
      reference_clip(plan, c, ws, ref);
      const glm::dmat4& base = plan.ik->target_base[plan.retarget.target_of(c)];
      const glm::dvec3 pivot(base * glm::dvec4(chain.dofs[0].offset, 1.0));
      const double frame_time = plan.retarget.demo_frame_time[plan.retarget.demo_of(c)];
      const std::vector<std::size_t> frames{ref.hand.size()};
      velocity_broken += velocity_violations(chain, ref.joints, frames, frame_time, 1e-12);
      for (std::size_t f = 0; f < ref.hand.size(); ++f) {
        const std::vector<double> q(ref.joints.begin() + f * n, ref.joints.begin() + (f + 1) * n);
        outside_limits += !within_limits(chain, q);
        const glm::dvec3 target = ref.hand[f];
        const double error = glm::length(reference_effector(chain, base, q) - target);
        const IkStatus status = ref.ik_status[f];
        ++counts[std::size_t(status)];
        bool ok = std::abs(error - ref.ik_error[f]) < 1e-9;
        const bool beyond = glm::length(target - pivot) > (1.0 - 1e-4) * reach;
        if (status == IkStatus::Converged) ok = ok && !beyond && error <= tolerance;
        if (status == IkStatus::Unreachable) ok = ok && beyond;
        if (status == IkStatus::LimitBound || status == IkStatus::IterationCap) {
          ok = ok && !beyond && error > tolerance;
          // The box: the limits, and the velocity bound around the posture the frame was solved
          // from (the previous frame's; the next one's in a repair's backward pass).
          const std::vector<double> g = error_gradient(chain, base, target, q);
          double projected = 0.0, held = 0.0;
          const SolvedFrom from = ref.ik_solved_from[f];
          CHECK((from == SolvedFrom::Previous ? f > 0 : f + 1 < ref.hand.size()));
          for (std::size_t k = 0; k < n; ++k) {
            double lower = chain.dofs[k].lower, upper = chain.dofs[k].upper;
            if (from != SolvedFrom::LimitsOnly) {
              const std::size_t around = from == SolvedFrom::Previous ? f - 1 : f + 1;
              const double centre = ref.joints[around * n + k];
              lower = std::max(lower, centre - chain.dofs[k].max_velocity * frame_time);
              upper = std::min(upper, centre + chain.dofs[k].max_velocity * frame_time);
            }
            const bool at_lower = q[k] <= lower + 1e-12, at_upper = q[k] >= upper - 1e-12;
            double pg = g[k];
            if (at_lower) pg = std::min(pg, 0.0);
            if (at_upper) pg = std::max(pg, 0.0);
            projected = std::max(projected, std::abs(pg));
            if (at_lower) held = std::max(held, g[k]);  // its multiplier, when positive
            if (at_upper) held = std::max(held, -g[k]);
          }
          const double scale = reach * error;
          const double stationarity =
              held > 0.5 * kIkStationarity * scale ? projected / scale : INFINITY;
          if (status == IkStatus::LimitBound) {
            ok = ok && stationarity <= 1.5 * kIkStationarity;
            worst_limit_bound = std::max(worst_limit_bound, stationarity);
          } else {
            ok = ok && stationarity > 0.5 * kIkStationarity;
            weakest_cap = std::min(weakest_cap, stationarity);
          }
        }
        wrong[std::size_t(status)] += !ok;
      }
    }
    std::printf(
        "%s, 40 objects within 0.6 m: converged %zu, iteration-cap %zu, unreachable %zu, "
        "limit-bound %zu; wrong by definition %zu %zu %zu %zu; limit-bound stationarity worst "
        "%.3g, iteration-cap least %.3g (x reach x error)\n",
        to_string(kind), counts[0], counts[1], counts[2], counts[3], wrong[0], wrong[1], wrong[2],
        wrong[3], worst_limit_bound, weakest_cap);
    CHECK(wrong == std::array<std::size_t, 4>{});
    CHECK(counts[std::size_t(IkStatus::LimitBound)] > 0);
    for (std::size_t k = 0; k < 4; ++k) seen[k] += counts[k];
    CHECK(velocity_broken == 0);
    CHECK(outside_limits == 0);
  }
  CHECK(seen[std::size_t(IkStatus::Unreachable)] > 0);
  CHECK(seen[std::size_t(IkStatus::Converged)] > 0);
}

namespace {

// Clip c of `plan` as the reference solves it, with its chain base and seconds per frame.
struct PlannedClip {
  ClipReference ref;
  glm::dmat4 base;
  double frame_time;
};
PlannedClip planned_clip(const JobPlan& plan, std::uint64_t c, IkWorkspace& ws) {
  PlannedClip clip{{},
                   plan.ik->target_base[plan.retarget.target_of(c)],
                   plan.retarget.demo_frame_time[plan.retarget.demo_of(c)]};
  reference_clip(plan, c, ws, clip.ref);
  return clip;
}

}  // namespace

TEST_CASE("with repairs a frame within the velocity bound restarts from the rest posture alone",
          "[cpu][ik]") {
  // Every frame of a hard job's clips solved from its forward path's posture before it, with
  // repairs (the default) and without: within the velocity bound the first runs the warm start and
  // the rest start alone, the second the seeds too, so where the two differ the second ran more
  // iterations and ended no farther (the same first two starts); a clip's first frame, within the
  // limits alone, is solved the same either way.
  const JobPlan plan = spread_reach_plan(12, FrameKind::ObjectShoulder, 0.6, 23);
  REQUIRE(plan.ik->settings.repairs > 0);
  IkSettings no_repairs = plan.ik->settings;
  no_repairs.repairs = 0;
  const ChainModel& chain = plan.ik->chain;
  const std::size_t n = chain.dofs.size();
  IkWorkspace ws;
  std::size_t differ = 0, first_frames = 0;
  for (std::uint64_t c = 0; c < plan.retarget.clip_count(); ++c) {
    const auto [ref, base, frame_time] = planned_clip(plan, c, ws);
    for (std::size_t f = 0; f < ref.hand.size(); ++f) {
      std::vector<double> with = rest_posture(chain);
      if (f > 0) with.assign(ref.joints.begin() + (f - 1) * n, ref.joints.begin() + f * n);
      std::vector<double> without = with;
      const double step_time = f > 0 ? frame_time : 0.0;
      const FrameSolve a =
          solve_frame(chain, plan.ik->settings, base, ref.hand[f], with, ws, step_time);
      const FrameSolve b =
          solve_frame(chain, no_repairs, base, ref.hand[f], without, ws, step_time);
      if (f == 0) {
        ++first_frames;
        CHECK(a.iterations == b.iterations);
        CHECK(with == without);
        continue;
      }
      CHECK(a.iterations <= b.iterations);
      CHECK(b.error <= a.error);
      if (a.iterations == b.iterations) {
        CHECK(with == without);
        CHECK(a.status == b.status);
        continue;
      }
      ++differ;
    }
  }
  CHECK(first_frames == plan.retarget.clip_count());
  CHECK(differ > 0);
}

TEST_CASE(
    "after a frame that did not converge the warm start begins at the lambda it last accepted",
    "[cpu][ik]") {
  // A hard job's clips solved forward frame by frame twice: carrying the ClipState as solve_clip
  // does, and with its warm_lambda cleared before every frame (each warm start from lambda_min).
  // The state must hold 0 after a converged frame and at least lambda_min after a limit-bound or
  // iteration-capped one; and carried, the limit-bound frames' warm starts skip the rejected
  // steps of the walk back up from lambda_min: fewer iterations, no fewer frames converged.
  const JobPlan plan = spread_reach_plan(12, FrameKind::ObjectShoulder, 0.6, 23);
  const ChainModel& chain = plan.ik->chain;
  const double lambda_min = detail::kLambdaMin * chain_reach(chain);
  IkWorkspace ws;
  std::uint64_t iterations[2] = {0, 0};
  std::size_t converged[2] = {0, 0}, carried_above_min = 0, frames = 0;
  for (std::uint64_t c = 0; c < plan.retarget.clip_count(); ++c) {
    const auto [ref, base, frame_time] = planned_clip(plan, c, ws);
    for (const int carried : {0, 1}) {
      std::vector<double> q = rest_posture(chain);
      detail::ClipState clip_state;
      for (std::size_t f = 0; f < ref.hand.size(); ++f) {
        if (!carried) clip_state.warm_lambda = 0.0;
        carried_above_min += carried && clip_state.warm_lambda > lambda_min;
        const FrameSolve s = detail::solve<double>(chain, plan.ik->settings, base, ref.hand[f],
                                                   std::span(q), f > 0 ? frame_time : 0.0,
                                                   clip_state, ws.columns.data(), ws.joints.data());
        // 0 once the aim is reached (an unreachable frame's aim too, when the arm stretches to it).
        const bool frame_converged = s.status == IkStatus::Converged;
        if (s.status != IkStatus::Unreachable) {
          CHECK((frame_converged ? clip_state.warm_lambda == 0.0
                                 : clip_state.warm_lambda >= lambda_min));
        }
        iterations[carried] += s.iterations;
        converged[carried] += frame_converged;
        frames += carried;
      }
    }
  }
  std::printf(
      "warm lambda carried: %zu of %zu frames begin above lambda_min; iterations %llu against "
      "%llu from lambda_min, converged %zu against %zu\n",
      carried_above_min, frames, static_cast<unsigned long long>(iterations[1]),
      static_cast<unsigned long long>(iterations[0]), converged[1], converged[0]);
  CHECK(carried_above_min > frames / 10);
  CHECK(double(iterations[1]) < 0.95 * double(iterations[0]));
  CHECK(converged[1] >= converged[0]);
}

TEST_CASE("a splice that ends its stretches early as hopeless would not have been kept",
          "[cpu][ik]") {
  // Every frame the forward pass missed, taken as an anchor on that pass's path: repair::splice
  // (which stops a stretch once the splice is hopeless) must keep exactly the splices that the
  // rule itself keeps with both stretches solved on to where they meet and rejoin the path,
  // restated here without the early end. Clips from rest and from a held posture (a sequence's
  // next reach: frame 0 must then lie within the bound of it).
  const JobPlan plan = spread_reach_plan(12, FrameKind::ObjectShoulder, 0.6, 23);
  const ChainModel& chain = plan.ik->chain;
  const std::size_t n = chain.dofs.size();
  IkSettings forward_only = plan.ik->settings;
  forward_only.repairs = 0;
  const std::vector<double> rest = rest_posture(chain);
  IkWorkspace ws;
  std::size_t tried = 0, ended_early = 0, kept = 0;
  for (const ClipStart from : {ClipStart::Rest, ClipStart::Held}) {
    for (std::uint64_t c = 0; c < plan.retarget.clip_count(); ++c) {
      const auto [ref, base, frame_time] = planned_clip(plan, c, ws);
      const std::size_t frames = ref.hand.size();
      // Held: the clip's own first forward posture, held one frame before it.
      std::vector<double> start = rest;
      if (from == ClipStart::Held) start.assign(ref.joints.begin(), ref.joints.begin() + n);
      std::vector<double> joints(frames * n);
      std::vector<FrameSolve> solves(frames);
      solve_clip(chain, forward_only, base, ref.hand, frame_time, start, joints, solves, ws, {},
                 from);
      const auto pose = [n](const std::vector<double>& all, std::size_t f) {
        return std::span<const double>(all).subspan(f * n, n);
      };
      // A stretch from the anchor: frames solved in turn under the velocity bound, each from the
      // posture before it, with the anchor's ClipState.
      struct Stretch {
        std::vector<double> q;
        detail::ClipState clip_state;
      };
      const auto solve_next = [&](Stretch& s, std::size_t f, double step_time) {
        return detail::solve<double>(chain, plan.ik->settings, base, ref.hand[f], s.q, step_time,
                                     s.clip_state, ws.columns.data(), ws.joints.data(), nullptr,
                                     ws.axes.data());
      };
      for (std::size_t at = 1; at < frames; ++at) {
        if (!repair::missed(solves[at].status)) continue;
        Stretch anchor{rest, {}};
        const FrameSolve anchored = solve_next(anchor, at, 0.0);
        if (anchored.status != IkStatus::Converged) continue;
        ++tried;
        const auto converged = [](const FrameSolve& s) { return s.status == IkStatus::Converged; };
        // Both stretches solved on to their ends: where the backward one meets the path (a frame
        // within the bound of the path's posture one frame earlier, or frame 0) and the forward one
        // rejoins it (before a frame the path converged, within the bound of the new posture).
        std::ptrdiff_t gain = 1;
        Stretch back = anchor;
        std::size_t first = at;
        bool met = false;
        while (!met && first > 0) {
          --first;
          gain += converged(solve_next(back, first, frame_time)) - converged(solves[first]);
          met = first == 0
                    ? from == ClipStart::Rest ||
                          repair::within_bound(chain, frame_time, back.q, start)
                    : repair::within_bound(chain, frame_time, back.q, pose(joints, first - 1));
        }
        Stretch ahead = anchor;
        std::size_t last = at;
        while (met && last + 1 < frames &&
               !(converged(solves[last + 1]) &&
                 repair::within_bound(chain, frame_time, ahead.q, pose(joints, last + 1)))) {
          ++last;
          gain += converged(solve_next(ahead, last, frame_time)) - converged(solves[last]);
        }
        // The splice itself, on copies of the path.
        std::vector<double> spliced_joints = joints, scratch;
        std::vector<FrameSolve> spliced_solves = solves, scratch_solves;
        Stretch b = anchor, a = anchor;
        std::size_t solved = 0;
        const auto step = [&](Stretch& s) {
          return [&](std::size_t f, std::span<double> out) {
            ++solved;
            const FrameSolve r = solve_next(s, f, frame_time);
            std::copy(s.q.begin(), s.q.end(), out.begin());
            return r;
          };
        };
        const bool splice_kept =
            repair::splice(chain, frame_time, start, from, spliced_joints, spliced_solves, at,
                           anchor.q, anchored, scratch, scratch_solves, step(b), step(a));
        INFO("clip " << c << (from == ClipStart::Held ? " (held start)" : "")
                     << ", anchor at frame " << at << ": met " << met << ", gain " << gain);
        CHECK(splice_kept == (met && gain > 0));
        if (solved < (at - first) + (last - at)) ++ended_early;
        kept += splice_kept;
      }
    }
  }
  // The job has splices of both kinds, and hopeless ones ended early.
  CHECK(kept > 0);
  CHECK(kept < tried);
  CHECK(ended_early > 0);
  std::printf("splices tried on the forward paths: %zu, kept %zu, ended early as hopeless %zu\n",
              tried, kept, ended_early);
}

TEST_CASE("repairs splice clips onto another branch and keep the velocity bound", "[cpu][ik]") {
  // A hard job's clips solved forward alone, as solve_clip does before its repairs (restated here
  // frame by frame: with repairs, a frame within the velocity bound does not restart), then
  // repaired: the spliced clips must be what solve_clip gives with repairs on, converge more
  // frames, hold the limits and the velocity bound at every frame (the splices' ends included),
  // and mark how each frame was solved.
  const JobPlan plan = spread_reach_plan(12, FrameKind::ObjectShoulder, 0.6, 23);
  REQUIRE(plan.ik->settings.repairs > 0);  // the default
  const ChainModel& chain = plan.ik->chain;
  const std::size_t n = chain.dofs.size();
  IkWorkspace ws;
  const auto solve_forward = [&](const glm::dmat4& base, const std::vector<glm::dvec3>& targets,
                                 double frame_time, const std::vector<double>& start,
                                 ClipStart from, std::vector<double>& joints,
                                 std::vector<FrameSolve>& solves) {
    std::vector<double> q = start;
    detail::ClipState clip_state;
    for (std::size_t f = 0; f < targets.size(); ++f) {
      const bool bounded = f > 0 || from == ClipStart::Held;
      solves[f] = detail::solve<double>(chain, plan.ik->settings, base, targets[f], std::span(q),
                                        bounded ? frame_time : 0.0, clip_state, ws.columns.data(),
                                        ws.joints.data());
      solves[f].from = bounded ? SolvedFrom::Previous : SolvedFrom::LimitsOnly;
      std::copy(q.begin(), q.end(), joints.begin() + std::ptrdiff_t(f * n));
    }
  };
  std::size_t repaired_clips = 0;
  for (const ClipStart from : {ClipStart::Rest, ClipStart::Held}) {
    for (std::uint64_t c = 0; c < plan.retarget.clip_count(); ++c) {
      const auto [ref, base, frame_time] = planned_clip(plan, c, ws);
      const std::size_t frames = ref.hand.size();
      // Held: the clip starts from its own first target's forward posture, held one frame before.
      std::vector<double> start = rest_posture(chain);
      if (from == ClipStart::Held) start.assign(ref.joints.begin(), ref.joints.begin() + n);
      std::vector<double> joints(frames * n), repaired(frames * n);
      std::vector<FrameSolve> solves(frames), repaired_solves(frames);
      solve_forward(base, ref.hand, frame_time, start, from, joints, solves);
      solve_clip(chain, plan.ik->settings, base, ref.hand, frame_time, start, repaired,
                 repaired_solves, ws, {}, from);
      const auto converged = [](const std::vector<FrameSolve>& v) {
        return std::count_if(v.begin(), v.end(),
                             [](const FrameSolve& s) { return s.status == IkStatus::Converged; });
      };
      const auto converged_forward = converged(solves);
      const std::uint64_t work_before = std::accumulate(
          solves.begin(), solves.end(), std::uint64_t{0},
          [](std::uint64_t sum, const FrameSolve& s) { return sum + s.iterations; });
      const std::uint32_t kept = repair_clip(chain, plan.ik->settings, base, ref.hand, frame_time,
                                             start, from, joints, solves, ws);
      CHECK(joints == repaired);
      for (std::size_t f = 0; f < frames; ++f) {
        CHECK(solves[f].status == repaired_solves[f].status);
        CHECK(solves[f].from == repaired_solves[f].from);
        CHECK(solves[f].iterations == repaired_solves[f].iterations);
      }
      const std::uint64_t work_after = std::accumulate(
          solves.begin(), solves.end(), std::uint64_t{0},
          [](std::uint64_t sum, const FrameSolve& s) { return sum + s.iterations; });
      CHECK(work_after >= work_before);
      if (kept == 0) {
        CHECK(converged(solves) == converged_forward);
        continue;
      }
      ++repaired_clips;
      CHECK(converged(solves) > converged_forward);
      std::vector<double> previous = start;
      for (std::size_t f = 0; f < frames; ++f) {
        const std::span<const double> q(joints.data() + f * n, n);
        CHECK(within_limits(chain, std::vector<double>(q.begin(), q.end())));
        // A repair's backward run ends at its anchor, solved within the limits alone.
        if (solves[f].from == SolvedFrom::Next) {
          REQUIRE(f + 1 < frames);
          CHECK(solves[f + 1].from != SolvedFrom::Previous);
        }
        if (f > 0 || from == ClipStart::Held) {
          for (std::size_t k = 0; k < n; ++k) {
            CHECK(std::abs(q[k] - previous[k]) <= chain.dofs[k].max_velocity * frame_time + 1e-12);
          }
        }
        previous.assign(q.begin(), q.end());
      }
    }
  }
  CHECK(repaired_clips > 0);
}

TEST_CASE("hard jobs: the solutions that exist are found", "[cpu][ik]") {
#ifdef MASSREACH_SANITIZED
  // Minutes of double-precision solves under ASan for a statistic the plain build's run checks;
  // the same solver code runs sanitized in the other hard-job cases.
  WARN("skipped in the sanitizer build: the plain build's run checks it");
  return;
#endif
  // Issue 6's goal: of the frames that an independent multi-start bounded least-squares solve
  // brings within 0.1 mm, at least 99% are converged. A sample of the frames (every 7th) of a
  // job against objects within 0.6 m of the shoulder, under both frames. The independent solve
  // looks at each frame alone; the clip solve also keeps the velocity bound from frame to frame,
  // which holds the arm on its branch where the independent solve may jump to another one, and
  // repairs (repair_clip, on by default: --ik-repairs 8) move the clip onto another branch ahead
  // of such frames: the goal holds with the bound and with it lifted.
  for (const FrameKind kind : {FrameKind::ObjectShoulder, FrameKind::ObjectHand}) {
    for (const bool bounded : {false, true}) {
      JobPlan plan = spread_reach_plan(40, kind, 0.6, 23);
      if (!bounded) {
        for (ChainDof& dof : plan.ik->chain.dofs) dof.max_velocity = 1e9;
      }
      const ChainModel& chain = plan.ik->chain;
      const std::vector<std::vector<double>> starts = independent_starts(chain, 12);
      const Bounds limits = joint_limits(chain);
      IkWorkspace ws;
      ClipReference ref;
      std::size_t sampled = 0, reachable = 0, found = 0;
      for (std::uint64_t c = 0; c < plan.retarget.clip_count(); ++c) {
        reference_clip(plan, c, ws, ref);
        const glm::dmat4& base = plan.ik->target_base[plan.retarget.target_of(c)];
        for (std::size_t f = c % 7; f < ref.hand.size(); f += 7, ++sampled) {
          if (independent_least_squares(chain, base, ref.hand[f], starts, 1e-4, limits) > 1e-4) {
            continue;
          }
          ++reachable;
          found += ref.ik_status[f] == IkStatus::Converged;
        }
      }
      const double fraction = double(found) / double(reachable);
      std::printf(
          "%s, 40 objects within 0.6 m, %s: %zu frames sampled, %zu reachable within 0.1 mm by "
          "the independent solve, %.4f of them converged\n",
          to_string(kind), bounded ? "velocity bound" : "no velocity bound", sampled, reachable,
          fraction);
      CHECK(reachable > sampled / 2);
      CHECK(fraction >= 0.99);
    }
  }
}

TEST_CASE("hard jobs: under the velocity bound, the solutions inside each frame's bounds are found",
          "[cpu][ik]") {
#ifdef MASSREACH_SANITIZED
  // Minutes of double-precision solves under ASan for a statistic the plain build's run checks;
  // the same solver code runs sanitized in the other hard-job cases.
  WARN("skipped in the sanitizer build: the plain build's run checks it");
  return;
#endif
  // The goal test's job with the bound: each sampled frame's own bounds are the joint limits and
  // the velocity bound around the solve's previous posture. Where the independent solve finds a
  // posture inside them within 0.1 mm (from that previous posture and 12 spread starts), the frame
  // must be converged: the frames the clip solve misses are those its history leaves no solution.
  // The forward pass alone (repairs 0), so that each frame was solved from the previous one.
  for (const FrameKind kind : {FrameKind::ObjectShoulder, FrameKind::ObjectHand}) {
    JobPlan plan = spread_reach_plan(40, kind, 0.6, 23);
    plan.ik->settings.repairs = 0;
    const ChainModel& chain = plan.ik->chain;
    const std::size_t n = chain.dofs.size();
    const std::vector<std::vector<double>> spread = independent_starts(chain, 12);
    IkWorkspace ws;
    ClipReference ref;
    std::size_t solvable = 0, found = 0;
    for (std::uint64_t c = 0; c < plan.retarget.clip_count(); ++c) {
      reference_clip(plan, c, ws, ref);
      const glm::dmat4& base = plan.ik->target_base[plan.retarget.target_of(c)];
      const double frame_time = plan.retarget.demo_frame_time[plan.retarget.demo_of(c)];
      for (std::size_t f = 1 + c % 7; f < ref.hand.size(); f += 7) {
        const std::vector<double> previous(ref.joints.begin() + std::ptrdiff_t((f - 1) * n),
                                           ref.joints.begin() + std::ptrdiff_t(f * n));
        Bounds box = joint_limits(chain);
        std::vector<std::vector<double>> starts{previous};
        for (std::size_t k = 0; k < n; ++k) {
          const double travel = chain.dofs[k].max_velocity * frame_time;
          box.lower[k] = std::max(box.lower[k], previous[k] - travel);
          box.upper[k] = std::min(box.upper[k], previous[k] + travel);
        }
        // The spread starts mapped from the limits onto the box.
        for (std::vector<double> start : spread) {
          for (std::size_t k = 0; k < n; ++k) {
            const ChainDof& d = chain.dofs[k];
            const double u = (start[k] - d.lower) / (d.upper - d.lower);
            start[k] = box.lower[k] + u * (box.upper[k] - box.lower[k]);
          }
          starts.push_back(start);
        }
        if (independent_least_squares(chain, base, ref.hand[f], starts, 1e-4, box) > 1e-4) continue;
        ++solvable;
        found += ref.ik_status[f] == IkStatus::Converged;
      }
    }
    std::printf(
        "%s, 40 objects within 0.6 m, velocity bound: %zu sampled frames with a solution "
        "inside their own bounds, %zu of them converged\n",
        to_string(kind), solvable, found);
    CHECK(solvable > 1000);
    CHECK(double(found) >= 0.999 * double(solvable));
  }
}

TEST_CASE("hard jobs: the solver in float agrees with double frame by frame", "[cpu][ik]") {
  // As the GPU runs it (float, warm-started and velocity-bounded from the previous frame) and as
  // --verify checks it: each float frame starts from double's posture at the frame double solved
  // it from (the previous one; the next one in a repair's backward pass; rest for a repair's
  // anchor), and is held to VerifyRules' defaults: 99% same status, and on 99% of the frames not
  // both converged float's error at most 1e-4 m above double's.
  const JobPlan plan = spread_reach_plan(20, FrameKind::ObjectShoulder, 0.6, 31);  // repairs on
  const ChainModel& chain = plan.ik->chain;
  const std::size_t dofs = chain.dofs.size();
  std::array<glm::vec3, kMaxChainDofs> columns, joints;
  IkWorkspace ws;
  ClipReference ref;
  std::size_t frames = 0, same = 0, residual_frames = 0, residuals_within = 0;
  for (std::uint64_t c = 0; c < plan.retarget.clip_count(); ++c) {
    reference_clip(plan, c, ws, ref);
    const glm::dmat4& base = plan.ik->target_base[plan.retarget.target_of(c)];
    const float frame_time =
        static_cast<float>(plan.retarget.demo_frame_time[plan.retarget.demo_of(c)]);
    std::vector<float> q(dofs);
    detail::ClipState clip_state;
    for (std::size_t f = 0; f < ref.hand.size(); ++f, ++frames) {
      const SolvedFrom from = ref.ik_solved_from[f];
      for (std::size_t k = 0; k < dofs; ++k) {
        q[k] = from == SolvedFrom::LimitsOnly
                   ? static_cast<float>(chain.dofs[k].rest)
                   : static_cast<float>(
                         ref.joints[(from == SolvedFrom::Previous ? f - 1 : f + 1) * dofs + k]);
      }
      const FrameSolve s =
          detail::solve<float>(chain, plan.ik->settings, base, ref.hand[f], std::span(q),
                               from == SolvedFrom::LimitsOnly ? 0.0f : frame_time, clip_state,
                               columns.data(), joints.data());
      same += s.status == ref.ik_status[f];
      if (s.status != IkStatus::Converged || ref.ik_status[f] != IkStatus::Converged) {
        ++residual_frames;
        residuals_within += s.error <= ref.ik_error[f] + 1e-4;
      }
    }
  }
  std::printf(
      "hard job, float vs double frame by frame: %.5f same status over %zu frames, %.5f of %zu "
      "not both converged within 1e-4 m\n",
      double(same) / double(frames), frames, double(residuals_within) / double(residual_frames),
      residual_frames);
  CHECK(double(same) >= 0.99 * double(frames));
  CHECK(double(residuals_within) >= 0.99 * double(residual_frames));
}

namespace {

// Every clip of `plan` solved by the CPU reference with the elbow hint `hint`.
std::vector<ClipReference> solve_with_hint(JobPlan plan, const std::string& hint,
                                           double weight = 1.0) {
  plan.ik->settings.elbow = make_elbow_hint(plan.ik->chain, hint);
  plan.ik->settings.elbow_weight = weight;
  std::vector<ClipReference> clips(plan.retarget.clip_count());
  IkWorkspace ws;
  for (std::uint64_t c = 0; c < clips.size(); ++c) reference_clip(plan, c, ws, clips[c]);
  return clips;
}

}  // namespace

TEST_CASE("the elbow hint moves the swivel the way asked without moving the hand", "[cpu][ik]") {
  // The built-in human's right arm (-X side, facing +Z) reaching for objects in front of it.
  const JobPlan plan = random_reach_plan(24, 0, 11);
  const ChainModel& chain = plan.ik->chain;
  const std::uint32_t elbow = make_elbow_hint(chain, "down").dof;
  REQUIRE(chain.dofs[elbow].name.starts_with("RightForeArm."));
  const glm::dmat4& base = plan.ik->target_base[0];  // one standing actor for every target
  const glm::dmat4 root = actor_root({0.0, kDefaultHumanPelvisHeight, 0.0}, glm::dquat(1, 0, 0, 0));
  const glm::dvec3 point_in_root{-0.6, 0.1, -0.4};  // behind the right hip
  const glm::dvec3 point(root * glm::dvec4(point_in_root, 1.0));
  const std::vector<ClipReference> none = solve_with_hint(plan, "");
  const std::size_t dofs = chain.dofs.size();

  // What each hint should increase, at the elbow's world position, and by how much at the least on
  // average (metres) at the default weight: the measured gains are 2 mm, 3.6 cm and 8.6 mm.
  struct Case {
    std::string hint;
    const char* what;
    std::function<double(const glm::dvec3&)> score;
    double least;
  };
  const std::string point_hint = "-0.6,0.1,-0.4";  // point_in_root
  const std::vector<Case> cases{
      {"down", "elbow lower", [](const glm::dvec3& e) { return -e.y; }, 0.001},
      {"out", "elbow farther out (-X)", [](const glm::dvec3& e) { return -e.x; }, 0.02},
      {point_hint, "elbow nearer the point",
       [&](const glm::dvec3& e) { return -glm::length(e - point); }, 0.005}};
  for (const Case& c : cases) {
    double default_gain = 0.0;
    for (const double weight : {1.0, 4.0}) {
      const std::vector<ClipReference> hinted = solve_with_hint(plan, c.hint, weight);
      std::size_t frames = 0, both = 0, converged_none = 0, converged_hinted = 0, moved_way = 0;
      std::size_t outside_limits = 0, too_fast = 0;
      double gain = 0.0, worst_hand = 0.0;
      for (std::size_t clip = 0; clip < none.size(); ++clip) {
        const ClipReference& a = none[clip];
        const ClipReference& b = hinted[clip];
        const double frame_time = plan.retarget.demo_frame_time[plan.retarget.demo_of(clip)];
        for (std::size_t f = 0; f < a.hand.size(); ++f, ++frames) {
          const std::span<const double> qa(a.joints.data() + f * dofs, dofs);
          const std::span<const double> qb(b.joints.data() + f * dofs, dofs);
          for (std::size_t k = 0; k < dofs; ++k) {
            outside_limits += !(qb[k] >= chain.dofs[k].lower && qb[k] <= chain.dofs[k].upper);
            if (f > 0) {
              too_fast += std::abs(qb[k] - b.joints[(f - 1) * dofs + k]) >
                          chain.dofs[k].max_velocity * frame_time + 1e-12;
            }
          }
          converged_none += a.ik_status[f] == IkStatus::Converged;
          converged_hinted += b.ik_status[f] == IkStatus::Converged;
          if (a.ik_status[f] != IkStatus::Converged || b.ik_status[f] != IkStatus::Converged) {
            continue;
          }
          ++both;
          worst_hand =
              std::max(worst_hand, glm::length(effector_position(chain, base, qb) - b.hand[f]));
          const double d = c.score(test::dof_joint_position(chain, elbow, base, qb)) -
                           c.score(test::dof_joint_position(chain, elbow, base, qa));
          gain += d;
          moved_way += d > 0.0;
        }
      }
      const double mean_gain = gain / double(both);
      std::printf(
          "elbow hint %s, weight %g: %zu frames, converged %zu (none: %zu), both %zu; %s on %.4f "
          "of "
          "them, by %.4f m on average; hand error at most %.3g m\n",
          c.hint.c_str(), weight, frames, converged_hinted, converged_none, both, c.what,
          double(moved_way) / double(both), mean_gain, worst_hand);
      INFO(c.hint << ", weight " << weight);
      // The hand stays on its target: the hint moves only the null space.
      CHECK(worst_hand <= IkSettings{}.tolerance);
      // Frames that converge without the hint still converge with it.
      CHECK(double(converged_hinted) >= 0.999 * double(converged_none));
      CHECK(double(moved_way) >= 0.9 * double(both));
      CHECK(outside_limits == 0);
      CHECK(too_fast == 0);
      if (weight == 1.0) {
        CHECK(mean_gain >= c.least);
        default_gain = mean_gain;
      } else {
        // A heavier hint moves the elbow farther (measured: about twice as far at 4).
        CHECK(mean_gain >= 1.5 * default_gain);
      }
    }
  }
}

TEST_CASE("hard jobs: the elbow hint does not keep a frame from converging from the same start",
          "[cpu][ik]") {
  // Objects within 0.6 m of the shoulder, turned at random: frames beside the limits and out of
  // reach. Each hinted frame starts from the unhinted solve's previous posture (solve_clip's
  // `follow`), so what is compared is the hint's effect on one frame's solve, not the different
  // track it steers the arm onto (README: on its own track the arm meets other limits).
  for (const FrameKind frame : {FrameKind::ObjectHand, FrameKind::ObjectShoulder}) {
    const JobPlan plan = spread_reach_plan(12, frame, 0.6, 4);
    const ChainModel& chain = plan.ik->chain;
    const std::vector<ClipReference> none = solve_with_hint(plan, "");
    for (const std::string hint : {"down", "out", "-0.6,0.1,-0.4"}) {
      IkSettings settings = plan.ik->settings;
      settings.elbow = make_elbow_hint(chain, hint);
      IkWorkspace ws;
      std::size_t converged = 0, lost = 0;
      for (std::uint64_t c = 0; c < none.size(); ++c) {
        const ClipReference& a = none[c];
        std::vector<double> joints(a.joints.size());
        std::vector<FrameSolve> solves(a.hand.size());
        solve_clip(chain, settings, plan.ik->target_base[plan.retarget.target_of(c)], a.hand,
                   plan.retarget.demo_frame_time[plan.retarget.demo_of(c)], rest_posture(chain),
                   joints, solves, ws, a.joints);
        for (std::size_t f = 0; f < solves.size(); ++f) {
          if (a.ik_status[f] != IkStatus::Converged) continue;
          ++converged;
          lost += solves[f].status != IkStatus::Converged;
        }
      }
      std::printf(
          "elbow hint %s, %s, from the unhinted starts: %zu frames converged without it, "
          "%zu of them not with it\n",
          hint.c_str(), to_string(frame), converged, lost);
      INFO(hint << " " << to_string(frame));
      REQUIRE(converged > 1000);
      CHECK(double(lost) <= 0.002 * double(converged));
    }
  }
}

// Orientation-aware IK (IkSettings::orientation_weight).
namespace {

// The world rotation of the chain's last frame, by reference_last_frame.
glm::dquat reference_rotation(const ChainModel& chain, const glm::dmat4& base,
                              const std::vector<double>& q) {
  return glm::quat_cast(glm::dmat3(reference_last_frame(chain, base, q)));
}

// Clips of smooth random joint paths inside the limits (smooth_joint_paths),
// with the orientation of the chain's last frame along them: every pose target is reachable.
struct PoseTrajectories {
  Trajectories positions;
  std::vector<std::vector<glm::dquat>> orientations;
};

PoseTrajectories reachable_pose_trajectories(const ChainModel& chain, const glm::dmat4& base,
                                             std::uint64_t seed, int clip_count, int frames,
                                             double amplitude) {
  PoseTrajectories out;
  for (const auto& path : smooth_joint_paths(chain, seed, clip_count, frames, amplitude)) {
    std::vector<glm::dvec3> clip;
    std::vector<glm::dquat> turns;
    for (const std::vector<double>& q : path) {
      clip.push_back(reference_effector(chain, base, q));
      turns.push_back(reference_rotation(chain, base, q));
    }
    out.positions.clips.push_back(std::move(clip));
    out.orientations.push_back(std::move(turns));
  }
  return out;
}

struct PoseRun {
  Run run;
  std::vector<double> orientation_error;  // recorded by the solver
  std::vector<double> measured_turn;      // angle(FK rotation, target), by reference_rotation
};

PoseRun solve_all_poses(const ChainModel& chain, const IkSettings& settings, const glm::dmat4& base,
                        const PoseTrajectories& trajectories) {
  PoseRun out;
  IkWorkspace ws;
  const std::size_t n = chain.dofs.size();
  for (std::size_t c = 0; c < trajectories.positions.clips.size(); ++c) {
    const auto& clip = trajectories.positions.clips[c];
    std::vector<double> joints(clip.size() * n);
    std::vector<FrameSolve> solves(clip.size());
    solve_clip(chain, settings, base, clip, kFrameTime, rest_posture(chain), joints, solves, ws, {},
               ClipStart::Rest, trajectories.orientations[c]);
    out.run.q.insert(out.run.q.end(), joints.begin(), joints.end());
    for (std::size_t f = 0; f < clip.size(); ++f) {
      const FrameSolve& s = solves[f];
      out.run.error.push_back(s.error);
      out.run.status.push_back(s.status);
      out.run.iterations.push_back(s.iterations);
      out.orientation_error.push_back(s.orientation_error);
      const std::vector<double> q(joints.begin() + std::ptrdiff_t(f * n),
                                  joints.begin() + std::ptrdiff_t((f + 1) * n));
      out.measured_turn.push_back(
          rotation_angle(reference_rotation(chain, base, q), trajectories.orientations[c][f]));
    }
  }
  return out;
}

constexpr double kDegree = kPi / 180.0;

}  // namespace

TEST_CASE("the effector's rotation follows the chain semantics", "[cpu][ik][orientation]") {
  std::mt19937_64 rng(41);
  const ChainModel chain = human_arm();
  for (int i = 0; i < 50; ++i) {
    const std::vector<double> q = random_pose(rng, chain);
    const glm::dquat solver = effector_rotation(chain, arm_base(), q);
    CHECK(rotation_angle(solver, reference_rotation(chain, arm_base(), q)) < 1e-9);
  }
}

TEST_CASE("orientation-aware IK reaches reachable pose targets within 1 degree",
          "[cpu][ik][orientation]") {
  const ChainModel chain = human_arm();
  const PoseTrajectories poses = reachable_pose_trajectories(chain, arm_base(), 17, 6, 240, 0.6);
  IkSettings settings;
  settings.orientation_weight = 0.3;
  const PoseRun run = solve_all_poses(chain, settings, arm_base(), poses);
  const std::size_t frames = run.run.status.size();
  std::size_t converged = 0, within_degree = 0;
  for (std::size_t f = 0; f < frames; ++f) {
    // The recorded error is the angle FK gives: the solver does not report what it did not reach.
    CHECK(std::abs(run.orientation_error[f] - run.measured_turn[f]) < 1e-9);
    if (run.run.status[f] == IkStatus::Converged) {
      ++converged;
      CHECK(run.run.error[f] <= settings.tolerance);
      CHECK(run.measured_turn[f] <= settings.orientation_tolerance + 1e-12);
    }
    if (run.measured_turn[f] <= kDegree && run.run.error[f] <= 1e-4) ++within_degree;
  }
  std::printf(
      "orientation IK on reachable poses: %zu of %zu frames converged, %zu within 1 deg "
      "and 0.1 mm\n",
      converged, frames, within_degree);
  CHECK(converged >= frames * 99 / 100);
  CHECK(within_degree == frames);
}

TEST_CASE("position-only IK leaves the hand's orientation to chance", "[cpu][ik][orientation]") {
  // The same pose targets solved for position alone: the orientation is off by far more, so the
  // test above measures the orientation rows at work.
  const ChainModel chain = human_arm();
  const PoseTrajectories poses = reachable_pose_trajectories(chain, arm_base(), 17, 6, 240, 0.6);
  const PoseRun position_only = solve_all_poses(chain, IkSettings{}, arm_base(), poses);
  double mean_turn = 0.0;
  for (const double t : position_only.measured_turn) mean_turn += t;
  mean_turn /= double(position_only.measured_turn.size());
  CHECK(mean_turn > 10.0 * kDegree);
  for (const double e : position_only.orientation_error) CHECK(e == 0.0);
}

TEST_CASE("orientation weight 0 is the position-only solve, bit for bit",
          "[cpu][ik][orientation]") {
  const ChainModel chain = human_arm();
  const PoseTrajectories poses = reachable_pose_trajectories(chain, arm_base(), 23, 3, 120, 0.8);
  const Run plain = solve_all(chain, IkSettings{}, arm_base(), poses.positions);
  const PoseRun given = solve_all_poses(chain, IkSettings{}, arm_base(), poses);
  REQUIRE(plain.q.size() == given.run.q.size());
  CHECK(std::memcmp(plain.q.data(), given.run.q.data(), plain.q.size() * sizeof(double)) == 0);
  CHECK(plain.error == given.run.error);
  CHECK(plain.status == given.run.status);
  CHECK(plain.iterations == given.run.iterations);
}

TEST_CASE("the 6 x 6 block solve inverts J J^T + lambda^2 I", "[cpu][ik][orientation]") {
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int trial = 0; trial < 20; ++trial) {
    // Seven columns of 6 rows: position halves c_k, orientation halves a_k; A dense, row-major.
    std::array<double, 36> a{};
    glm::dmat3 p(1e-4), q(0.0), r(1e-4);
    for (int k = 0; k < 7; ++k) {
      std::array<double, 6> j{};
      for (double& v : j) v = u(rng);
      for (int row = 0; row < 6; ++row) {
        for (int col = 0; col < 6; ++col) a[row * 6 + col] += j[row] * j[col];
      }
      const glm::dvec3 c(j[0], j[1], j[2]), o(j[3], j[4], j[5]);
      p += glm::outerProduct(c, c);
      q += glm::outerProduct(c, o);
      r += glm::outerProduct(o, o);
    }
    for (int row = 0; row < 6; ++row) a[row * 6 + row] += 1e-4;
    const glm::dvec3 bp(u(rng), u(rng), u(rng)), bo(u(rng), u(rng), u(rng));
    glm::dvec3 yp, yo;
    detail::solve_spd6(p, q, r, bp, bo, yp, yo);
    const std::array<double, 6> y{yp.x, yp.y, yp.z, yo.x, yo.y, yo.z};
    const std::array<double, 6> b{bp.x, bp.y, bp.z, bo.x, bo.y, bo.z};
    for (int row = 0; row < 6; ++row) {
      double sum = 0.0;
      for (int col = 0; col < 6; ++col) sum += a[row * 6 + col] * y[col];
      CHECK(std::abs(sum - b[row]) < 1e-8);
    }
  }
}

TEST_CASE("orientation-aware IK in float agrees with double on statuses",
          "[cpu][ik][orientation]") {
  // The GPU mirrors detail::solve in float (shaders/ik_solve.glsl).
  const ChainModel chain = human_arm();
  const PoseTrajectories poses = reachable_pose_trajectories(chain, arm_base(), 29, 4, 240, 0.6);
  IkSettings settings;
  settings.orientation_weight = 0.3;
  const PoseRun reference = solve_all_poses(chain, settings, arm_base(), poses);
  std::size_t agree = 0, frames = 0;
  double largest_turn_gap = 0.0;
  const std::size_t n = chain.dofs.size();
  for (std::size_t c = 0; c < poses.positions.clips.size(); ++c) {
    std::array<float, kMaxChainDofs> q{};
    const std::vector<double> rest = rest_posture(chain);
    for (std::size_t k = 0; k < n; ++k) q[k] = float(rest[k]);
    std::array<detail::Vec3<float>, kMaxChainDofs> columns, joints, axes;
    detail::ClipState clip_state;
    for (std::size_t f = 0; f < poses.positions.clips[c].size(); ++f, ++frames) {
      const FrameSolve s = detail::solve<float>(
          chain, settings, arm_base(), poses.positions.clips[c][f], std::span(q.data(), n),
          f > 0 ? float(kFrameTime) : 0.0f, clip_state, columns.data(), joints.data(),
          &poses.orientations[c][f], axes.data());
      if (s.status == reference.run.status[frames]) ++agree;
      if (s.status == IkStatus::Converged && reference.run.status[frames] == IkStatus::Converged) {
        largest_turn_gap = std::max(
            largest_turn_gap, std::abs(s.orientation_error - reference.orientation_error[frames]));
      }
    }
  }
  std::printf(
      "orientation IK float vs double: statuses agree on %zu of %zu frames, converged "
      "orientation errors within %.3g rad\n",
      agree, frames, largest_turn_gap);
  CHECK(agree >= frames * 98 / 100);
  CHECK(largest_turn_gap <= 1e-3);
}
