// massreach against the IK library people use in a loop today, Orocos KDL, on the same arm and the
// same targets. Prints JSON.
//
//   bench_peers [--clips N,N,...] [--repeats R] [--jobs friendly,hard] [--ik-repairs N]
//
// The arm is the built-in human's 7-DOF right arm (RightArm -> RightHand_end, default limits);
// the jobs are bench_ik's, N clips each: the built-in demonstrations (smooth minimum-jerk reaches,
// 120 Hz) replayed object-hand against N/3 random objects within the arm's reach ("friendly"), and
// object-shoulder against N/3 objects spread within 0.6 m of the shoulder ("hard": many frames out
// of reach or blocked by the limits). Each clip's frames are solved in order, each warm-started
// from the previous frame's solution and the first from the rest posture. Solvers:
//   vulkan, cpu-1-thread, cpu-all-threads: massreach's full solver (limits, velocity bound,
//     null-space pull, restarts, statuses, and repairs: --ik-repairs, default retarget's), on its
//     Vulkan device and on the double-precision CPU reference; --ik-repairs 0 leaves the
//     per-frame solve that the KDL solvers do, repairs being a clip planner they have not;
//   kdl-lma-*: KDL's ChainIkSolverPos_LMA, position only (task weights 1,1,1,0,0,0); KDL's LMA
//     has no joint limits;
//   kdl-nr-jl-*: KDL's ChainIkSolverPos_NR_JL with massreach's joint limits, position only: its
//     FK reports the orientation as identity, as the goal's, so the twist it drives to zero is the
//     position error (NR_JL checks each component against eps), and its velocity step is the
//     pseudo-inverse of the Jacobian's position rows (PositionOnlyPinv).
// Neither KDL solver has a velocity bound or restarts. Every solver gets the same targets,
// tolerance and iteration cap (massreach's settings); KDL runs on one thread and on all (one
// solver per thread, clips split evenly). The KDL chain is built from massreach's ChainModel
// (offsets, axes) and its FK is checked against massreach's before timing.
//
// Accuracy is measured the same way for all: |FK(q) - target| in double with massreach's FK, q the
// solver's joint values (float for Vulkan). "Reachable" frames have the target within the chain's
// aim radius (0.9999 x reach from the first joint, as IkStatus defines it); "limits-reachable"
// ones a posture inside the joint limits puts within 1 mm (limits_reachable). A frame converged
// when the solver says so: massreach's IkStatus::Converged, KDL's E_NOERROR. Where the repairs ran,
// Vulkan's row carries `repairs` (bench::repairs_json), as in bench_ik.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <random>
#include <span>
#include <sstream>
#include <string>
#include <vector>

#include <Eigen/SVD>
#include <glm/gtc/matrix_inverse.hpp>
#include <kdl/chain.hpp>
#include <kdl/chainfksolverpos_recursive.hpp>
#include <kdl/chainiksolverpos_lma.hpp>
#include <kdl/chainiksolverpos_nr_jl.hpp>
#include <kdl/chainjnttojacsolver.hpp>
#include <nlohmann/json.hpp>

#include "bench_common.hpp"
#include "cpu/ik_solver.hpp"
#include "massreach/defaults.hpp"
#include "massreach/frames.hpp"

using namespace massreach;
using Clock = std::chrono::steady_clock;

