// IK on the Vulkan backend (float, shaders/ik.comp) against the CPU reference (double), on a job
// at scale. ctest runs these with MASSREACH_VALIDATION=1; a validation message fails the case.
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <functional>
#include <iostream>
#include <map>
#include <memory>
#include <numeric>
#include <span>
#include <string>
#include <vector>

#include <catch2/catch.hpp>

#include "cpu/ik_solver.hpp"
#include "massreach/backend.hpp"
#include "massreach/clip_order.hpp"
#include "massreach/defaults.hpp"
#include "massreach/engine.hpp"
#include "massreach/plan.hpp"
#include "massreach/vulkan.hpp"
#include "pose_job.hpp"
#include "support.hpp"
#include "vk/vulkan_backend.hpp"

using namespace massreach;

namespace {

// The whole job's IK outputs, gathered from its chunks.
struct IkOutputs {
  std::vector<float> hand;
  std::vector<float> joints;
  std::vector<float> error;
  std::vector<std::uint8_t> status;
  std::vector<float> orientation_error;  // orientation-aware jobs only
  std::uint64_t chunks = 0;
  RepairProfile repairs;  // every chunk's (VulkanBackend::last_repair_profile)
};

IkOutputs run_all(Backend& backend, const JobPlan& plan) {
  IkOutputs out;
  for (const ClipRange& range : plan_chunks(plan.retarget, backend.max_chunk_points(plan))) {
    const ChunkResult r = backend.run(plan, range);
    out.hand.insert(out.hand.end(), r.hand.begin(), r.hand.end());
    out.joints.insert(out.joints.end(), r.joints.begin(), r.joints.end());
    out.error.insert(out.error.end(), r.ik_error.begin(), r.ik_error.end());
    out.status.insert(out.status.end(), r.ik_status.begin(), r.ik_status.end());
    out.orientation_error.insert(out.orientation_error.end(), r.ik_orientation_error.begin(),
                                 r.ik_orientation_error.end());
    if (const auto* vulkan = dynamic_cast<const VulkanBackend*>(&backend)) {
      out.repairs += vulkan->last_repair_profile();
    }
    ++out.chunks;
  }
  return out;
}

// The GPU against the reference on what can be compared on every frame: effector positions where
// both converge, residuals where either does not (the GPU's error, recomputed in double from its
// joints, no worse than the reference's plus kResidualSlack), statuses everywhere (a rate).
// Orientation-aware jobs also compare the effector's orientation by --verify's rules.
constexpr double kPositionTolerance = 1e-4;     // metres, effector against effector
constexpr double kResidualSlack = 1e-4;         // metres
constexpr double kVelocitySlack = 1e-5;         // radians per frame: float rounding of the bound
constexpr double kOrientationTolerance = 2e-3;  // radians, effector against effector
constexpr double kOrientationSlack = 1e-3;      // radians
// metres: a frame's reported error (the kernel's FK, ik_sin_cos's turns, in float) against the
// same joints' effector in double
constexpr double kReportedErrorTolerance = 2e-6;

struct Agreement {
  std::uint64_t frames = 0, both_converged = 0, positions_apart = 0, residual_frames = 0,
                residuals_worse = 0, same_status = 0, outside_limits = 0, velocity_broken = 0;
  // Orientation-aware: frames whose reported orientation error is not the angle of its joints.
  std::uint64_t orientation_reported_wrong = 0;
  // Frames whose reported error is not its joints' by more than kReportedErrorTolerance.
  std::uint64_t error_reported_wrong = 0;
  double max_error_gap = 0.0;
  std::array<std::uint64_t, 4> reference_statuses{}, gpu_statuses{};
  double max_position = 0.0, max_turn = 0.0, worst_residual_excess = -INFINITY;

