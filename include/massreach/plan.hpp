#pragma once
// A job prepared once on the host, in double precision, for the backends to run chunk by chunk:
// each demonstration encoded once in its own frame, each target's frame built once.
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "massreach/frames.hpp"
#include "massreach/ik.hpp"
#include "massreach/job.hpp"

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
  std::vector<glm::dvec3> local_points;         // every demo's hand path, encoded, concatenated
  std::vector<std::uint64_t> demo_first_point;  // demo d owns [d], [d+1]) of local_points
  std::vector<std::uint32_t> demo_flags;        // FrameFlag bits of each demo's frame
  std::vector<double> demo_frame_time;          // seconds per frame (first time step)
  std::vector<std::string> demo_names;
  std::vector<Frame> target_frames;

  std::uint64_t demo_count() const { return demo_flags.size(); }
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
// plan for the last one, even one built at the same address. A plan must not change in place
// between run() calls.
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

// The demo's own situation: its object, its shoulder, its first hand sample.
Situation demo_situation(const Demo& demo);

// Encodes every demo once and builds every target frame. Throws Error on an empty job.
RetargetPlan make_retarget_plan(const DemoSet& demos, const std::vector<Situation>& targets,
                                const RetargetOptions& options);

// Resolves each target's shoulder and start hand: given values win; without them the actor's own
// anchors by FK through `chain` (its base joint, and its effector at the rest posture). Without a
// chain only the anchor `kind` needs is required (the other copies it); a missing one throws
// InputError naming `file` and the target.
std::vector<Situation> resolve_situations(const TargetSet& targets, const std::string& file,
                                          FrameKind kind, const ChainModel* chain = nullptr);

}  // namespace massreach