namespace {

// Segment 0 moves to the first DOF (its offset); segment k rotates DOF k, then moves to DOF k+1
// (or, for the last, to the effector): KDL's joint-then-tip order is massreach's
// offset-then-rotate order shifted by one.
KDL::Chain kdl_chain(const ChainModel& chain) {
  const auto vec = [](const glm::dvec3& v) { return KDL::Vector(v.x, v.y, v.z); };
  KDL::Chain k;
  k.addSegment(KDL::Segment(KDL::Joint(KDL::Joint::None), KDL::Frame(vec(chain.dofs[0].offset))));
  const KDL::Joint::JointType axes[3] = {KDL::Joint::RotX, KDL::Joint::RotY, KDL::Joint::RotZ};
  for (std::size_t i = 0; i < chain.dofs.size(); ++i) {
    const glm::dvec3 next =
        i + 1 < chain.dofs.size() ? chain.dofs[i + 1].offset : chain.effector_offset;
    k.addSegment(KDL::Segment(KDL::Joint(axes[chain.dofs[i].axis]), KDL::Frame(vec(next))));
  }
  return k;
}

// The largest |KDL FK - massreach FK| over the rest posture, both limits and random postures.
double fk_disagreement(const ChainModel& chain, const KDL::Chain& k) {
  KDL::ChainFkSolverPos_recursive fk(k);
  std::mt19937_64 rng(5);
  const std::size_t n = chain.dofs.size();
  double worst = 0.0;
  for (int trial = 0; trial < 12; ++trial) {
    std::vector<double> q = rest_posture(chain);
    for (std::size_t i = 0; i < n; ++i) {
      const ChainDof& d = chain.dofs[i];
      if (trial == 1) q[i] = d.lower;
      if (trial == 2) q[i] = d.upper;
      if (trial > 2) q[i] = std::uniform_real_distribution<double>(d.lower, d.upper)(rng);
    }
    KDL::JntArray kq(static_cast<unsigned>(n));
    for (std::size_t i = 0; i < n; ++i) kq(static_cast<unsigned>(i)) = q[i];
    KDL::Frame tip;
    if (fk.JntToCart(kq, tip) < 0) throw Error("KDL FK failed");
    const glm::dvec3 ours = effector_position(chain, glm::dmat4(1.0), q);
    worst = std::max(worst, glm::length(ours - glm::dvec3(tip.p.x(), tip.p.y(), tip.p.z())));
  }
  return worst;
}

// KDL's recursive FK with the orientation dropped: NR_JL then sees position error only.
class PositionOnlyFk final : public KDL::ChainFkSolverPos {
 public:
  explicit PositionOnlyFk(const KDL::Chain& chain) : fk_(chain) {}
  int JntToCart(const KDL::JntArray& q, KDL::Frame& out, int segment = -1) override {
    const int result = fk_.JntToCart(q, out, segment);
    out.M = KDL::Rotation::Identity();
    return result;
  }
  int JntToCart(const KDL::JntArray& q, std::vector<KDL::Frame>& out, int segment = -1) override {
    return fk_.JntToCart(q, out, segment);
  }
  void updateInternalDataStructures() override { fk_.updateInternalDataStructures(); }

 private:
  KDL::ChainFkSolverPos_recursive fk_;
};

// NR_JL's velocity step for a position goal: the minimum-norm least-squares solution of
// J_position qdot = v (KDL's Jacobian, Eigen's SVD with KDL's pinv threshold 1e-5). KDL's own
// ChainIkSolverVel_wdls with zero rotation weights gave non-finite joints on this job, and its
// pinv would hold the orientation fixed.
class PositionOnlyPinv final : public KDL::ChainIkSolverVel {
 public:
  explicit PositionOnlyPinv(const KDL::Chain& chain)
      : jacobian_solver_(chain), jacobian_(chain.getNrOfJoints()) {}
  int CartToJnt(const KDL::JntArray& q, const KDL::Twist& v, KDL::JntArray& qdot) override {
    if (jacobian_solver_.JntToJac(q, jacobian_) < 0) return E_UNDEFINED;
    Eigen::JacobiSVD<Eigen::MatrixXd> svd(jacobian_.data.topRows(3),
                                          Eigen::ComputeThinU | Eigen::ComputeThinV);
    svd.setThreshold(1e-5);
    qdot.data = svd.solve(Eigen::Vector3d(v.vel.x(), v.vel.y(), v.vel.z()));
    return E_NOERROR;
  }
  int CartToJnt(const KDL::JntArray&, const KDL::FrameVel&, KDL::JntArrayVel&) override {
    return E_NOT_IMPLEMENTED;
  }
  void updateInternalDataStructures() override { jacobian_solver_.updateInternalDataStructures(); }