  double status_rate() const { return double(same_status) / double(frames); }
};

// Frame by frame: the reference solves each frame from the GPU's previous one (solve_clip's
// `follow`, as --verify does), so a float/double fork on one frame stays on that frame; and, as
// --verify also does for a repair's backward pass, from the GPU's next one.
Agreement compare_with_reference(const JobPlan& plan, const IkOutputs& gpu) {
  const RetargetPlan& rp = plan.retarget;
  const ChainModel& chain = plan.ik->chain;
  const std::size_t dofs = chain.dofs.size();
  IkWorkspace ws;
  ClipReference ref;
  Agreement a;
  const bool oriented = plan.ik->settings.orientation_weight > 0.0;
  std::vector<double> q(dofs), followed, from_next;
  std::vector<FrameSolve> solves, solves_from_next;
  std::vector<glm::dquat> orientations;
  for (std::uint64_t c = 0; c < rp.clip_count(); ++c) {
    reference_clip(plan, c, ws, ref);
    if (oriented) clip_orientations(rp, c, orientations);
    const glm::dmat4& base = plan.ik->target_base[rp.target_of(c)];
    const double frame_time = rp.demo_frame_time[rp.demo_of(c)];
    const std::uint64_t first = rp.clip_first_point(c);
    const auto clip_joints = std::span(gpu.joints).subspan(first * dofs, ref.joints.size());
    followed.assign(clip_joints.begin(), clip_joints.end());
    solves.resize(ref.hand.size());
    solve_clip(chain, plan.ik->settings, base, ref.hand, frame_time, rest_posture(chain),
               ref.joints, solves, ws, followed, ClipStart::Rest, orientations);
    for (std::size_t f = 0; f < solves.size(); ++f) {
      ref.ik_status[f] = solves[f].status;
      ref.ik_error[f] = solves[f].error;
    }
    from_next.resize(ref.joints.size());
    solves_from_next.resize(ref.hand.size());
    solve_clip_following_next(chain, plan.ik->settings, base, ref.hand, frame_time, from_next,
                              solves_from_next, ws, followed, orientations);
    for (std::uint32_t f = 0; f < rp.clip_frames(c); ++f, ++a.frames) {
      const std::uint64_t p = first + f;
      bool outside = false, too_fast = false;
      for (std::size_t k = 0; k < dofs; ++k) {
        const float v = gpu.joints[p * dofs + k];
        q[k] = v;
        // The GPU clamps to the limits as floats.
        outside = outside || !(v >= float(chain.dofs[k].lower) && v <= float(chain.dofs[k].upper));
        if (f > 0) {
          const double step = std::abs(double(v) - double(gpu.joints[(p - 1) * dofs + k]));
          too_fast = too_fast || step > chain.dofs[k].max_velocity * frame_time + kVelocitySlack;
        }
      }
      a.outside_limits += outside;
      a.velocity_broken += too_fast;
      const glm::dvec3 effector = effector_position(chain, base, q);
      const double error_gap = std::abs(double(gpu.error[p]) - glm::length(effector - ref.hand[f]));
      a.max_error_gap = std::isnan(error_gap) ? INFINITY : std::max(a.max_error_gap, error_gap);
      a.error_reported_wrong += !(error_gap <= kReportedErrorTolerance);
      const std::span<const double> ref_q(ref.joints.data() + f * dofs, dofs);
      // Orientation-aware: the angles to the target of the GPU's and the reference's effectors.
      double turn_gpu = 0.0, turn_ref = 0.0;
      if (oriented) {
        turn_gpu = rotation_angle(effector_rotation(chain, base, q), orientations[f]);
        turn_ref = std::max(
            rotation_angle(effector_rotation(chain, base, ref_q), orientations[f]),
            rotation_angle(
                effector_rotation(chain, base, std::span(from_next).subspan(f * dofs, dofs)),
                orientations[f]));
        a.orientation_reported_wrong +=
            !(std::abs(double(gpu.orientation_error[p]) - turn_gpu) <= 1e-4);
      }
      const IkStatus ref_status = ref.ik_status[f];
      const std::uint8_t gpu_status = gpu.status[p];
      ++a.reference_statuses[std::size_t(ref_status)];
      ++a.gpu_statuses[gpu_status & 3u];
      a.same_status += gpu_status == static_cast<std::uint8_t>(ref_status) ||
                       gpu_status == static_cast<std::uint8_t>(solves_from_next[f].status);
      if (ref_status == IkStatus::Converged && gpu_status == 0) {
        const double d = glm::length(effector - effector_position(chain, base, ref_q));
        const double turn = oriented ? rotation_angle(effector_rotation(chain, base, q),
                                                      effector_rotation(chain, base, ref_q))
                                     : 0.0;
        ++a.both_converged;
        a.max_position = std::isnan(d) ? INFINITY : std::max(a.max_position, d);
        a.max_turn = std::isnan(turn) ? INFINITY : std::max(a.max_turn, turn);
        a.positions_apart += !(d <= kPositionTolerance && turn <= kOrientationTolerance);
      } else {
        const double excess = glm::length(effector - ref.hand[f]) -
                              std::max(ref.ik_error[f], solves_from_next[f].error);
        ++a.residual_frames;
        a.worst_residual_excess = std::max(a.worst_residual_excess, excess);
        a.residuals_worse +=
            !(excess <= kResidualSlack && turn_gpu - turn_ref <= kOrientationSlack);
      }
    }
  }
  return a;
}

void print_agreement(const std::string& job, const std::string& device, const Agreement& a) {
  std::cout << "GPU vs CPU IK, " << job << " on " << device << ": " << a.frames << " frames; "
            << a.both_converged << " both converged, effector max " << a.max_position << " m and "
            << a.max_turn << " rad, " << a.positions_apart << " apart > " << kPositionTolerance
            << " m or " << kOrientationTolerance << " rad; " << a.residual_frames
            << " not both converged, GPU error - reference error worst " << a.worst_residual_excess
            << " m, " << a.residuals_worse << " worse by > " << kResidualSlack
            << " m; reported errors off their joints' by up to " << a.max_error_gap << " m, "
            << a.error_reported_wrong << " by > " << kReportedErrorTolerance
            << " m; statuses agree on " << 100.0 * a.status_rate()
            << "%; reference / GPU statuses converged " << a.reference_statuses[0] << " / "
            << a.gpu_statuses[0] << ", iteration cap " << a.reference_statuses[1] << " / "
            << a.gpu_statuses[1] << ", unreachable " << a.reference_statuses[2] << " / "
            << a.gpu_statuses[2] << ", limit-bound " << a.reference_statuses[3] << " / "
            << a.gpu_statuses[3] << "\n";
}

// The rules every GPU-vs-reference comparison holds: no effectors apart where both converge,
// every reported error (and orientation error) its joints', the joints inside the limits and the
// velocity bound; and on friendly jobs (every frame solvable) no residual worse than the
// reference's and 99.9% of the statuses the same, on hard ones --verify's rules (VerifyRules): 99%
// of the frames not both converged within the epsilon, 99% of the statuses.
enum class JobKind { Friendly, Hard };
void check_agreement(const Agreement& a, JobKind kind) {
  CHECK(a.positions_apart == 0);
  CHECK(a.error_reported_wrong == 0);
  CHECK(a.orientation_reported_wrong == 0);
  if (kind == JobKind::Friendly) {
    CHECK(a.residuals_worse == 0);
    CHECK(a.status_rate() >= 0.999);
  } else {
    CHECK(a.residuals_worse * 100 <= a.residual_frames);
    CHECK(a.status_rate() >= 0.99);
  }
  CHECK(a.outside_limits == 0);
  CHECK(a.velocity_broken == 0);
}

}  // namespace

TEST_CASE("GPU IK matches the CPU reference on 10^4 clips, within the limits, repeatably",
          "[gpu][ik]") {
  const std::uint64_t validation_start = vulkan_validation_messages();
  const JobPlan plan = random_reach_plan(3334, 60, 5);
  const RetargetPlan& rp = plan.retarget;
  REQUIRE(rp.clip_count() >= 10000);
  REQUIRE(rp.point_count() == rp.clip_count() * 60);
  const std::size_t dofs = plan.ik->chain.dofs.size();

  // A chunk cap that splits the job, so both output slots and chunk-relative offsets are used.
  VulkanOptions options;
  options.max_chunk_points = 150000;
  VulkanBackend backend(options);
  const IkOutputs gpu = run_all(backend, plan);
  CHECK(gpu.chunks >= 4);
  REQUIRE(gpu.joints.size() == rp.point_count() * dofs);
  REQUIRE(gpu.error.size() == rp.point_count());
  REQUIRE(gpu.status.size() == rp.point_count());

  const Agreement a = compare_with_reference(plan, gpu);
  print_agreement("friendly job", backend.device_name(), a);
  check_agreement(a, JobKind::Friendly);

  SECTION("a second run on the same device is bit-identical") {
    const IkOutputs again = run_all(backend, plan);
    CHECK(std::memcmp(again.joints.data(), gpu.joints.data(), gpu.joints.size() * sizeof(float)) ==
          0);
    CHECK(std::memcmp(again.error.data(), gpu.error.data(), gpu.error.size() * sizeof(float)) == 0);
    CHECK(again.status == gpu.status);
  }
  CHECK(vulkan_validation_messages() - validation_start == 0);
}

