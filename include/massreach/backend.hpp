#pragma once
// The one interface both backends implement: run a chunk of clips of a prepared job.
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "massreach/plan.hpp"

namespace massreach {

// Results of one chunk, laid out as in the job's output files (clips in index order, frames in
// order). Backends keep two output slots used in turn: the views of one call stay valid through
// the next call and until the one after it starts, so a caller may write chunk k out while chunk
// k+1 is computed (run_job does).
struct ChunkResult {
  std::span<const float> hand;                  // 3 per point
  std::span<const float> joints;                // dofs per point (IK only)
  std::span<const float> ik_error;              // 1 per point (IK only)
  std::span<const std::uint8_t> ik_status;      // 1 per point (IK only)
  std::span<const float> ik_orientation_error;  // 1 per point (IK with orientation_weight > 0)
};

// Which per-frame arrays a job writes (the per-clip columns and clips.json are always written).
struct OutputSelection {
  bool hand = true;
  bool joints = true;                // IK only
  bool ik_error = true;              // IK only
  bool ik_status = true;             // IK only
  bool ik_orientation_error = true;  // IK with orientation_weight > 0 only (else not written)
};

class Backend {
 public:
  virtual ~Backend() = default;
  virtual std::string name() const = 0;         // "vulkan" or "cpu"
  virtual std::string device_name() const = 0;  // the device it runs on, for reports
  // The most output points one chunk may hold (device limits, bounded memory).
  virtual std::uint64_t max_chunk_points(const JobPlan& plan) const = 0;
  // Computes the clips' arrays. The hand is left out (empty) unless `wanted` names it: IK decodes
  // its own targets, so a job that writes only IK arrays skips the decode's output. A job's IK
  // arrays are always computed (the per-clip columns and the repairs read them).
  ChunkResult run(const JobPlan& plan, ClipRange clips, const OutputSelection& wanted = {}) {
    return run_chunk(plan, clips, wanted);
  }

 protected:
  virtual ChunkResult run_chunk(const JobPlan& plan, ClipRange clips,
                                const OutputSelection& wanted) = 0;
};

// One clip computed by the reference, in double: the replayed hand path and, with IK, the joint
// values (dofs per frame, radians), the remaining error (and orientation error), the status and the
// solver iterations of every frame.
struct ClipReference {
  std::vector<glm::dvec3> hand;
  std::vector<double> joints;
  std::vector<double> ik_error;
  std::vector<double> ik_orientation_error;  // radians (0 when solving position only)
  std::vector<IkStatus> ik_status;
  std::vector<std::uint32_t> ik_iterations;
  std::vector<SolvedFrom> ik_solved_from;
};

// The reference computation of one clip: decode, then (with IK) solve its frames in order, the
// first warm-started from the rest posture and each next one from the previous solution.
void reference_clip(const JobPlan& plan, std::uint64_t clip, IkWorkspace& ws, ClipReference& out);

// The CPU reference: double precision, all cores (threads = 0) or the given number.
std::unique_ptr<Backend> make_cpu_backend(unsigned threads = 0);

}  // namespace massreach