 private:
  KDL::ChainJntToJacSolver jacobian_solver_;
  KDL::Jacobian jacobian_;
};

// Every frame's target in its clip's chain base frame, and whether it is within the aim radius.
struct Targets {
  std::vector<glm::dvec3> local;  // per point, in the chain's parent frame
  std::vector<std::uint8_t> reachable;
};

Targets make_targets(const JobPlan& plan) {
  const RetargetPlan& rp = plan.retarget;
  const ChainModel& chain = plan.ik->chain;
  const double aim = 0.9999 * chain_reach(chain);
  Targets t;
  for (std::uint64_t c = 0; c < rp.clip_count(); ++c) {
    const std::uint64_t target = rp.target_of(c);
    const glm::dmat4 to_base = glm::affineInverse(plan.ik->target_base[target]);
    const std::uint64_t first = rp.demo_first_point[rp.demo_of(c)];
    for (std::uint32_t f = 0; f < rp.clip_frames(c); ++f) {
      const glm::dvec3 w = decode(rp.target_frames[target], rp.local_points[first + f]);
      const glm::dvec3 l = glm::dvec3(to_base * glm::dvec4(w, 1.0));
      t.local.push_back(l);
      t.reachable.push_back(glm::length(l - chain.dofs[0].offset) <= aim ? 1 : 0);
    }
  }
  return t;
}

// One solver's joints judged frame by frame. The accuracy figures wait until every solver has run:
// which frames the joint limits let any posture reach (limits_reachable) is known only then.
struct FrameResults {
  std::vector<double> error;                // |FK(q) - target|, metres; infinite for non-finite q
  std::vector<std::uint8_t> within_limits;  // q inside the joint limits
  std::vector<std::uint8_t> converged;      // the solver says so

  void add(const ChainModel& chain, const glm::dvec3& target, std::span<const double> q,
           bool is_converged) {
    const double e = glm::length(effector_position(chain, glm::dmat4(1.0), q) - target);
    error.push_back(std::isfinite(e) ? e : HUGE_VAL);
    // Float joints clamped to the float-rounded limits lie up to about 1e-7 rad outside them.
    constexpr double slack = 1e-6;
    bool inside = true;
    for (std::size_t k = 0; k < chain.dofs.size(); ++k) {
      inside = inside && q[k] >= chain.dofs[k].lower - slack && q[k] <= chain.dofs[k].upper + slack;
    }
    within_limits.push_back(inside ? 1 : 0);
    converged.push_back(is_converged ? 1 : 0);
  }
};

// Accuracy of one solver's joints over the whole job, over all frames, the reachable ones (within
// the aim radius) and the limits-reachable ones (limits_reachable).
struct Accuracy {
  std::uint64_t frames = 0, reachable = 0, limits_reachable = 0;
  std::uint64_t within_1mm = 0, within_01mm = 0, converged = 0, within_limits = 0;  // all frames
  std::uint64_t reachable_within_1mm = 0, reachable_within_01mm = 0, reachable_converged = 0;
  std::uint64_t limits_reachable_within_1mm = 0, limits_reachable_within_01mm = 0;
  double max_error = 0.0, max_reachable_error = 0.0;