TEST_CASE("GPU IK against the CPU reference on hard jobs covers every status", "[gpu][ik]") {
  // Objects within 0.6 m of the shoulder, both frames: unreachable and limit-blocked frames beside
  // converged ones; float and double may end in different postures where they do not converge,
  // verified frame by frame.
  const std::uint64_t validation_start = vulkan_validation_messages();
  VulkanBackend backend{VulkanOptions{}};
  std::array<std::uint64_t, 4> seen{};
  // All plans stay alive: the backend keeps a job's inputs while the same plan object comes back.
  std::vector<JobPlan> plans;
  plans.reserve(4);
  const auto check_against_reference = [&](const JobPlan& plan, const std::string& label) {
    const Agreement a = compare_with_reference(plan, run_all(backend, plan));
    print_agreement(label, backend.device_name(), a);
    check_agreement(a, JobKind::Hard);
    for (std::size_t k = 0; k < 4; ++k) seen[k] += a.reference_statuses[k];
  };
  // The forward pass alone (repairs 0), every status at stake.
  for (const FrameKind kind : {FrameKind::ObjectShoulder, FrameKind::ObjectHand}) {
    JobPlan& forward = plans.emplace_back(spread_reach_plan(60, kind, 0.6, 31));
    forward.ik->settings.repairs = 0;
    check_against_reference(forward,
                            std::string(to_string(kind)) + ", 60 objects within 0.6 m, repairs 0");
  }
  // With the default repairs: their stretches solved on the GPU too, spliced on the host.
  JobPlan& repaired = plans.emplace_back(spread_reach_plan(60, FrameKind::ObjectShoulder, 0.6, 31));
  REQUIRE(repaired.ik->settings.repairs > 0);
  check_against_reference(repaired, "object-shoulder, 60 objects within 0.6 m, default repairs");
  // Few iterations leave frames at the cap: the fourth status, compared by the same rules.
  JobPlan& capped = plans.emplace_back(spread_reach_plan(20, FrameKind::ObjectShoulder, 0.6, 32));
  capped.ik->settings.max_iterations = 3;
  check_against_reference(capped, "object-shoulder, 3 iterations");
  CHECK(seen[std::size_t(IkStatus::IterationCap)] > 0);
  CHECK(seen[std::size_t(IkStatus::Converged)] > 0);
  CHECK(seen[std::size_t(IkStatus::Unreachable)] > 0);
  CHECK(seen[std::size_t(IkStatus::LimitBound)] > 0);
  CHECK(vulkan_validation_messages() - validation_start == 0);
}

TEST_CASE("GPU IK on chains of 2 to 15 DOFs matches the CPU reference on a hard job", "[gpu][ik]") {
  // ik.comp stores a row of 4n + 3 joints as a float, a 64-bit word and 16-byte blocks, any other
  // row as 64-bit words and a float left over, each in an order set by where the row starts:
  // chains of every DOF count modulo 4, the points of each starting at all four alignments. The
  // arm's object-shoulder job with its own targets: frames out of reach and held by the limits.
  const std::uint64_t validation_start = vulkan_validation_messages();
  VulkanBackend backend{VulkanOptions{}};
  std::vector<JobPlan> plans;  // alive while the backend may keep their inputs
  plans.reserve(6);
  for (const auto& [chain, dofs] :
       std::vector<std::pair<std::string, std::size_t>>{{"RightHand:RightHand_end", 2},
                                                        {"RightArm:RightForeArm", 3},
                                                        {"RightForeArm:RightHand_end", 4},
                                                        {"RightArm:RightHand", 5},
                                                        {"Chest:RightHand", 10},
                                                        {"Spine:RightHand_end", 15}}) {
    JobSpec spec;
    spec.ik = true;
    spec.chain = chain;
    JobPlan& plan = plans.emplace_back(spread_reach_plan(12, FrameKind::ObjectShoulder, 0.6, 43));
    plan.ik->chain = load_virtual_human(spec).chain;
    REQUIRE(plan.ik->chain.dofs.size() == dofs);
    const IkOutputs gpu = run_all(backend, plan);
    REQUIRE(gpu.joints.size() == plan.retarget.point_count() * dofs);
    const Agreement a = compare_with_reference(plan, gpu);
    print_agreement(chain + ", object-shoulder", backend.device_name(), a);
    check_agreement(a, JobKind::Hard);
  }
  CHECK(vulkan_validation_messages() - validation_start == 0);
}

// The iterations the IK kernel ran on a job (VulkanBackend::last_ik_iterations, every chunk's) and
// those of the same algorithm in float on the CPU (detail::solve<float>, each clip's frames in
// order from rest, as the kernel solves them; FrameSolve::iterations, every frame's). Without
// repairs: the CPU counts a repair's work only where it is kept.
std::pair<std::uint64_t, std::uint64_t> kernel_and_float_iterations(VulkanBackend& backend,
                                                                    const JobPlan& plan) {
  std::uint64_t kernel = 0, in_float = 0;
  for (const ClipRange& range : plan_chunks(plan.retarget, backend.max_chunk_points(plan))) {
    backend.run(plan, range);
    kernel += backend.last_ik_iterations();
  }
  const RetargetPlan& rp = plan.retarget;
  const ChainModel& chain = plan.ik->chain;
  const bool oriented = plan.ik->settings.orientation_weight > 0.0;
  std::array<glm::vec3, kMaxChainDofs> columns, joints, axes;
  std::vector<glm::dquat> orientations;
  for (std::uint64_t c = 0; c < rp.clip_count(); ++c) {
    if (oriented) clip_orientations(rp, c, orientations);
    const Frame& frame = rp.target_frames[rp.target_of(c)];
    const std::uint64_t first = rp.demo_first_point[rp.demo_of(c)];
    const float frame_time = static_cast<float>(rp.demo_frame_time[rp.demo_of(c)]);
    std::vector<float> q;
    for (const ChainDof& d : chain.dofs) q.push_back(static_cast<float>(d.rest));
    detail::ClipState clip_state;
    for (std::uint32_t f = 0; f < rp.clip_frames(c); ++f) {
      in_float +=
          detail::solve<float>(chain, plan.ik->settings, plan.ik->target_base[rp.target_of(c)],
                               decode(frame, rp.local_points[first + f]), std::span(q),
                               f > 0 ? frame_time : 0.0f, clip_state, columns.data(), joints.data(),
                               oriented ? &orientations[f] : nullptr, axes.data())
              .iterations;
    }
  }
  return {kernel, in_float};
}

