#pragma once
// A job prepared once on the host, in double precision, for the backends to run chunk by chunk:
// each demonstration encoded once in its own frame, each target's frame built once.
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "massreach/frames.hpp"
#include "massreach/ik.hpp"
#include "massreach/job.hpp"
#include "massreach/skeleton.hpp"

namespace massreach {

// The anchors of one situation, resolved: where the object, the shoulder and the start hand are.
struct Situation {
  ObjectPose object;
  glm::dvec3 shoulder{0.0};
  glm::dvec3 hand{0.0};
};

// A run of consecutive clips. Clip index = demo * target_count + target.
struct ClipRange {
  std::uint64_t first = 0;
  std::uint64_t count = 0;
};

struct RetargetPlan {
  RetargetOptions options;
  std::uint64_t target_count = 0;
  std::vector<glm::dvec3> local_points;  // every demo's hand path, encoded, concatenated
  // Every demo's hand orientation, encoded (encode_orientation), alongside local_points; empty
  // unless every demo has one per sample.
  std::vector<glm::dquat> local_orientations;
  std::vector<std::uint64_t> demo_first_point;  // demo d owns [d], [d+1]) of local_points
  std::vector<std::uint32_t> demo_flags;        // FrameFlag bits of each demo's frame
  std::vector<double> demo_frame_time;          // seconds per frame (first time step)
  std::vector<std::string> demo_names;
  std::vector<Frame> target_frames;

  std::uint64_t demo_count() const { return demo_flags.size(); }
  bool has_orientations() const { return !local_orientations.empty(); }
  std::uint64_t clip_count() const { return demo_count() * target_count; }
  std::uint64_t point_count() const { return local_points.size() * target_count; }
  std::uint64_t demo_of(std::uint64_t clip) const { return clip / target_count; }
  std::uint64_t target_of(std::uint64_t clip) const { return clip % target_count; }
  std::uint32_t clip_frames(std::uint64_t clip) const {
    const auto d = demo_of(clip);
    return static_cast<std::uint32_t>(demo_first_point[d + 1] - demo_first_point[d]);
  }
  // Offset of the clip's first point in the job's output: clips are laid out in index order.
  std::uint64_t clip_first_point(std::uint64_t clip) const {
    return demo_first_point[demo_of(clip)] * target_count + target_of(clip) * clip_frames(clip);
  }
  std::uint32_t clip_flags(std::uint64_t clip) const {
    return demo_flags[demo_of(clip)] | target_frames[target_of(clip)].flags;
  }
};

// Tells one plan object from another: every JobPlan made (constructed, copied or moved) gets a new
// value, so a backend that keeps a plan's inputs uploaded between run() calls never takes a new
// plan for the last one, even one built at the same address. A plan's demos, targets and chain
// must not change in place between run() calls; its IK settings may (the Vulkan backend uploads
// the chain again when they differ from the ones it holds).
class PlanIdentity {
 public:
  PlanIdentity() : value_(next()) {}
  PlanIdentity(const PlanIdentity&) : value_(next()) {}
  PlanIdentity& operator=(const PlanIdentity&) {
    value_ = next();
    return *this;
  }
  std::uint64_t value() const { return value_; }

