#pragma once
// What every benchmark shares: the backends it compares, a timed pass over a job's chunks, medians.
#include <algorithm>
#include <chrono>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "cpu/parallel.hpp"
#include "massreach/backend.hpp"
#include "massreach/engine.hpp"
#include "massreach/vulkan.hpp"
#include "vk/vulkan_backend.hpp"

namespace massreach::bench {

inline double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

struct NamedBackend {
  std::string name;
  std::unique_ptr<Backend> backend;
};

// Vulkan on the device massreach would choose (when there is one), and the CPU reference on one
// thread and on all. Why Vulkan is missing goes into `report`.
inline std::vector<NamedBackend> benchmark_backends(nlohmann::json& report) {
  std::vector<NamedBackend> backends;
  try {
    backends.push_back({"vulkan", make_vulkan_backend()});
  } catch (const std::exception& e) {
    report["vulkan_unavailable"] = e.what();
  }
  backends.push_back({"cpu-1-thread", make_cpu_backend(1)});
  backends.push_back({"cpu-all-threads", make_cpu_backend(resolve_thread_count(0))});
  for (const NamedBackend& b : backends) report["devices"][b.name] = b.backend->device_name();
  return backends;
}

struct Timing {
  double wall = 0.0;  // seconds in backend.run() over the whole job, median over repeats
  double gpu = 0.0;   // seconds from GPU timestamps (Vulkan only), median over repeats
};

// Runs every chunk of `plan` `repeats` times after one untimed pass (lavapipe compiles shaders and
// the backend sizes its buffers then); `inspect` sees each chunk's result of the last pass.
inline Timing time_job(Backend& backend, const JobPlan& plan, int repeats,
                       const std::function<void(const ChunkResult&)>& inspect = {}) {
  using Clock = std::chrono::steady_clock;
  const auto chunks = plan_chunks(plan.retarget, backend.max_chunk_points(plan));
  auto* vulkan = dynamic_cast<VulkanBackend*>(&backend);
  std::vector<double> wall, gpu;
  for (int r = -1; r < repeats; ++r) {
    double busy = 0.0, gpu_sum = 0.0;
    for (const ClipRange& range : chunks) {
      const auto start = Clock::now();
      const ChunkResult result = backend.run(plan, range);
      busy += std::chrono::duration<double>(Clock::now() - start).count();
      if (vulkan != nullptr) gpu_sum += vulkan->last_gpu_seconds().value_or(0.0);
      if (r == repeats - 1 && inspect) inspect(result);
    }
    if (r < 0) continue;
    wall.push_back(busy);
    gpu.push_back(gpu_sum);
  }
  return {median(wall), median(gpu)};
}

}  // namespace massreach::bench