TEST_CASE("The IK kernel runs the iterations of the solver in float on hard jobs", "[gpu][ik]") {
  // The kernel counts its descents' iterations as the reference does, every start's. Where float
  // and double part the counts do too (orientation-aware, float's descents end about a quarter
  // sooner: its rounding floor stops a creeping one), so the count to match is the same algorithm
  // run in float on the CPU. Either rule that ends a descent early (a restart that stops making
  // progress; position-only, a stationary point of the box after an accepted step) taken out of
  // ik.comp makes its count larger by more than the tolerance (checked by taking each out).
  const std::uint64_t validation_start = vulkan_validation_messages();
  VulkanBackend backend{VulkanOptions{}};
  std::vector<JobPlan> plans;  // alive while the backend may keep their inputs
  plans.reserve(2);
  JobPlan& position = plans.emplace_back(spread_reach_plan(60, FrameKind::ObjectShoulder, 0.6, 31));
  JobPlan& pose = plans.emplace_back(
      with_rest_orientation(spread_reach_plan(20, FrameKind::ObjectShoulder, 0.6, 33), 0.3));
  for (JobPlan* plan : {&position, &pose}) {
    plan->ik->settings.repairs = 0;
    const auto [kernel, in_float] = kernel_and_float_iterations(backend, *plan);
    std::cout << "IK iterations, " << (plan == &position ? "position-only" : "orientation-aware")
              << " hard job on " << backend.device_name() << ": kernel " << kernel
              << ", float on the CPU " << in_float << " (" << double(kernel) / double(in_float)
              << "x)\n";
    CHECK(in_float > 0);
    CHECK(std::abs(double(kernel) - double(in_float)) <= 0.01 * double(in_float));
  }
  CHECK(vulkan_validation_messages() - validation_start == 0);
}

// How many frames of a run converged.
std::int64_t converged_frames(const IkOutputs& o) {
  return std::count(o.status.begin(), o.status.end(), std::uint8_t(IkStatus::Converged));
}

// Every output array of two runs, byte for byte.
void check_same_bytes(const IkOutputs& a, const IkOutputs& b) {
  const auto same = [](const std::vector<float>& x, const std::vector<float>& y) {
    return x.size() == y.size() &&
           (x.empty() || std::memcmp(x.data(), y.data(), x.size() * sizeof(float)) == 0);
  };
  CHECK(same(a.hand, b.hand));
  CHECK(same(a.joints, b.joints));
  CHECK(same(a.error, b.error));
  CHECK(a.status == b.status);
  CHECK(same(a.orientation_error, b.orientation_error));
}

// What the repairs report (VulkanBackend::last_repair_profile) for a job run without repairs, with
// them in one chunk, and again in chunks or with device-local buffers: the same clips, anchors,
// splices, stretch frames and iterations however the clips fall into chunks (each clip's repairs
// are its own), and counts that fit together: every clip under repair solves an anchor or rules
// one out by the reach map, a
// converged anchor's two stretches cover its clip and one frame more, and no more splices are kept
// than anchors converged.
void check_repair_profile(const JobPlan& plan, const IkOutputs& forward, const IkOutputs& one,
                          const std::vector<const IkOutputs*>& again, bool timestamps) {
  const RepairProfile& r = one.repairs;
  INFO("repairs: " << r.clips << " clips, " << r.rounds << " rounds, " << r.anchors << " anchors ("
                   << r.anchors_converged << " converged, " << r.anchors_ruled_out
                   << " ruled out), " << r.splices_kept << " splices kept, " << r.stretch_frames
                   << " stretch frames, " << r.iterations << " iterations");
  CHECK(forward.repairs.clips == 0);
  CHECK(forward.repairs.rounds == 0);
  CHECK(forward.repairs.iterations == 0);
  CHECK(r.clips > 0);
  CHECK(r.anchors + r.anchors_ruled_out >= r.clips);
  CHECK(r.anchors_converged <= r.anchors);
  CHECK(r.splices_kept > 0);
  CHECK(r.splices_kept <= r.anchors_converged);
  CHECK(r.rounds >= (r.anchors_converged > 0 ? 2u : 1u));
  const RetargetPlan& rp = plan.retarget;
  std::uint32_t shortest = UINT32_MAX, longest = 0;
  for (std::uint64_t c = 0; c < rp.clip_count(); ++c) {
    shortest = std::min(shortest, rp.clip_frames(c));
    longest = std::max(longest, rp.clip_frames(c));
  }
  CHECK(r.stretch_frames >= r.anchors_converged * (shortest + 1));
  CHECK(r.stretch_frames <= r.anchors_converged * (longest + 1));
  CHECK(r.iterations > 0);
  CHECK((r.gpu_seconds > 0.0 || !timestamps));
  CHECK(r.seconds >= r.gpu_seconds);
  for (const IkOutputs* other : again) {
    CHECK(other->repairs.clips == r.clips);
    CHECK(other->repairs.anchors == r.anchors);
    CHECK(other->repairs.anchors_converged == r.anchors_converged);
    CHECK(other->repairs.anchors_ruled_out == r.anchors_ruled_out);
    CHECK(other->repairs.splices_kept == r.splices_kept);
    CHECK(other->repairs.stretch_frames == r.stretch_frames);
    CHECK(other->repairs.iterations == r.iterations);
  }
}

