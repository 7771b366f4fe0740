#pragma once
// What every benchmark shares: the backends it compares, a timed pass over a job's chunks, medians,
// and the machine's limits (FP32 peak, memory-copy bandwidth) with the FLOP counts of the kernels,
// so every run states how far it is from them.
#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <fstream>
#include <functional>
#include <map>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "cpu/parallel.hpp"
#include "massreach/backend.hpp"
#include "massreach/engine.hpp"
#include "massreach/error.hpp"
#include "massreach/vulkan.hpp"
#include "vk/vulkan_backend.hpp"

namespace massreach::bench {

// A benchmark's command line: "--name value" pairs, each name one of those it knows. The
// constructor and the accessors throw InputError naming the program or the option: an unknown
// name, one given twice or without a value, a value that is not what the option takes.
class Options {
 public:
  Options(int argc, char** argv, const std::string& program, std::vector<std::string> known)
      : program_(program), known_(std::move(known)) {
    for (int i = 1; i < argc; i += 2) {
      const std::string name = argv[i];
      if (std::find(known_.begin(), known_.end(), name) == known_.end()) {
        std::string names;
        for (const std::string& k : known_) names += (names.empty() ? "" : ", ") + k;
        throw InputError(program_, name, "unknown option (" + names + ")");
      }
      if (i + 1 >= argc) throw InputError(program_, name, "needs a value");
      if (!values_.emplace(name, argv[i + 1]).second) {
        throw InputError(program_, name, "given twice");
      }
    }
  }

  std::string text(const std::string& name, const std::string& fallback) const {
    const auto found = values_.find(name);
    return found == values_.end() ? fallback : found->second;
  }
  // A whole number of at least `least`.
  std::uint64_t count(const std::string& name, std::uint64_t fallback,
                      std::uint64_t least = 1) const {
    const auto found = values_.find(name);
    return found == values_.end() ? fallback : whole_count(name, found->second, least);
  }
  // A comma-separated list of whole numbers of at least `least`.
  std::vector<std::uint64_t> counts(const std::string& name, std::vector<std::uint64_t> fallback,
                                    std::uint64_t least = 1) const {
    if (values_.count(name) == 0) return fallback;
    std::vector<std::uint64_t> values;
    for (const std::string& item : list(name)) values.push_back(whole_count(name, item, least));
    return values;
  }
  // The options several benchmarks take: --repeats (timed passes, 3 unless given, at most 1000)
  // and --ik-repairs (IkSettings::repairs unless given).
  int repeats() const {
    return static_cast<int>(std::min<std::uint64_t>(count("--repeats", 3), 1000));
  }
  std::uint32_t ik_repairs() const {
    return static_cast<std::uint32_t>(
        std::min<std::uint64_t>(count("--ik-repairs", IkSettings{}.repairs, 0), UINT32_MAX));
  }
  // The comma-separated items given for `name`, none empty (none at all when it is not given).
  std::vector<std::string> list(const std::string& name) const {
    const auto found = values_.find(name);
    if (found == values_.end()) return {};
    std::vector<std::string> items;
    std::stringstream in(found->second + ",");
    for (std::string item; std::getline(in, item, ',');) {
      if (item.empty()) throw InputError(name, found->second, "expected a comma-separated list");
      items.push_back(item);
    }
    return items;
  }

 private:
  static std::uint64_t whole_count(const std::string& name, const std::string& text,
                                   std::uint64_t least) {
    char* end = nullptr;
    errno = 0;
    const unsigned long long value = std::strtoull(text.c_str(), &end, 10);
    if (text.empty() || *end != '\0' || errno == ERANGE || value < least || text[0] == '-') {
      throw InputError(name, text,
                       least == 0 ? "expected a whole number" : "expected a positive whole number");
    }
    return value;
  }