  Accuracy(const FrameResults& r, const Targets& t, const std::vector<std::uint8_t>& in_limits) {
    for (std::size_t p = 0; p < r.error.size(); ++p) {
      const double error = r.error[p];
      ++frames;
      within_1mm += error <= 1e-3;
      within_01mm += error <= 1e-4;
      converged += r.converged[p];
      within_limits += r.within_limits[p];
      max_error = std::max(max_error, error);
      if (!t.reachable[p]) continue;
      ++reachable;
      reachable_within_1mm += error <= 1e-3;
      reachable_within_01mm += error <= 1e-4;
      reachable_converged += r.converged[p];
      max_reachable_error = std::max(max_reachable_error, error);
      if (!in_limits[p]) continue;
      ++limits_reachable;
      limits_reachable_within_1mm += error <= 1e-3;
      limits_reachable_within_01mm += error <= 1e-4;
    }
  }
  nlohmann::json json() const {
    const auto frac = [](std::uint64_t a, std::uint64_t b) {
      return b ? double(a) / double(b) : 0.0;
    };
    return {{"fraction_within_1mm", frac(within_1mm, frames)},
            {"fraction_within_0.1mm", frac(within_01mm, frames)},
            {"fraction_converged", frac(converged, frames)},
            {"fraction_within_limits", frac(within_limits, frames)},
            {"max_error_m", max_error},
            {"reachable_frames", reachable},
            {"reachable_fraction_within_1mm", frac(reachable_within_1mm, reachable)},
            {"reachable_fraction_within_0.1mm", frac(reachable_within_01mm, reachable)},
            {"reachable_fraction_converged", frac(reachable_converged, reachable)},
            {"reachable_max_error_m", max_reachable_error},
            {"limits_reachable_fraction_within_1mm",
             frac(limits_reachable_within_1mm, limits_reachable)},
            {"limits_reachable_fraction_within_0.1mm",
             frac(limits_reachable_within_01mm, limits_reachable)}};
  }
};

// The search for postures within the limits that reach a frame no solver reached
// (limits_reachable).
constexpr int kSearchStarts = 32;
constexpr std::uint32_t kSearchIterations = 128;

struct LimitsReachable {
  std::vector<std::uint8_t> frames;  // 1: some posture within the joint limits is within 1 mm
  std::uint64_t searched = 0, found = 0;
  // The search's recall where the answer is known: of a sample of the frames some solver reached
  // inside the limits, how many the search finds on its own.
  std::uint64_t witnessed_sampled = 0, witnessed_found = 0;
};

// Whether any of kSearchStarts random postures in the box, each descended by massreach's solver in
// double (limits only, no velocity bound, no restarts, up to kSearchIterations iterations), ends
// within 1 mm of `target`. The postures are drawn from a generator seeded by `seed`.
bool search_within_limits(const ChainModel& chain, const IkSettings& settings,
                          const glm::dvec3& target, std::uint64_t seed, IkWorkspace& ws) {
  std::mt19937_64 rng(seed);
  std::array<double, kMaxChainDofs> q{};
  const std::span<double> pose(q.data(), chain.dofs.size());
  for (int start = 0; start < kSearchStarts; ++start) {
    for (std::size_t k = 0; k < pose.size(); ++k) {
      pose[k] =
          std::uniform_real_distribution<double>(chain.dofs[k].lower, chain.dofs[k].upper)(rng);
    }
    detail::ClipState no_restarts;
    no_restarts.budget = 0;
    const FrameSolve s = detail::solve<double>(chain, settings, glm::dmat4(1.0), target, pose, 0.0,
                                               no_restarts, ws.columns.data(), ws.joints.data());
    if (s.error <= 1e-3) return true;
  }
  return false;
}

// The frames within reach that some posture inside the joint limits puts within 1 mm of the
// target: those that any solver's joints inside the limits did, and of the others those that
// search_within_limits finds, seeded by the frame's index (so every thread count finds the same).
// A lower bound: a frame the search misses counts as beyond the limits.
LimitsReachable limits_reachable(const JobPlan& plan, const Targets& t,
                                 const std::vector<const FrameResults*>& runs, unsigned threads) {
  constexpr std::uint64_t kRecallSample = 4096;
  LimitsReachable out;
  // The frames within reach that no solver reached inside the limits, and those that some did.
  std::vector<std::uint64_t> unseen, witnessed;
  out.frames.assign(t.local.size(), 0);
  for (std::size_t p = 0; p < t.local.size(); ++p) {
    if (!t.reachable[p]) continue;
    for (const FrameResults* r : runs) {
      if (r->within_limits[p] && r->error[p] <= 1e-3) out.frames[p] = 1;
    }
    (out.frames[p] ? witnessed : unseen).push_back(p);
  }
  std::vector<std::uint64_t> sample;
  const std::uint64_t stride = witnessed.size() / kRecallSample + 1;
  for (std::uint64_t i = 0; i < witnessed.size(); i += stride) sample.push_back(witnessed[i]);
  IkSettings settings = plan.ik->settings;
  settings.max_iterations = kSearchIterations;
  const auto search = [&](const std::vector<std::uint64_t>& frames) {
    std::vector<std::uint8_t> found(frames.size(), 0);
    parallel_for(frames.size(), threads, [&](std::uint64_t begin, std::uint64_t end) {
      IkWorkspace ws;
      for (std::uint64_t i = begin; i < end; ++i) {
        found[i] =
            search_within_limits(plan.ik->chain, settings, t.local[frames[i]], frames[i], ws);
      }
    });
    return found;
  };
  const std::vector<std::uint8_t> found = search(unseen);
  for (std::size_t i = 0; i < unseen.size(); ++i) out.frames[unseen[i]] = found[i];
  out.searched = unseen.size();
  out.found = std::count(found.begin(), found.end(), 1);
  const std::vector<std::uint8_t> recalled = search(sample);
  out.witnessed_sampled = sample.size();
  out.witnessed_found = std::count(recalled.begin(), recalled.end(), 1);
  return out;
}

struct SolverRun {
  double seconds = 0.0;
  double cpu_seconds = 0.0;  // the whole process, all threads (bench::process_cpu_seconds)
  double kernel_iterations_per_frame = 0.0;  // Vulkan's IK kernel's own (bench::Timing)
  nlohmann::json repairs;                    // Vulkan's (bench::repairs_json), null elsewhere
  FrameResults results;
};

// A massreach backend over the whole job (bench::time_job: median of `repeats` after a warm-up).
SolverRun run_massreach(Backend& backend, const JobPlan& plan, const Targets& t, int repeats) {
  const std::size_t dofs = plan.ik->chain.dofs.size();
  std::vector<double> q(dofs);
  SolverRun run;
  std::uint64_t point = 0;
  const bench::Timing timing = bench::time_job(backend, plan, repeats, [&](const ChunkResult& r) {
    for (std::size_t i = 0; i < r.ik_error.size(); ++i, ++point) {
      for (std::size_t k = 0; k < dofs; ++k) q[k] = r.joints[i * dofs + k];
      run.results.add(plan.ik->chain, t.local[point], q,
                      r.ik_status[i] == static_cast<std::uint8_t>(IkStatus::Converged));
    }
  });
  run.seconds = timing.wall;
  run.cpu_seconds = timing.cpu;
  run.kernel_iterations_per_frame = timing.kernel_iterations_per_frame;
  run.repairs = bench::repairs_json(timing, plan.retarget.point_count());
  return run;
}

enum class KdlSolver { Lma, NrJl };

// KDL over the whole job on `threads` threads, one solver per thread, clips split evenly; errors
// are measured after timing.
SolverRun run_kdl(KdlSolver which, const JobPlan& plan, const Targets& t, unsigned threads) {
  const ChainModel& chain = plan.ik->chain;
  const IkSettings& settings = plan.ik->settings;
  const RetargetPlan& rp = plan.retarget;
  const KDL::Chain k = kdl_chain(chain);
  const unsigned n = static_cast<unsigned>(chain.dofs.size());
  std::vector<double> joints(rp.point_count() * n);
  std::vector<std::uint8_t> converged(rp.point_count());
  const std::vector<double> rest = rest_posture(chain);
  const auto start = Clock::now();
  const double cpu_start = bench::process_cpu_seconds();
  parallel_for(rp.clip_count(), threads, [&](std::uint64_t begin, std::uint64_t end) {
    KDL::JntArray lower(n), upper(n), q(n), out(n);
    for (unsigned i = 0; i < n; ++i) {
      lower(i) = chain.dofs[i].lower;
      upper(i) = chain.dofs[i].upper;
    }
    Eigen::Matrix<double, 6, 1> weights;
    weights << 1, 1, 1, 0, 0, 0;
    KDL::ChainIkSolverPos_LMA lma(k, weights, settings.tolerance,
                                  static_cast<int>(settings.max_iterations));
    PositionOnlyFk fk(k);
    PositionOnlyPinv velocity(k);
    KDL::ChainIkSolverPos_NR_JL nr_jl(k, lower, upper, fk, velocity, settings.max_iterations,
                                      settings.tolerance);
    KDL::ChainIkSolverPos& solver =
        which == KdlSolver::Lma ? static_cast<KDL::ChainIkSolverPos&>(lma) : nr_jl;
    for (std::uint64_t c = begin; c < end; ++c) {
      for (unsigned i = 0; i < n; ++i) q(i) = std::clamp(rest[i], lower(i), upper(i));
      const std::uint64_t first = rp.clip_first_point(c);
      for (std::uint32_t f = 0; f < rp.clip_frames(c); ++f) {
        const glm::dvec3& goal = t.local[first + f];
        // A failure code (iteration cap, small gradient) still leaves its best q in `out`.
        const int code = solver.CartToJnt(q, KDL::Frame(KDL::Vector(goal.x, goal.y, goal.z)), out);
        converged[first + f] = code == KDL::SolverI::E_NOERROR ? 1 : 0;
        q = out;
        for (unsigned i = 0; i < n; ++i) joints[(first + f) * n + i] = q(i);
      }
    }
  });
  SolverRun run;
  run.seconds = std::chrono::duration<double>(Clock::now() - start).count();
  run.cpu_seconds = bench::process_cpu_seconds() - cpu_start;
  for (std::uint64_t p = 0; p < rp.point_count(); ++p) {
    run.results.add(chain, t.local[p], std::span<const double>(&joints[p * n], n),
                    converged[p] != 0);
  }
  return run;
}

// A job of bench_ik's, planned for a number of targets (each replayed by every built-in demo).
struct PeerJob {
  std::string name;
  std::string description;
  JobPlan (*plan)(std::uint64_t targets);
};

const std::vector<PeerJob>& peer_jobs() {
  static const std::vector<PeerJob> jobs = {
      {"friendly",
       "object-hand, objects within reach in front of the right shoulder (random_reach_plan)",
       [](std::uint64_t targets) { return random_reach_plan(targets, 0, 11); }},
      {"hard",
       "object-shoulder, objects spread within 0.6 m of the right shoulder (spread_reach_plan)",
       [](std::uint64_t targets) {
         return spread_reach_plan(targets, FrameKind::ObjectShoulder, 0.6, 11);
       }}};
  return jobs;
}

// Every solver on one plan: the row of one batch size, or an error when KDL's arm is not
// massreach's.
nlohmann::json run_job(const JobPlan& plan, const std::vector<bench::NamedBackend>& backends,
                       const bench::Limits& limits, int repeats, unsigned threads) {
  const std::uint64_t frames = plan.retarget.point_count();
  const double disagreement = fk_disagreement(plan.ik->chain, kdl_chain(plan.ik->chain));
  if (disagreement > 1e-12) {
    std::string message = "KDL's FK differs from massreach's by ";
    message += std::to_string(disagreement);
    message += " m: not the same arm";
    throw Error(message);
  }
  const Targets targets = make_targets(plan);
  const double iterations = bench::reference_iterations_per_frame(plan);
  nlohmann::json row = {
      {"clips", plan.retarget.clip_count()},
      {"frames", frames},
      {"reachable_frames", std::count(targets.reachable.begin(), targets.reachable.end(), 1)},
      {"dofs", plan.ik->chain.dofs.size()},
      {"tolerance_m", plan.ik->settings.tolerance},
      {"max_iterations", plan.ik->settings.max_iterations},
      {"kdl_fk_max_difference_m", disagreement},
      {"reference_iterations_per_frame", iterations}};
  std::vector<std::pair<std::string, FrameResults>> results;
  const auto record = [&](const std::string& name, SolverRun run) {
    const double rate = double(frames) / run.seconds;
    row["solvers"][name] = {{"seconds", run.seconds},
                            {"frame_solves_per_s", rate},
                            {"cpu_seconds", run.cpu_seconds},
                            {"frame_solves_per_cpu_s", double(frames) / run.cpu_seconds}};
    if (!run.repairs.is_null()) row["solvers"][name]["repairs"] = std::move(run.repairs);
    results.emplace_back(name, std::move(run.results));
  };
  for (const bench::NamedBackend& e : backends) {
    SolverRun run = run_massreach(*e.backend, plan, targets, repeats);
    const double kernel_iterations = run.kernel_iterations_per_frame;
    record(e.name, std::move(run));
    // The FLOP count is massreach's kernel's.
    nlohmann::json& solver = row["solvers"][e.name];
    solver.update(bench::ik_limit(limits, solver["frame_solves_per_s"].get<double>(),
                                  solver["frame_solves_per_cpu_s"].get<double>(), kernel_iterations,
                                  iterations, plan.ik->chain));
    if (kernel_iterations > 0.0) solver["kernel_iterations_per_frame"] = kernel_iterations;
  }
  record("kdl-lma-1-thread", run_kdl(KdlSolver::Lma, plan, targets, 1));
  record("kdl-lma-all-threads", run_kdl(KdlSolver::Lma, plan, targets, threads));
  record("kdl-nr-jl-1-thread", run_kdl(KdlSolver::NrJl, plan, targets, 1));
  record("kdl-nr-jl-all-threads", run_kdl(KdlSolver::NrJl, plan, targets, threads));
  std::vector<const FrameResults*> runs;
  for (const auto& [name, r] : results) runs.push_back(&r);
  const LimitsReachable in_limits = limits_reachable(plan, targets, runs, threads);
  row["limits_reachable_frames"] = std::count(in_limits.frames.begin(), in_limits.frames.end(), 1);
  row["limits_reachable_search"] = {{"starts", kSearchStarts},
                                    {"max_iterations", kSearchIterations},
                                    {"frames_searched", in_limits.searched},
                                    {"frames_found", in_limits.found},
                                    {"witnessed_frames_sampled", in_limits.witnessed_sampled},
                                    {"witnessed_frames_found", in_limits.witnessed_found}};
  for (const auto& [name, r] : results) {
    row["solvers"][name].update(Accuracy(r, targets, in_limits.frames).json());
  }
  const nlohmann::json& kdl_one = row["solvers"]["kdl-lma-1-thread"];
  const double kdl_wall = kdl_one["frame_solves_per_s"].get<double>();
  const double kdl_cpu = kdl_one["frame_solves_per_cpu_s"].get<double>();
  for (auto& [name, solver] : row["solvers"].items()) {
    solver["ratio_to_kdl_lma_1_thread"] = solver["frame_solves_per_s"].get<double>() / kdl_wall;
    solver["cpu_time_ratio_to_kdl_lma_1_thread"] =
        solver["frame_solves_per_cpu_s"].get<double>() / kdl_cpu;
  }
  return row;
}

}  // namespace