TEST_CASE(
    "GPU repairs write the same bytes in one chunk and in chunks of at most 1001 points and with "
    "device-local buffers",
    "[gpu][ik]") {
  // Repairs solve their stretches on a backend of their own, in rounds over a chunk's clips: how
  // the clips fall into chunks and rounds must not change any clip's result. Position-only and
  // orientation-aware, each converging more frames than without repairs.
  const std::uint64_t validation_start = vulkan_validation_messages();
  std::vector<JobPlan> plans;
  plans.push_back(spread_reach_plan(20, FrameKind::ObjectHand, 0.6, 17));
  plans.push_back(with_rest_orientation(random_reach_plan(6, 0, 18), 0.3));
  VulkanBackend whole{VulkanOptions{}};
  VulkanOptions small;
  small.max_chunk_points = 1001;
  VulkanBackend chunked(small);
  VulkanOptions staged;
  staged.buffers = VulkanOptions::Buffers::DeviceLocal;
  VulkanBackend device_local(staged);
  for (JobPlan& plan : plans) {
    plan.ik->settings.repairs = 0;
    const IkOutputs forward = run_all(whole, plan);
    plan.ik->settings.repairs = IkSettings{}.repairs;
    const IkOutputs one = run_all(whole, plan);
    const IkOutputs many = run_all(chunked, plan);
    const IkOutputs staged_out = run_all(device_local, plan);
    INFO("converged without repairs " << converged_frames(forward) << ", with "
                                      << converged_frames(one));
    CHECK(converged_frames(one) > converged_frames(forward));
    CHECK(many.chunks > 1);
    // Against the reference by --verify's rules, the repaired frames included.
    const Agreement a = compare_with_reference(plan, one);
    print_agreement("default repairs", whole.device_name(), a);
    check_agreement(a, JobKind::Hard);
    check_same_bytes(one, many);
    check_same_bytes(one, staged_out);
    check_repair_profile(plan, forward, one, {&many, &staged_out},
                         whole.last_gpu_seconds().has_value());
  }
  CHECK(vulkan_validation_messages() - validation_start == 0);
}

TEST_CASE("GPU IK follows IK settings changed on a plan it has already run", "[gpu][ik]") {
  // The backend keeps a plan's inputs while the same plan comes back; its chain and settings go
  // with them, so changed settings must reach the kernel: the second run equals a fresh backend's
  // on a copy of the plan made with those settings, and differs from the first.
  const std::uint64_t validation_start = vulkan_validation_messages();
  JobPlan plan = spread_reach_plan(6, FrameKind::ObjectShoulder, 0.6, 19);
  plan.ik->settings.repairs = 0;
  VulkanBackend backend{VulkanOptions{}};
  const IkOutputs first = run_all(backend, plan);
  plan.ik->settings.max_iterations = 3;
  plan.ik->settings.tolerance = 1e-3;
  const IkOutputs changed = run_all(backend, plan);
  JobPlan fresh = spread_reach_plan(6, FrameKind::ObjectShoulder, 0.6, 19);
  fresh.ik->settings = plan.ik->settings;
  VulkanBackend other{VulkanOptions{}};
  const IkOutputs expected = run_all(other, fresh);
  check_same_bytes(changed, expected);
  CHECK(changed.status != first.status);
  CHECK(vulkan_validation_messages() - validation_start == 0);
}

TEST_CASE("GPU repairs under a memory limit stay within it and write the same bytes",
          "[gpu][ik][memory]") {
  // VulkanOptions::memory_limit covers the repairs' own backend: half of the limit is held for
  // it, the job's chunks fit in the other half. A hard job whose chunk alone would take more than
  // the whole limit: both parts shrink their chunks, and the result is an unlimited backend's.
  JobPlan plan = spread_reach_plan(20, FrameKind::ObjectShoulder, 0.6, 17);
  REQUIRE(plan.ik->settings.repairs > 0);
  VulkanBackend unlimited{VulkanOptions{}};
  const IkOutputs free_run = run_all(unlimited, plan);
  VulkanOptions capped_options;
  capped_options.memory_limit = 800'000;
  VulkanBackend capped(capped_options);
  const IkOutputs capped_run = run_all(capped, plan);
  INFO("points " << free_run.error.size() << ", in use under the cap " << capped.memory_in_use()
                 << ", without " << unlimited.memory_in_use());
  REQUIRE(free_run.chunks == 1);
  CHECK(unlimited.memory_in_use() > capped_options.memory_limit);
  CHECK(capped_run.chunks > 1);
  CHECK(capped.memory_in_use() <= capped_options.memory_limit);
  check_same_bytes(free_run, capped_run);
  // The repairs ran: without them fewer frames converge.
  plan.ik->settings.repairs = 0;
  const IkOutputs forward = run_all(unlimited, plan);
  CHECK(converged_frames(capped_run) > converged_frames(forward));
}

TEST_CASE(
    "GPU IK writes the same bytes whatever order its clips are dispatched in, and when it suspends "
    "them and resumes them in further dispatches",
    "[gpu][ik]") {
  // The IK dispatch runs each chunk's clips in difficulty_order(), which differs with the chunk
  // boundaries: one chunk and chunks of at most 1001 points must still give the same outputs.
  const std::uint64_t validation_start = vulkan_validation_messages();
  const JobPlan plan = spread_reach_plan(40, FrameKind::ObjectShoulder, 0.6, 13);
  std::vector<std::uint32_t> order;
  difficulty_order(plan, {0, plan.retarget.clip_count()}, order);
  std::vector<std::uint32_t> positions(order.size());
  std::iota(positions.begin(), positions.end(), 0u);
  REQUIRE(order != positions);
  VulkanBackend whole{VulkanOptions{}};
  VulkanOptions small;
  small.max_chunk_points = 1001;
  VulkanBackend chunked(small);
  // Lanes take one clip each (the queue's end then comes with the first take of most subgroups)
  // instead of one after another from the chunk's queue.
  VulkanOptions one_each;
  one_each.ik_take_below = 2;
  VulkanBackend single(one_each);
  // Clips suspended between frames every few hundred loop passes (a hard frame takes up to a few
  // thousand: some frames each time), each resumed by a further dispatch from its last written
  // frame and the state it carries (restarts, damping).
  VulkanOptions suspending;
  suspending.ik_suspend_after = 300;
  VulkanBackend resumed(suspending);
  const IkOutputs one = run_all(whole, plan);
  const IkOutputs many = run_all(chunked, plan);
  const IkOutputs singly = run_all(single, plan);
  const IkOutputs again = run_all(resumed, plan);
  CHECK(one.chunks == 1);
  CHECK(many.chunks > 10);
  for (const IkOutputs* other : {&many, &singly, &again}) {
    REQUIRE(one.joints.size() == other->joints.size());
    CHECK(std::memcmp(one.joints.data(), other->joints.data(), one.joints.size() * sizeof(float)) ==
          0);
    CHECK(std::memcmp(one.error.data(), other->error.data(), one.error.size() * sizeof(float)) ==
          0);
    CHECK(one.status == other->status);
  }
  // The orientation-aware kernel suspends and resumes the same way (its 6-row solve takes about
  // 20 iterations a frame on these synthesised orientations).
  const JobPlan oriented =
      with_rest_orientation(spread_reach_plan(12, FrameKind::ObjectShoulder, 0.6, 14), 0.3);
  const IkOutputs at_once = run_all(whole, oriented);
  const IkOutputs in_parts = run_all(resumed, oriented);
  REQUIRE(at_once.joints.size() == in_parts.joints.size());
  CHECK(std::memcmp(at_once.joints.data(), in_parts.joints.data(),
                    at_once.joints.size() * sizeof(float)) == 0);
  CHECK(at_once.status == in_parts.status);
  CHECK(std::memcmp(at_once.orientation_error.data(), in_parts.orientation_error.data(),
                    at_once.orientation_error.size() * sizeof(float)) == 0);
  CHECK(vulkan_validation_messages() - validation_start == 0);
}

