#pragma once
// Sequences of reaches: the virtual human reaches for each object in turn, each reach replayed from
// where the hand is and solved from the arm's last pose (the paper's claim in use: under the
// object-hand frame reaches chain without gaps, under object-shoulder they jump).
#include <cstdint>
#include <filesystem>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "massreach/backend.hpp"
#include "massreach/ik.hpp"
#include "massreach/job.hpp"
#include "massreach/skeleton.hpp"

namespace massreach {

// One reach: the object, and which demonstration to replay (none: nearest_demo picks).
struct SequenceReach {
  ObjectPose object;
  std::optional<std::size_t> demo;
};

struct SequenceSpec {
  Actor actor;  // the virtual human's root pose for the whole sequence
  std::vector<SequenceReach> reaches;
};

// Reads a massreach.sequence/1 file ({"actor": {...}, "objects": [{"position", "orientation",
// "demo"}]}); "demo" is a demo's name or index in `demos`. Throws InputError naming the file and
// the field.
SequenceSpec read_sequence(const std::filesystem::path& path, const DemoSet& demos);

// The demonstration whose recorded object sits nearest in the frame's terms: the smallest
// difference between the demo's anchor-to-object vector and the new one (anchor: the shoulder for
// object-shoulder, the hand at the start for object-hand).
std::size_t nearest_demo(const DemoSet& demos, FrameKind frame, const glm::dvec3& shoulder,
                         const glm::dvec3& hand, const glm::dvec3& object);

struct SequenceOptions {
  RetargetOptions retarget;
  IkSettings ik;
  // At each junction, the first seconds of the next reach are shifted onto the previous reach's
  // end by an offset that fades out (minimum-jerk weight); 0 plays the replays as they are.
  double blend_seconds = 0.0;
};

// One reach as played: its rows in the sequence's arrays.
struct SequenceClip {
  std::size_t demo = 0;
  std::uint64_t first_frame = 0;
  std::uint32_t frame_count = 0;
  std::uint32_t flags = 0;       // FrameFlag bits of the demo's and the reach's frames
  double max_joint_step = 0.0;   // radians: largest per-DOF change between consecutive frames
  glm::dvec3 replay_start{0.0};  // the replayed path's first point, before any blend
};

// Between reach r and r + 1.
struct Junction {
  double gap = 0.0;             // m: |replayed start of r + 1 (before blend) - end of r|
  double played_gap = 0.0;      // m: the same in the played hand path (after blend)
  double effector_jump = 0.0;   // m: the effector from r's last frame to r + 1's first
  double max_joint_jump = 0.0;  // radians: largest per-DOF change across the junction
  double max_reach_step = 0.0;  // radians: largest within-reach frame step of r and r + 1
};

struct SequenceResult {
  double frame_time = 0.0;
  glm::dvec3 start_hand{0.0};  // the effector at the rest posture, where the first reach starts
  std::vector<SequenceClip> clips;
  std::vector<glm::dvec3> hand;  // played hand targets, every frame of every reach
  std::vector<double> joints;    // frames x dofs, radians
  std::vector<FrameSolve> solves;
  std::vector<Junction> junctions;
};

// Plays the reaches in order. Each is decoded on `backend` with the hand's current position (the
// previous replayed path's end; the rest posture's hand for the first) as the object-hand anchor,
// then solved by solve_clip() warm-started from the previous reach's last pose, which the arm
// held (ClipStart::Held: the velocity bound holds across the junction). Every demo used must
// have one frame time (one BVH has one rate): otherwise InputError naming `objects_file`.
SequenceResult play_sequence(const DemoSet& demos, const SequenceSpec& spec,
                             const ChainModel& chain, const SequenceOptions& options,
                             Backend& backend, const std::string& objects_file);

struct SequenceOutput {
  std::filesystem::path out_dir;
  std::string demos_file;
  std::string objects_file;
  std::string backend;
  std::string device;
  std::string elbow;  // the --elbow value as given, recorded beside the IK settings (empty: none)
};

// Writes the result directory as `retarget --ik` does (clips.json with one clip per reach and the
// junction table, hand.npy, joints.npy, ik_error.npy, ik_status.npy) and sequence.bvh, the whole
// sequence as one animation of `skeleton` with the joints the IK does not move at `body_pose`
// (massreach/body_pose.hpp; empty: the zero pose; the chain must follow it, follow_body_pose).
// Whole or absent, like run_job.
void write_sequence(const SequenceResult& result, const DemoSet& demos, const SequenceSpec& spec,
                    const Skeleton& skeleton, const ChainModel& chain,
                    std::span<const double> body_pose, const SequenceOptions& options,
                    const SequenceOutput& output);

}  // namespace massreach
