// IK on the Vulkan backend (float, shaders/ik.comp) against the CPU reference (double), on a job
// at scale. ctest runs these with MASSREACH_VALIDATION=1; a validation message fails the case.
#include <algorithm>
#include <cmath>
#include <cstring>
#include <iostream>
#include <vector>

#include <catch2/catch.hpp>

#include "massreach/backend.hpp"
#include "massreach/defaults.hpp"
#include "massreach/engine.hpp"
#include "massreach/vulkan.hpp"
#include "support.hpp"
#include "vk/vulkan_backend.hpp"

using namespace massreach;

namespace {

// The whole job's IK outputs, gathered from its chunks.
struct IkOutputs {
  std::vector<float> joints;
  std::vector<float> error;
  std::vector<std::uint8_t> status;
  std::uint64_t chunks = 0;
};

IkOutputs run_all(Backend& backend, const JobPlan& plan) {
  IkOutputs out;
  for (const ClipRange& range : plan_chunks(plan.retarget, backend.max_chunk_points(plan))) {
    const ChunkResult r = backend.run(plan, range);
    out.joints.insert(out.joints.end(), r.joints.begin(), r.joints.end());
    out.error.insert(out.error.end(), r.ik_error.begin(), r.ik_error.end());
    out.status.insert(out.status.end(), r.ik_status.begin(), r.ik_status.end());
    ++out.chunks;
  }
  return out;
}

}  // namespace

TEST_CASE("GPU IK matches the CPU reference on 10^4 clips, within the limits, repeatably",
          "[gpu][ik]") {
  const std::uint64_t validation_start = vulkan_validation_messages();
  const JobPlan plan = random_reach_plan(3334, 60, 5);
  const RetargetPlan& rp = plan.retarget;
  REQUIRE(rp.clip_count() >= 10000);
  REQUIRE(rp.point_count() == rp.clip_count() * 60);
  const ChainModel& chain = plan.ik->chain;
  const std::size_t dofs = chain.dofs.size();

  // A chunk cap that splits the job, so both output slots and chunk-relative offsets are used.
  VulkanOptions options;
  options.max_chunk_points = 150000;
  VulkanBackend backend(options);
  const IkOutputs gpu = run_all(backend, plan);
  CHECK(gpu.chunks >= 4);
  REQUIRE(gpu.joints.size() == rp.point_count() * dofs);
  REQUIRE(gpu.error.size() == rp.point_count());
  REQUIRE(gpu.status.size() == rp.point_count());

  IkWorkspace ws;
  ClipReference ref;
  std::uint64_t frames = 0, close = 0, same_status = 0, outside_limits = 0;
  std::uint64_t status_counts[4] = {0, 0, 0, 0};
  double max_diff = 0.0, sum_diff = 0.0;
  std::vector<double> q(dofs);
  for (std::uint64_t c = 0; c < rp.clip_count(); ++c) {
    reference_clip(plan, c, ws, ref);
    const glm::dmat4& base = plan.ik->target_base[rp.target_of(c)];
    const std::uint64_t first = rp.clip_first_point(c);
    for (std::uint32_t f = 0; f < rp.clip_frames(c); ++f, ++frames) {
      const std::uint64_t p = first + f;
      for (std::size_t k = 0; k < dofs; ++k) {
        const float v = gpu.joints[p * dofs + k];
        q[k] = v;
        // The GPU clamps to the limits as floats.
        if (!(v >= float(chain.dofs[k].lower) && v <= float(chain.dofs[k].upper))) {
          ++outside_limits;
        }
      }
      const double d = glm::length(
          effector_position(chain, base, q) -
          effector_position(chain, base,
                            std::span<const double>(ref.joints.data() + f * dofs, dofs)));
      max_diff = std::isnan(d) ? INFINITY : std::max(max_diff, d);
      sum_diff += d;
      close += d <= 1e-4;
      same_status += gpu.status[p] == static_cast<std::uint8_t>(ref.ik_status[f]);
      ++status_counts[static_cast<int>(ref.ik_status[f]) & 3];
    }
  }
  const double close_fraction = double(close) / double(frames);
  const double status_fraction = double(same_status) / double(frames);
  std::cout << "GPU vs CPU IK on " << backend.device_name() << ": " << rp.clip_count() << " clips, "
            << frames << " frames in " << gpu.chunks << " chunks; effector max " << max_diff
            << " m, mean " << sum_diff / double(frames) << " m, " << 100.0 * close_fraction
            << "% within 1e-4 m; statuses agree on " << 100.0 * status_fraction
            << "%; reference statuses converged " << status_counts[0] << ", iteration cap "
            << status_counts[1] << ", unreachable " << status_counts[2] << ", limit-bound "
            << status_counts[3] << "\n";
  CHECK(close_fraction >= 0.999);
  CHECK(status_fraction >= 0.999);
  CHECK(outside_limits == 0);

  SECTION("a second run on the same device is bit-identical") {
    const IkOutputs again = run_all(backend, plan);
    CHECK(std::memcmp(again.joints.data(), gpu.joints.data(), gpu.joints.size() * sizeof(float)) ==
          0);
    CHECK(std::memcmp(again.error.data(), gpu.error.data(), gpu.error.size() * sizeof(float)) == 0);
    CHECK(again.status == gpu.status);
  }
  CHECK(vulkan_validation_messages() - validation_start == 0);
}

TEST_CASE("massreach retarget --ik --backend vulkan --verify passes", "[gpu][ik]") {
  const test::TempDir dir;
  const test::CliRun run = test::run_cli(
      {"retarget", "--ik", "--backend", "vulkan", "--verify", "--out", (dir / "out").string()});
  INFO(run.output);
  CHECK(run.exit_code == 0);
  CHECK(run.output.find("backend:  vulkan") != std::string::npos);
  CHECK(run.output.find("verify:   ok") != std::string::npos);
}