TEST_CASE(
    "GPU results are the same bytes with the buffers in device-local memory and staging copies",
    "[gpu][ik]") {
  // As on a discrete GPU (VulkanOptions::Buffers::Auto there): inputs copied into device-local
  // buffers once per plan, outputs copied back after each submission, here forced on lavapipe,
  // whose Auto keeps them in host-visible memory. The copies and their barriers run under the
  // validation layer's synchronization checks; the jobs take many chunks and, suspended every
  // few hundred loop passes, several submissions per chunk.
  const std::uint64_t validation_start = vulkan_validation_messages();
  VulkanBackend automatic{VulkanOptions{}};
  CHECK_FALSE(automatic.device_local_buffers());  // lavapipe's memory is the host's
  VulkanOptions mapped;
  mapped.buffers = VulkanOptions::Buffers::HostVisible;
  mapped.max_chunk_points = 1001;
  mapped.ik_suspend_after = 300;
  VulkanOptions staged = mapped;
  staged.buffers = VulkanOptions::Buffers::DeviceLocal;
  VulkanBackend in_place(mapped);
  VulkanBackend copied(staged);
  CHECK_FALSE(in_place.device_local_buffers());
  CHECK(copied.device_local_buffers());
  const JobPlan hard = spread_reach_plan(20, FrameKind::ObjectShoulder, 0.6, 15);
  const IkOutputs direct = run_all(in_place, hard);
  CHECK(direct.chunks > 5);
  check_same_bytes(direct, run_all(copied, hard));
  const JobPlan oriented =
      with_rest_orientation(spread_reach_plan(6, FrameKind::ObjectShoulder, 0.6, 16), 0.3);
  check_same_bytes(run_all(in_place, oriented), run_all(copied, oriented));
  // Decode only (no IK buffers).
  JobPlan decode_only = random_reach_plan(30, 0, 17);
  decode_only.ik.reset();
  check_same_bytes(run_all(in_place, decode_only), run_all(copied, decode_only));
  CHECK(vulkan_validation_messages() - validation_start == 0);
}

TEST_CASE("GPU IK solves a clip too long for lavapipe's loop limit in one dispatch", "[gpu][ik]") {
  // One clip of about 20,000 frames (a demo walked back and forth): each frame takes at least two
  // loop passes, so on lavapipe, which ends every loop of an invocation after 65535 passes, one
  // dispatch cannot finish it (before suspension, it stopped with an error: "finished 0 of 1
  // clips"). Suspended and resumed, it matches the CPU reference as the other jobs do.
  JobPlan plan = random_reach_plan(1, 0, 5);
  RetargetPlan& rp = plan.retarget;
  const std::vector<glm::dvec3> path(rp.local_points.begin() + rp.demo_first_point[0],
                                     rp.local_points.begin() + rp.demo_first_point[1]);
  rp.local_points.clear();
  while (rp.local_points.size() < 20000) {
    rp.local_points.insert(rp.local_points.end(), path.begin(), path.end());
    rp.local_points.insert(rp.local_points.end(), path.rbegin(), path.rend());
  }
  rp.demo_first_point = {0, rp.local_points.size()};
  rp.demo_flags.resize(1);
  rp.demo_frame_time.resize(1);
  rp.demo_names.resize(1);
  const std::uint64_t validation_start = vulkan_validation_messages();
  VulkanBackend backend{VulkanOptions{}};
  const IkOutputs gpu = run_all(backend, plan);
  REQUIRE(gpu.status.size() == rp.local_points.size());
  // The same clip taken for a short one: the plain kernel first (on lavapipe, cut short), then
  // the chunk solved again with suspension; the same bytes.
  VulkanOptions short_clip;
  short_clip.ik_long_clip_frames = 1'000'000;
  VulkanBackend fallback(short_clip);
  const IkOutputs again = run_all(fallback, plan);
  REQUIRE(again.joints.size() == gpu.joints.size());
  CHECK(std::memcmp(again.joints.data(), gpu.joints.data(), gpu.joints.size() * sizeof(float)) ==
        0);
  CHECK(again.status == gpu.status);
  const Agreement a = compare_with_reference(plan, gpu);
  print_agreement("one clip of " + std::to_string(rp.local_points.size()) + " frames",
                  backend.device_name(), a);
  check_agreement(a, JobKind::Friendly);
  CHECK(vulkan_validation_messages() - validation_start == 0);
}

