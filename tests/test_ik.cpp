// The damped-least-squares IK solver of the CPU reference (DESIGN.md s.2).
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <random>
#include <vector>

#include <catch2/catch.hpp>
#include <glm/geometric.hpp>
#include <glm/gtc/matrix_transform.hpp>

#include "cpu/ik_solver.hpp"
#include "massreach/ik.hpp"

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

// The chain semantics spelled out with 4x4 matrices, independent of the solver's FK.
glm::dvec3 reference_effector(const ChainModel& chain, const glm::dmat4& base,
                              const std::vector<double>& q) {
  glm::dmat4 frame = base;
  for (std::size_t k = 0; k < q.size(); ++k) {
    glm::dvec3 axis(0.0);
    axis[chain.dofs[k].axis] = 1.0;
    frame = glm::rotate(glm::translate(frame, chain.dofs[k].offset), q[k], axis);
  }
  return glm::dvec3(frame * glm::dvec4(chain.effector_offset, 1.0));
}

// Clips of smooth random joint paths inside the limits, 120 Hz; their FK are the targets, so
// every target is reachable. Each joint swings within `amplitude` x its range about the middle.
struct Trajectories {
  std::vector<std::vector<glm::dvec3>> clips;
  double max_joint_step = 0.0;  // of the generating paths, radians per frame
};

Trajectories reachable_trajectories(const ChainModel& chain, const glm::dmat4& base,
                                    std::uint64_t seed, int clip_count, int frames,
                                    double amplitude) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> freq(0.05, 0.4);  // Hz
  std::uniform_real_distribution<double> phase(0.0, 2.0 * kPi);
  Trajectories out;
  for (int c = 0; c < clip_count; ++c) {
    struct Path {
      double f1, p1, f2, p2;
    };
    std::vector<Path> paths;
    for (std::size_t k = 0; k < chain.dofs.size(); ++k) {
      paths.push_back({freq(rng), phase(rng), freq(rng), phase(rng)});
    }
    std::vector<glm::dvec3> clip;
    std::vector<double> q(chain.dofs.size()), previous;
    for (int f = 0; f < frames; ++f) {
      const double t = f / 120.0;
      for (std::size_t k = 0; k < q.size(); ++k) {
        const ChainDof& d = chain.dofs[k];
        const Path& p = paths[k];
        const double wave =
            0.6 * std::sin(2 * kPi * p.f1 * t + p.p1) + 0.4 * std::sin(2 * kPi * p.f2 * t + p.p2);
        q[k] = 0.5 * (d.lower + d.upper) + 0.5 * amplitude * (d.upper - d.lower) * wave;
      }
      for (std::size_t k = 0; f > 0 && k < q.size(); ++k) {
        out.max_joint_step = std::max(out.max_joint_step, std::abs(q[k] - previous[k]));
      }
      previous = q;
      clip.push_back(effector_position(chain, base, q));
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

// Solves every clip in order, each frame warm-started from the previous one, the first from rest.
Run solve_all(const ChainModel& chain, const IkSettings& settings, const glm::dmat4& base,
              const Trajectories& trajectories) {
  Run run;
  IkWorkspace ws;
  for (const auto& clip : trajectories.clips) {
    std::vector<double> q;
    for (const ChainDof& d : chain.dofs) q.push_back(d.rest);
    for (const glm::dvec3& target : clip) {
      const FrameSolve s = solve_frame(chain, settings, base, target, q, ws);
      run.q.insert(run.q.end(), q.begin(), q.end());
      run.error.push_back(s.error);
      run.status.push_back(s.status);
      run.iterations.push_back(s.iterations);
    }
  }
  return run;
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
  std::printf(
      "%s: %zu frames, %.5f within 1e-4 m, %.3f iterations/frame, max joint step %.4f rad/frame "
      "(input paths %.4f); converged %zu, iteration-cap %zu, unreachable %zu, limit-bound %zu\n",
      name, frame, out.within, out.iterations, out.max_joint_step, trajectories.max_joint_step,
      out.statuses[0], out.statuses[1], out.statuses[2], out.statuses[3]);
  return out;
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
  CHECK(s.limits_held);
  // No flips: the solution (another posture, the arm being redundant) moves at most twice as fast
  // as the joint paths that made the targets.
  CHECK(s.max_joint_step <= 2.0 * trajectories.max_joint_step);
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
  CHECK(s.limits_held);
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
  CHECK(s.limits_held);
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
    for (const glm::dvec3& target : clip) {
      const FrameSolve s = detail::solve<float>(chain, settings, base, target, std::span(q),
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