  std::string program_;
  std::vector<std::string> known_;
  std::map<std::string, std::string> values_;
};

inline double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

struct NamedBackend {
  std::string name;
  std::unique_ptr<Backend> backend;
};

// Vulkan on the device massreach would choose (when there is one), set up as `massreach retarget`
// sets it up for jobs with or without IK, and the CPU reference on one thread and on all. Why
// Vulkan is missing goes into `report`.
inline std::vector<NamedBackend> benchmark_backends(nlohmann::json& report, bool ik) {
  std::vector<NamedBackend> backends;
  try {
    VulkanOptions options;
    options.wide_lavapipe_vectors = ik;
    auto vulkan = std::make_unique<VulkanBackend>(options);
    report["vulkan_buffers"] = vulkan->device_local_buffers() ? "device-local, with staging copies"
                                                              : "host-visible, used in place";
    backends.push_back({"vulkan", std::move(vulkan)});
  } catch (const std::exception& e) {
    report["vulkan_unavailable"] = e.what();
  }
  backends.push_back({"cpu-1-thread", make_cpu_backend(1)});
  backends.push_back({"cpu-all-threads", make_cpu_backend(resolve_thread_count(0))});
  for (const NamedBackend& b : backends) report["devices"][b.name] = b.backend->device_name();
  return backends;
}

// Keeps the backends that `only` names (comma-separated, e.g. "vulkan,cpu-1-thread"; empty keeps
// all). False, with the reason on stderr under `program`'s name, when none is left: `only` names
// none of them, or Vulkan is unavailable.
inline bool keep_backends(std::vector<NamedBackend>& backends, const std::string& only,
                          const char* program) {
  if (only.empty()) return true;
  std::erase_if(backends, [&](const NamedBackend& b) {
    return ("," + only + ",").find("," + b.name + ",") == std::string::npos;
  });
  if (!backends.empty()) return true;
  std::fprintf(stderr,
               "%s: --backends %s names none of vulkan, cpu-1-thread, cpu-all-threads (or Vulkan "
               "is unavailable)\n",
               program, only.c_str());
  return false;
}

struct Timing {
  double wall = 0.0;  // seconds in backend.run() over the whole job, median over repeats
  double gpu = 0.0;   // seconds from GPU timestamps (Vulkan only), median over repeats
  // CPU seconds the whole process spent in backend.run() (every thread: the CPU reference's and
  // lavapipe's), median over repeats. On a loaded machine wall time measures the load; work per
  // CPU second still measures the code.
  double cpu = 0.0;
  // The IK kernel's own descent iterations per frame in the last pass (Vulkan only, else 0;
  // VulkanBackend::last_ik_iterations: every start's, repairs' anchors and stretches included).
  double kernel_iterations_per_frame = 0.0;
  // Vulkan only: the repairs of the last pass, every chunk's summed, and that pass's wall seconds.
  RepairProfile repairs;
  double last_wall = 0.0;
};

// CPU time of the whole process, all threads, in seconds.
inline double process_cpu_seconds() {
  timespec t{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return double(t.tv_sec) + 1e-9 * double(t.tv_nsec);
}

// Runs every chunk of `plan` `repeats` times after one untimed pass (lavapipe compiles shaders and
// the backend sizes its buffers then); `inspect` sees each chunk's result of the last pass.
inline Timing time_job(Backend& backend, const JobPlan& plan, int repeats,
                       const std::function<void(const ChunkResult&)>& inspect = {}) {
  using Clock = std::chrono::steady_clock;
  const auto chunks = plan_chunks(plan.retarget, backend.max_chunk_points(plan));
  auto* vulkan = dynamic_cast<VulkanBackend*>(&backend);
  std::vector<double> wall, gpu, cpu;
  std::uint64_t iterations = 0;
  RepairProfile repairs;
  for (int r = -1; r < repeats; ++r) {
    double busy = 0.0, gpu_sum = 0.0, cpu_sum = 0.0;
    iterations = 0;
    repairs = {};
    for (const ClipRange& range : chunks) {
      const auto start = Clock::now();
      const double cpu_start = process_cpu_seconds();
      const ChunkResult result = backend.run(plan, range);
      busy += std::chrono::duration<double>(Clock::now() - start).count();
      cpu_sum += process_cpu_seconds() - cpu_start;
      if (vulkan != nullptr) {
        gpu_sum += vulkan->last_gpu_seconds().value_or(0.0);
        iterations += vulkan->last_ik_iterations();
        repairs += vulkan->last_repair_profile();
      }
      if (r == repeats - 1 && inspect) inspect(result);
    }
    if (r < 0) continue;
    wall.push_back(busy);
    gpu.push_back(gpu_sum);
    cpu.push_back(cpu_sum);
  }
  const std::uint64_t frames = plan.retarget.point_count();
  return {.wall = median(wall),
          .gpu = median(gpu),
          .cpu = median(cpu),
          .kernel_iterations_per_frame = frames > 0 ? double(iterations) / double(frames) : 0.0,
          .repairs = repairs,
          .last_wall = wall.empty() ? 0.0 : wall.back()};
}

// What the last pass's repairs did (Timing::repairs) as the benchmarks write it, with their share
// of the kernel's iterations and of that pass's wall time; null where no clip missed a frame.
inline nlohmann::json repairs_json(const Timing& t, std::uint64_t frames) {
  if (t.repairs.clips == 0) return nullptr;
  const RepairProfile& r = t.repairs;
  const double all_iterations = t.kernel_iterations_per_frame * double(frames);
  return {{"clips", r.clips},
          {"rounds", r.rounds},
          {"anchors", r.anchors},
          {"anchors_converged", r.anchors_converged},
          {"anchors_ruled_out", r.anchors_ruled_out},
          {"splices_kept", r.splices_kept},
          {"stretch_frames", r.stretch_frames},
          {"iterations", r.iterations},
          {"fraction_of_kernel_iterations",
           all_iterations > 0.0 ? double(r.iterations) / all_iterations : 0.0},
          {"seconds", r.seconds},
          {"gpu_seconds", r.gpu_seconds},
          {"fraction_of_wall", t.last_wall > 0.0 ? r.seconds / t.last_wall : 0.0}};
}

// Iterations per frame of the reference solver on `plan` (its first 300 clips): the CPU
// reference's FLOP rate is estimated with this count (the Vulkan kernel's with its own,
// Timing::kernel_iterations_per_frame).
inline double reference_iterations_per_frame(const JobPlan& plan) {
  IkWorkspace ws;
  ClipReference clip;
  std::uint64_t frames = 0, iterations = 0;
  for (std::uint64_t c = 0; c < std::min<std::uint64_t>(plan.retarget.clip_count(), 300); ++c) {
    reference_clip(plan, c, ws, clip);
    for (std::uint32_t n : clip.ik_iterations) iterations += n;
    frames += clip.ik_iterations.size();
  }
  return frames > 0 ? double(iterations) / double(frames) : 0.0;
}

// Floating-point operations counted from the shader code: every add, subtract, multiply, divide,
// square root, sine and cosine is one, a fused multiply-add two; min, max, abs, clamp and
// comparisons are none. The kernel's sine and cosine of a joint come from one polynomial
// (ik_sin_cos), counted as the two operations it stands for, not its 24.
//
// Per decoded point (shaders/decode.glsl): origin + X l.x + Y l.y + Z l.z on vec3s: 9 multiplies
// and 9 adds.
inline constexpr double kDecodeFlopsPerPoint = 18.0;
// Bytes a decoded point costs memory: 12 written (3 floats); the demo points and target frames it
// reads stay in cache.
inline constexpr double kDecodeBytesPerPoint = 12.0;

// Per IK iteration of shaders/ik.comp's stepped solve (position only, no elbow hint: the step of
// ik_position_trial, the trial's FK and error) for a chain of `dofs` DOFs, on its common path
// (error within the clamp, the freeze loop's one pass with no DOF frozen, step within max_step):
//   error vector 3, damping 1, null-space pull 4, lambda^2 1; per DOF: J J^T terms 12, the pull's
//   dq 2, rhs update 6;  ik_solve_spd3: cofactors 18, determinant 5, adj(A) b 15, divide 3 = 41;
//   per DOF: freeze check dot + dq 6 (the final dq is that pass's), trial q 2;  ik_forward_pose at
//   the trial: per DOF cos and sin 2, two rotated columns 18, Jacobian column (difference and
//   cross) 12 = 32, and per DOF whose offset is not zero t + r o 18 (the kernel skips the others:
//   its OFFSETS constant), effector 18;  trial error length 9;  lambda update 1.
// Total: 60 per DOF + 18 per DOF with an offset + 78, i.e. 552 for the 7-DOF arm (3 offsets), for
// an accepted step. Not counted, as the benchmarks do not measure how often they run: each further
// pass of the freeze loop (a DOF pushing out of the box) 24 per DOF left free + 42; the
// stationarity test after a rejected step or an accepted one from the second on
// (ik_position_gradient 5 per DOF + 11; lavapipe runs it under its mask on every trip).
inline constexpr double ik_flops_per_iteration(std::uint64_t dofs, std::uint64_t offset_dofs) {
  return 60.0 * static_cast<double>(dofs) + 18.0 * static_cast<double>(offset_dofs) + 78.0;
}

// The DOFs of `chain` whose offsets are not zero: the FK translations the kernel computes.
inline std::uint64_t offset_dofs(const ChainModel& chain) {
  return static_cast<std::uint64_t>(
      std::count_if(chain.dofs.begin(), chain.dofs.end(),
                    [](const ChainDof& dof) { return dof.offset != glm::dvec3(0.0); }));
}

// Per frame outside the iterations (ik.comp's frame setup and finish; the warm start converges, so
// no restart and no failed target to compare with): decode the target 18, goal into the base frame
// 18, aim 17 (distance to the pivot 9, aim radius 1, the clamped aim 7), the descent's constants 4,
// starting error 9, final error 9 = 75; the velocity box 3 per DOF (frames after a clip's first).
// A restart adds its start (FK 50 per DOF + 18, a seed's levels 5 per DOF more), the descent's
// constants and starting error 13, and its iterations, which the iteration count includes.
inline constexpr double ik_flops_per_frame(std::uint64_t dofs) {
  return 75.0 + 3.0 * static_cast<double>(dofs);
}

// This machine's FP32 peak: cores x clock x SIMD lanes x 2 (FMA), each read, not assumed.
struct MachinePeak {
  unsigned cores = 0;        // logical CPUs (std::thread::hardware_concurrency)
  double clock_hz = 0.0;     // cpufreq's cpuinfo_max_freq, else /proc/cpuinfo's "cpu MHz"
  std::string clock_source;  // which of the two
  unsigned fp32_lanes = 0;   // 16 with avx512f, 8 with avx2, 4 otherwise (SSE)
  std::string vector_isa;
  double fp32_flops() const { return cores * clock_hz * fp32_lanes * 2.0; }
};

inline MachinePeak machine_peak() {
  MachinePeak m;
  m.cores = resolve_thread_count(0);
  std::ifstream freq("/sys/devices/system/cpu/cpu0/cpufreq/cpuinfo_max_freq");
  double khz = 0.0;
  if (freq >> khz && khz > 0.0) {
    m.clock_hz = khz * 1e3;
    m.clock_source = "/sys/devices/system/cpu/cpu0/cpufreq/cpuinfo_max_freq";
  }
  std::ifstream cpuinfo("/proc/cpuinfo");
  bool avx2 = false, avx512f = false;
  for (std::string line; std::getline(cpuinfo, line);) {
    const std::string key = line.substr(0, line.find(':'));
    const std::string value =
        line.find(':') == std::string::npos ? "" : line.substr(line.find(':') + 1);
    if (m.clock_hz == 0.0 && key.rfind("cpu MHz", 0) == 0) {
      m.clock_hz = std::stod(value) * 1e6;
      m.clock_source = "/proc/cpuinfo cpu MHz";
    }
    if (key.rfind("flags", 0) == 0) {
      std::istringstream flags(value);
      for (std::string f; flags >> f;) {
        avx2 = avx2 || f == "avx2";
        avx512f = avx512f || f == "avx512f";
      }
    }
  }
  m.fp32_lanes = avx512f ? 16 : avx2 ? 8 : 4;
  m.vector_isa = avx512f ? "avx512f" : avx2 ? "avx2" : "sse";
  return m;
}

// memcpy of a buffer far larger than the caches, split across `threads`: bytes copied per wall
// second, and per CPU second of the process (the rate a loaded machine still shows), medians.
struct CopyRate {
  double per_s = 0.0;
  double per_cpu_s = 0.0;
};

inline CopyRate memcpy_bandwidth(unsigned threads, int repeats) {
  const std::size_t bytes = std::size_t{512} << 20;
  std::vector<char> src(bytes, 1), dst(bytes, 0);
  std::vector<double> rates, cpu_rates;
  for (int r = 0; r < repeats; ++r) {
    const auto start = std::chrono::steady_clock::now();
    const double cpu_start = process_cpu_seconds();
    parallel_for(bytes >> 20, threads, [&](std::uint64_t begin, std::uint64_t end) {
      std::memcpy(dst.data() + (begin << 20), src.data() + (begin << 20), (end - begin) << 20);
    });
    cpu_rates.push_back(double(bytes) / (process_cpu_seconds() - cpu_start));
    rates.push_back(
        double(bytes) /
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
  }
  return {median(rates), median(cpu_rates)};
}

// The limits every report carries: FP32 peak and memcpy bandwidth, with how they were found.
struct Limits {
  MachinePeak peak;
  double memcpy_all = 0.0;          // bytes/s, all threads
  double memcpy_one = 0.0;          // bytes/s, one thread
  double memcpy_one_per_cpu = 0.0;  // bytes per CPU second, one thread
};

inline Limits measure_limits() {
  const CopyRate one = memcpy_bandwidth(1, 5);
  return {machine_peak(), memcpy_bandwidth(resolve_thread_count(0), 5).per_s, one.per_s,
          one.per_cpu_s};
}

inline nlohmann::json to_json(const Limits& l) {
  return {{"cores", l.peak.cores},
          {"clock_hz", l.peak.clock_hz},
          {"clock_source", l.peak.clock_source},
          {"vector_isa", l.peak.vector_isa},
          {"fp32_lanes", l.peak.fp32_lanes},
          {"fp32_peak_gflops", l.peak.fp32_flops() / 1e9},
          {"fp32_peak_formula", "cores x clock x lanes x 2 (FMA)"},
          {"memcpy_bytes_per_s", {{"all_threads", l.memcpy_all}, {"one_thread", l.memcpy_one}}},
          {"memcpy_bytes_per_cpu_s", {{"one_thread", l.memcpy_one_per_cpu}}}};
}

// The distance of an IK rate to the FP32 peak: achieved GFLOP/s by the count above, per wall
// second against the machine's peak, and per CPU second against one core's.
// The iterations per frame are the IK kernel's own count where the backend has one
// (`kernel_iterations`, Timing::kernel_iterations_per_frame: Vulkan), else the reference's.
inline nlohmann::json ik_limit(const Limits& l, double frame_solves_per_s,
                               double frame_solves_per_cpu_s, double kernel_iterations,
                               double reference_iterations, const ChainModel& chain) {
  const double iterations_per_frame =
      kernel_iterations > 0.0 ? kernel_iterations : reference_iterations;
  const std::uint64_t dofs = chain.dofs.size();
  const double per_frame = iterations_per_frame * ik_flops_per_iteration(dofs, offset_dofs(chain)) +
                           ik_flops_per_frame(dofs);
  const double core_peak = l.peak.fp32_flops() / l.peak.cores;
  return {{"iterations_per_frame", iterations_per_frame},
          {"flops_per_frame", per_frame},
          {"gflops", frame_solves_per_s * per_frame / 1e9},
          {"fraction_of_fp32_peak", frame_solves_per_s * per_frame / l.peak.fp32_flops()},
          {"gflops_per_cpu_s", frame_solves_per_cpu_s * per_frame / 1e9},
          {"cpu_time_fraction_of_core_fp32_peak", frame_solves_per_cpu_s * per_frame / core_peak}};
}

// The distance of a decode rate to the limits: bytes/s beside memcpy, GFLOP/s beside the peak;
// `points_per_cpu_s` (work per CPU second) against memcpy's bytes per CPU second.
inline nlohmann::json decode_limit(const Limits& l, double points_per_s, double points_per_cpu_s) {
  return {{"bytes_per_s", points_per_s * kDecodeBytesPerPoint},
          {"fraction_of_memcpy", points_per_s * kDecodeBytesPerPoint / l.memcpy_all},
          {"cpu_time_fraction_of_memcpy",
           points_per_cpu_s * kDecodeBytesPerPoint / l.memcpy_one_per_cpu},
          {"gflops", points_per_s * kDecodeFlopsPerPoint / 1e9},
          {"fraction_of_fp32_peak", points_per_s * kDecodeFlopsPerPoint / l.peak.fp32_flops()}};
}

}  // namespace massreach::bench