TEST_CASE("massreach retarget --ik --backend vulkan --verify passes", "[gpu][ik]") {
  const test::TempDir dir;
  // Without the hand among the outputs the check still compares it: the chunks then hold it.
  for (const bool with_hand : {true, false}) {
    INFO("with the hand written: " << with_hand);
    const std::filesystem::path out = dir / (with_hand ? "all" : "joints");
    std::vector<std::string> args{"retarget", "--ik",  "--backend", "vulkan",
                                  "--verify", "--out", out.string()};
    if (!with_hand) args.insert(args.end(), {"--outputs", "joints"});
    const test::CliRun run = test::run_cli(args);
    INFO(run.output);
    CHECK(run.exit_code == 0);
    CHECK(run.output.find("backend:  vulkan") != std::string::npos);
    CHECK(run.output.find("verify:   ok") != std::string::npos);
    CHECK(std::filesystem::exists(out / "hand.npy") == with_hand);
    CHECK(std::filesystem::exists(out / "joints.npy"));
  }
}

TEST_CASE(
    "retarget --ik asks lavapipe for 512-bit vectors on AVX-512, unless the environment says, and "
    "writes the same arrays at either width",
    "[gpu][ik]") {
  // What the summary's backend line says of lavapipe's vector width, e.g. "256 bits" (empty on
  // another device), and the summary.
  const auto width = [](const std::vector<std::string>& args, std::string* summary = nullptr) {
    const test::CliRun run = test::run_cli(args);
    INFO(run.output);
    REQUIRE(run.exit_code == 0);
    if (summary != nullptr) *summary = run.output;
    const std::size_t end = run.output.find(" bits)");
    if (run.output.find("on llvmpipe") == std::string::npos || end == std::string::npos) {
      return std::string();
    }
    const std::size_t start = run.output.rfind(' ', end - 1) + 1;
    return run.output.substr(start, end + 5 - start);
  };
  // Every .npy file of a result: the arrays, which do not name the device as clips.json does.
  const auto arrays = [](const std::filesystem::path& dir) {
    std::map<std::string, std::string> npy = test::directory_files(dir);
    std::erase_if(npy, [](const auto& file) { return !file.first.ends_with(".npy"); });
    return npy;
  };
  const test::TempDir dir;
  const std::vector<std::string> plain{"retarget", "--backend", "vulkan", "--out",
                                       (dir / "plain").string()};
  const std::string own = width(plain);
  if (own.empty()) {
    WARN("not on lavapipe: the vector width is the device's own");
    return;
  }
  // A hard job: objects all around the shoulder, some out of reach, many held by the limits.
  const std::string targets = (dir / "targets.json").string();
  REQUIRE(test::run_cli({"targets", "--samples", "97", "--reach", "0.05:1.0", "--sector", "360",
                         "--elevation", "-90:90", "--seed", "5", "--out", targets})
              .exit_code == 0);
  const auto hard_job = [&](const std::string& out) {
    return std::vector<std::string>{
        "retarget",        "--ik",      "--targets", targets, "--frame",
        "object-shoulder", "--backend", "vulkan",    "--out", (dir / out).string()};
  };
  const char* set = std::getenv("LP_NATIVE_VECTOR_WIDTH");
#if defined(__x86_64__) || defined(__i386__)
  const bool avx512 = __builtin_cpu_supports("avx512f");
#else
  const bool avx512 = false;
#endif
  std::string summary;
  CHECK(width(hard_job("ik"), &summary) ==
        (avx512 && set == nullptr ? std::string("512 bits") : own));
  CHECK(summary.find("limit-bound 0 frames") == std::string::npos);
  CHECK(summary.find("unreachable 0,") == std::string::npos);
  if (set == nullptr) {
    setenv("LP_NATIVE_VECTOR_WIDTH", "256", 1);
    const std::string told = width(hard_job("ik256"));
    unsetenv("LP_NATIVE_VECTOR_WIDTH");
    CHECK(told == "256 bits");
    const auto wide = arrays(dir / "ik");
    CHECK(wide.size() >= 8);
    CHECK((wide == arrays(dir / "ik256")));
  }
}

TEST_CASE("GPU IK with an elbow hint matches the CPU reference and follows the hint", "[gpu][ik]") {
  const std::uint64_t validation_start = vulkan_validation_messages();
  VulkanBackend backend{VulkanOptions{}};
  // All plans stay alive: the backend keeps a job's inputs while the same plan object comes back.
  std::vector<JobPlan> plans;
  plans.reserve(4);
  const JobPlan& plain = plans.emplace_back(random_reach_plan(200, 60, 9));
  const IkOutputs unhinted = run_all(backend, plain);
  const ChainModel& chain = plain.ik->chain;
  const glm::dmat4& base = plain.ik->target_base[0];  // one standing actor for every target
  const glm::dmat4 root = actor_root({0.0, kDefaultHumanPelvisHeight, 0.0}, glm::dquat(1, 0, 0, 0));
  const glm::dvec3 point(root * glm::dvec4(-0.6, 0.1, -0.4, 1.0));  // behind the right hip
  const std::size_t dofs = chain.dofs.size();
  // Both kinds of hint the shader has, a direction and a point, with what each should increase.
  struct Hint {
    std::string text;
    std::function<double(const glm::dvec3&)> score;
  };
  for (const Hint& hint :
       {Hint{"down", [](const glm::dvec3& e) { return -e.y; }},
        Hint{"-0.6,0.1,-0.4", [&](const glm::dvec3& e) { return -glm::length(e - point); }}}) {
    JobPlan& plan = plans.emplace_back(random_reach_plan(200, 60, 9));
    plan.ik->settings.elbow = make_elbow_hint(chain, hint.text);
    const IkOutputs gpu = run_all(backend, plan);
    REQUIRE(gpu.joints.size() == unhinted.joints.size());
    const Agreement a = compare_with_reference(plan, gpu);
    print_agreement("friendly job, --elbow " + hint.text, backend.device_name(), a);
    INFO(hint.text);
    check_agreement(a, JobKind::Friendly);

    // The GPU's own elbow, against its unhinted solve, moves the asked way.
    const std::uint32_t elbow = plan.ik->settings.elbow.dof;
    std::size_t both = 0, moved = 0;
    std::vector<double> qa(dofs), qb(dofs);
    for (std::size_t p = 0; p < gpu.status.size(); ++p) {
      if (gpu.status[p] != 0 || unhinted.status[p] != 0) continue;
      ++both;
      for (std::size_t k = 0; k < dofs; ++k) {
        qa[k] = unhinted.joints[p * dofs + k];
        qb[k] = gpu.joints[p * dofs + k];
      }
      moved += hint.score(test::dof_joint_position(chain, elbow, base, qb)) >
               hint.score(test::dof_joint_position(chain, elbow, base, qa));
    }
    std::cout << "GPU --elbow " << hint.text << ": elbow moved the asked way on " << moved << " of "
              << both << " frames converged with and without it\n";
    CHECK(both > 30000);
    CHECK(double(moved) >= 0.9 * double(both));
  }
  {
    // A hard job with the hint, by the rules of the hard jobs above.
    JobPlan& plan = plans.emplace_back(spread_reach_plan(30, FrameKind::ObjectHand, 0.6, 31));
    plan.ik->settings.elbow = make_elbow_hint(plan.ik->chain, "out");
    const Agreement a = compare_with_reference(plan, run_all(backend, plan));
    print_agreement("object-hand, 30 objects within 0.6 m, --elbow out", backend.device_name(), a);
    check_agreement(a, JobKind::Hard);
    CHECK(a.reference_statuses[std::size_t(IkStatus::LimitBound)] > 0);
  }
  CHECK(vulkan_validation_messages() - validation_start == 0);
}