 private:
  static std::uint64_t next();
  std::uint64_t value_;
};

// Everything both backends need. `ik` is set when the job solves IK.
struct JobPlan {
  RetargetPlan retarget;
  std::optional<IkPlan> ik;
  PlanIdentity identity;
};

// A clip's orientation targets: its demo's hand orientations through the frame change onto its
// target (decode_orientation), one per frame. Needs plan.has_orientations().
void clip_orientations(const RetargetPlan& plan, std::uint64_t clip, std::vector<glm::dquat>& out);

// The demo's own situation: its object, its shoulder, its first hand sample.
Situation demo_situation(const Demo& demo);

// Encodes every demo once and builds every target frame. Throws Error on an empty job.
RetargetPlan make_retarget_plan(const DemoSet& demos, const std::vector<Situation>& targets,
                                const RetargetOptions& options);

// How far (metres) a target's given shoulder or start hand may lie from the actor's own, by the
// skeleton's FK, before the situation counts as inconsistent.
inline constexpr double kSituationTolerance = 0.01;

// Resolves each target's shoulder and start hand. With a chain, they are the actor's own by FK
// (its base joint, and its effector at the rest posture); a given one must agree with it within
// kSituationTolerance, else InputError names `file`, the target and the distance. Without a chain
// only the anchor `kind` needs is required (the other copies it); a missing one throws InputError
// naming `file` and the target.
std::vector<Situation> resolve_situations(const TargetSet& targets, const std::string& file,
                                          FrameKind kind, const ChainModel* chain = nullptr);

// How a job is made from its inputs: what `retarget` is told, recorded in clips.json's "job" so
// that `massreach verify DIR` can make the same job again. Empty file names mean the built-in data.
struct JobSpec {
  std::filesystem::path demos_file;  // massreach.demos/1, or a BVH take (segmented, default rules)
  std::string demos_units = "m";     // metres per unit of a BVH take (parse_units)
  std::filesystem::path targets_file;
  RetargetOptions options;
  bool ik = false;
  std::filesystem::path skeleton_file;  // empty: the built-in human
  double skeleton_units = 1.0;          // metres per BVH unit
  std::string chain;                    // "BASE:EFFECTOR"; empty: the right arm of a known scheme
  std::filesystem::path limits_file;    // empty: the human-arm defaults
  std::string body_pose = "natural";    // or "zero" (load_body_pose)
  std::optional<std::uint64_t> body_frame;  // a frame of the skeleton file's motion instead
  IkSettings settings;
  std::string elbow;  // --elbow as given (make_elbow_hint); empty: none
};

// A job made from its spec: the inputs as read, the virtual human where one is needed (IK, or
// targets that take their anchors from it), and the plan the backends run.
struct PreparedJob {
  JobSpec spec;
  DemoSet demos;
  TargetSet targets;
  std::string skeleton_name;  // the file, or "(built-in human)"
  std::optional<Skeleton> skeleton;
  std::optional<ChainModel> chain;
  std::vector<Situation> situations;  // one per target, resolved
  std::vector<Actor> actors;          // one per target (IK)
  std::vector<double> body_pose;      // with a skeleton: the joints the IK does not move
  JobPlan plan;
};

// The virtual human a spec describes (skeleton_file, skeleton_units, chain, limits_file, body_pose,
// body_frame): the skeleton in metres, its arm chain with limits, and the pose of the joints the IK
// does not move (with the limits file's "body" rest), the chain following that pose.
struct VirtualHuman {
  std::string name;  // the file, or "(built-in human)"
  Skeleton skeleton;
  ChainModel chain;
  std::vector<double> body_pose;
};
VirtualHuman load_virtual_human(const JobSpec& spec);

// Reads the inputs and builds the plan. Throws InputError on bad input, naming the file; with
// settings.orientation_weight > 0 also a demo without hand_orientation (named). Orientation-aware,
// the chain takes the effector joint's own rotation channels (make_chain's with_effector_rotation).
PreparedJob prepare_job(const JobSpec& spec);

// The skeleton in `file` (empty: the built-in human), converted to metres.
Skeleton load_skeleton(const std::string& file, double metres_per_unit);

// The arm chain `chain_arg` names ("BASE:EFFECTOR"; empty: the right arm of a known naming
// scheme), with the limits of `limits_file` (empty: the human-arm defaults). `skeleton_name` names
// the skeleton in errors. with_effector_rotation: make_chain's (orientation-aware IK).
ChainModel load_chain(const Skeleton& skeleton, const std::string& skeleton_name,
                      const std::string& chain_arg, const std::string& limits_file,
                      bool with_effector_rotation = false);

// The pose of the joints the IK does not move (massreach/body_pose.hpp): frame `frame` of the
// skeleton file's own motion when given (it needs a skeleton file: the built-in human has no
// recorded frames), else "natural" or "zero".
std::vector<double> load_body_pose(const Skeleton& skeleton, const std::string& skeleton_file,
                                   const std::string& pose, std::optional<std::uint64_t> frame);

}  // namespace massreach