int main(int argc, char** argv) {
  std::vector<std::uint64_t> sizes;
  std::vector<const PeerJob*> jobs;
  int repeats = 0;
  std::uint32_t repairs = 0;
  try {
    const bench::Options options(argc, argv, "bench_peers",
                                 {"--clips", "--repeats", "--jobs", "--ik-repairs"});
    sizes = options.counts("--clips", {30, 300, 3000});
    repeats = options.repeats();
    repairs = options.ik_repairs();
    for (const std::string& name : options.list("--jobs")) {
      const auto found = std::find_if(peer_jobs().begin(), peer_jobs().end(),
                                      [&](const PeerJob& j) { return j.name == name; });
      if (found == peer_jobs().end())
        throw InputError("--jobs", name, "unknown job (friendly, hard)");
      jobs.push_back(&*found);
    }
  } catch (const InputError& e) {
    std::fprintf(stderr, "%s\n", e.what());
    return 2;
  }
  if (jobs.empty()) {
    for (const PeerJob& j : peer_jobs()) jobs.push_back(&j);
  }
  const unsigned threads = resolve_thread_count(0);
  const bench::Limits limits = bench::measure_limits();
  nlohmann::json report = {{"benchmark", "ik peers"},
                           {"chain", "built-in human RightArm:RightHand_end"},
                           {"limits", bench::to_json(limits)},
                           {"threads", threads},
                           {"repeats", repeats},
                           {"repairs", repairs}};
  const std::vector<bench::NamedBackend> backends = bench::benchmark_backends(report, /*ik=*/true);
  for (const PeerJob* job : jobs) {
    nlohmann::json& out = report["jobs"][job->name];
    out["description"] = job->description;
    for (const std::uint64_t wanted : sizes) {
      JobPlan plan = job->plan(std::max<std::uint64_t>(1, wanted / default_demos().demos.size()));
      plan.ik->settings.repairs = repairs;
      try {
        out["sizes"].push_back(run_job(plan, backends, limits, repeats, threads));
      } catch (const Error& e) {
        std::fprintf(stderr, "bench_peers: %s\n", e.what());
        return 1;
      }
      std::fprintf(stderr, "%s: %llu clips done\n", job->name.c_str(),
                   static_cast<unsigned long long>(plan.retarget.clip_count()));
    }
  }
  std::printf("%s\n", report.dump(2).c_str());
  return 0;
}