TEST_CASE(
    "orientation-aware GPU IK matches the CPU reference frame by frame, friendly and hard jobs",
    "[gpu][ik][orientation]") {
  // Demos with the rest posture's orientation (with_rest_orientation), so some targets'
  // orientations are reachable and some are not: the friendly job (objects within reach) and a
  // hard one (objects within 0.6 m of the shoulder, object-shoulder), compared by --verify's
  // rules, the reference solving each frame from the GPU's previous one.
  const std::uint64_t validation_start = vulkan_validation_messages();
  VulkanBackend backend{VulkanOptions{}};
  // All plans stay alive: the backend keeps a job's inputs while the same plan object comes back.
  std::vector<JobPlan> plans;
  plans.reserve(2);
  plans.push_back(with_rest_orientation(random_reach_plan(120, 60, 5), 0.3));
  plans.push_back(
      with_rest_orientation(spread_reach_plan(24, FrameKind::ObjectShoulder, 0.6, 33), 0.3));
  std::array<std::uint64_t, 4> seen{};
  for (std::size_t i = 0; i < plans.size(); ++i) {
    const IkOutputs gpu = run_all(backend, plans[i]);
    REQUIRE(gpu.orientation_error.size() == gpu.status.size());
    const Agreement a = compare_with_reference(plans[i], gpu);
    print_agreement(i == 0 ? "orientation, friendly" : "orientation, object-shoulder within 0.6 m",
                    backend.device_name(), a);
    CHECK(a.both_converged > a.frames / (i == 0 ? 4 : 20));
    check_agreement(a, JobKind::Hard);
    for (std::size_t k = 0; k < 4; ++k) seen[k] += a.reference_statuses[k];
  }
  for (const std::uint64_t count : seen) CHECK(count > 0);
  CHECK(vulkan_validation_messages() - validation_start == 0);
}

TEST_CASE("retarget --ik --orientation-weight --backend vulkan --verify passes",
          "[gpu][ik][orientation]") {
  const test::TempDir dir;
  const test::PoseJob job = test::reachable_pose_job(0.3);
  const auto demos = test::write_text(dir / "demos.json", test::demos_json(job.demos).dump());
  const auto targets =
      test::write_text(dir / "targets.json", test::targets_json(job.targets).dump());
  const test::CliRun run =
      test::run_cli({"retarget", "--demos", demos.string(), "--targets", targets.string(), "--ik",
                     "--orientation-weight", "0.3", "--frame", "object-shoulder", "--bvh", "0",
                     "--backend", "vulkan", "--verify", "--out", (dir / "out").string()});
  INFO(run.output);
  CHECK(run.exit_code == 0);
  CHECK(run.output.find("backend:  vulkan") != std::string::npos);
  CHECK(run.output.find("orient ") != std::string::npos);
  CHECK(run.output.find("verify:   ok") != std::string::npos);
}

TEST_CASE(
    "orientation-aware GPU IK writes the same bytes with work-groups of several subgroups "
    "and of part of one",
    "[gpu][ik][orientation]") {
  // ik.comp steps each lane's own frame and runs the output stores in phases that a subgroup
  // ballot calls (once a quarter of the subgroup's lanes wait): each lane's values must not
  // depend on its neighbours. 24 lanes: three subgroups of 8 on lavapipe; 4: part of one; 8: one.
  // 36 clips per job (3 demos x 12 targets): the last work-group of 8 or 24 lanes is partly empty.
  const std::uint64_t validation_start = vulkan_validation_messages();
  std::vector<JobPlan> plans;
  plans.push_back(with_rest_orientation(random_reach_plan(12, 60, 7), 0.3));
  plans.push_back(
      with_rest_orientation(spread_reach_plan(12, FrameKind::ObjectShoulder, 0.6, 35), 0.3));
  VulkanOptions one_subgroup;
  one_subgroup.work_group_size = 8;
  VulkanBackend reference_backend(one_subgroup);
  std::vector<std::unique_ptr<VulkanBackend>> backends;
  for (const std::uint32_t lanes : {24u, 4u}) {
    VulkanOptions options;
    options.work_group_size = lanes;
    backends.push_back(std::make_unique<VulkanBackend>(options));
    REQUIRE(backends.back()->work_group_size() == lanes);
  }
  std::array<std::uint64_t, 4> seen{};
  for (const JobPlan& plan : plans) {
    REQUIRE(plan.retarget.clip_count() % 8 != 0);
    const IkOutputs expected = run_all(reference_backend, plan);
    REQUIRE(expected.status.size() == plan.retarget.point_count());
    for (const std::uint8_t s : expected.status) ++seen.at(s);
    for (const std::unique_ptr<VulkanBackend>& backend : backends) {
      INFO("work-group size " << backend->work_group_size());
      const IkOutputs got = run_all(*backend, plan);
      CHECK(got.joints == expected.joints);
      CHECK(got.error == expected.error);
      CHECK(got.status == expected.status);
      CHECK(got.orientation_error == expected.orientation_error);
    }
  }
  INFO("statuses converged/cap/unreachable/limit " << seen[0] << "/" << seen[1] << "/" << seen[2]
                                                   << "/" << seen[3]);
  for (const std::uint64_t count : seen) CHECK(count > 0);
  CHECK(vulkan_validation_messages() - validation_start == 0);
}
