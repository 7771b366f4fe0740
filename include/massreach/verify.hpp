#pragma once
// Checking one result against another on every frame, by rules that hold on any job (DESIGN.md
// s.2): hand positions always; where both sides converged, the effector positions their joints
// give; where they did not, the residuals (the checked side no worse than the baseline plus an
// epsilon); the checked side's joints within each frame's box (limits, velocity bound); statuses
// everywhere, by their agreement rate. Against the reference the IK is verified frame by frame:
// the reference solves each frame from the checked side's previous one (solve_clip's `follow`). One
// set of rules serves `retarget --verify` (the backend against the independent reference),
// `massreach verify DIR` (a finished result against it) and `massreach compare DIR_A DIR_B` (B
// against A).
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "massreach/backend.hpp"
#include "massreach/plan.hpp"

namespace massreach {

struct VerifyRules {
  double hand_tolerance = 1e-5;      // metres, per coordinate, every frame
  double effector_tolerance = 1e-4;  // metres, |FK(checked) - FK(baseline)|, both converged
  // metres: where not both converged, |FK(checked) - target| <= |FK(baseline) - target| + this
  double residual_epsilon = 1e-4;
  // on at least this fraction of those frames. Not on all: on a frame that does not converge,
  // float and double can end in different local minima from the same start (either side better);
  // verified frame by frame, that stays one frame.
  double residual_agreement = 0.99;
  double status_agreement = 0.99;  // the least fraction of frames whose statuses agree
  // radians: every checked frame's joints within the limits and, after a clip's first frame,
  // within max_velocity x frame_time of its previous frame (the float rounding of the bound)
  double box_tolerance = 1e-5;
  // Orientation-aware IK (orientation_weight > 0): radians, the angle between the effector
  // rotations of the two sides where both converged (each within orientation_tolerance, 1e-3 rad,
  // of the target); and where not both converged, the checked side's orientation error no more
  // than the baseline's plus orientation_epsilon (counted with the residual rule: a frame is
  // within it when both its position and its orientation are).
  double orientation_tolerance = 2e-3;
  double orientation_epsilon = 1e-3;
};

// Where a difference is: the clip, its frame, and the coordinate (x, y, z) or DOF it is largest in.
struct FrameLocation {
  std::uint64_t clip = 0;
  std::uint32_t frame = 0;
  std::string component;
};

// One compared quantity: its largest and mean value, where the largest is, and its limit.
struct CheckResult {
  std::uint64_t frames = 0;  // frames compared
  double max = 0.0;
  double mean = 0.0;
  FrameLocation worst;
  void add(double value, const FrameLocation& at);  // non-finite values count as infinite
};

struct VerifyReport {
  VerifyRules rules;
  bool ik = false;
  std::uint64_t clips = 0;
  std::uint64_t frames = 0;
  CheckResult hand;         // metres, per coordinate
  CheckResult effector;     // metres, frames where both converged
  CheckResult joints;       // radians, frames where both converged (reported, not judged: a 7-DOF
                            // arm reaches one point in many postures)
  CheckResult residual;     // metres, how much worse the checked side's error is (0 when better)
  CheckResult box;          // radians, how far the checked side's joints leave the frame's box
  bool oriented = false;    // the job solves for orientation too
  CheckResult orientation;  // radians, effector rotations apart, both converged
  CheckResult orientation_residual;   // radians, how much worse the checked orientation error is
  std::uint64_t residual_within = 0;  // of residual.frames, those within residual_epsilon
  std::uint64_t status_matches = 0;
  std::optional<FrameLocation> first_status_mismatch;
  std::string first_status_mismatch_statuses;  // "baseline X, checked Y"

  double status_agreement() const;
  bool hand_ok() const { return hand.max <= rules.hand_tolerance; }
  bool effector_ok() const { return effector.max <= rules.effector_tolerance; }
  double residual_agreement() const;  // residual_within / residual.frames (1 with none)
  bool residual_ok() const { return residual_agreement() >= rules.residual_agreement; }
  bool box_ok() const { return box.max <= rules.box_tolerance; }
  bool orientation_ok() const { return orientation.max <= rules.orientation_tolerance; }
  bool status_ok() const { return status_agreement() >= rules.status_agreement; }
  bool passed() const;
};

// Whether `clip` is in the sample of `wanted` clips spread evenly over `clip_count`
// (all of them when wanted >= clip_count).
bool in_spread_sample(std::uint64_t clip, std::uint64_t clip_count, std::uint64_t wanted);

// The first output point of every clip and the end: clips in index order (demo * targets +
// target), each as long as its demo. Follows from the demos alone.
std::vector<std::uint64_t> clip_offsets(const DemoSet& demos, std::uint64_t target_count);

// Compares one clip of `job`, `checked` against `baseline` (hand, and with IK joints and
// statuses), into `report`. Effectors and residuals come from the joints by FK in double through
// job.plan.ik, the targets from the baseline's hand path. `followed` are references solved frame
// by frame from the checked side's own postures (the arbiters: from each frame's previous one and
// from its next one, as a repair solves backward): where checked and baseline parted on a frame
// that does not converge, the frame also passes the residual and status rules when it is as good
// as, or has the status of, one of those answers to checked's situation.
void compare_clip(const PreparedJob& job, std::uint64_t clip, const ClipReference& baseline,
                  const ClipReference& checked, VerifyReport& report,
                  std::span<const ClipReference> followed = {});

// retarget --verify: run_job hands it every chunk; it recomputes the sampled clips on the
// independent reference and compares.
class ReferenceCheck {
 public:
  ReferenceCheck(const PreparedJob& job, std::uint64_t clips, const VerifyRules& rules);
  void check_chunk(ClipRange range, const ChunkResult& result);
  const VerifyReport& report() const { return report_; }

 private:
  const PreparedJob& job_;
  std::uint64_t wanted_;
  std::vector<std::uint64_t> offsets_;
  IkWorkspace ws_;
  ClipReference reference_, checked_, from_next_;
  VerifyReport report_;
};

// massreach verify DIR: recomputes `clips` clips spread over a finished result on the
// independent reference and compares the result's arrays with it.
VerifyReport verify_result(const std::filesystem::path& dir, std::uint64_t clips,
                           const VerifyRules& rules);

// massreach compare DIR_A DIR_B: `checked` against `baseline` (the same job, run elsewhere), on
// `clips` clips spread over the job. Throws InputError when the two are not the same job.
VerifyReport compare_results(const std::filesystem::path& baseline,
                             const std::filesystem::path& checked, std::uint64_t clips,
                             const VerifyRules& rules);

// The table the commands print (stdout), one row per check with its verdict; `baseline` and
// `checked` name the two sides.
void print_report(const VerifyReport& report, const std::string& baseline,
                  const std::string& checked);
// The same as JSON (format massreach.verify/1), for CI.
void write_report(const std::filesystem::path& path, const VerifyReport& report,
                  const std::string& baseline, const std::string& checked);

}  // namespace massreach
