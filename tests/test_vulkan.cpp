// The Vulkan backend: device choice, errors without Vulkan, and the GPU retarget against the plan
// decoded in double on the host. ctest runs these with MASSREACH_VALIDATION=1; every case checks
// that the validation layer said nothing while it ran.
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <optional>
#include <random>
#include <sstream>
#include <string>

#include <catch2/catch.hpp>
#include <glm/gtc/quaternion.hpp>

#include "massreach/frames.hpp"
#include "massreach/plan.hpp"
#include "massreach/vulkan.hpp"
#include "support.hpp"
#include "vk/vulkan_backend.hpp"

using namespace massreach;
using massreach::test::random_point;
using massreach::test::random_rotation;

namespace {

// Sets an environment variable for one scope and restores the old value, even when a check fails.
class ScopedEnv {
 public:
  ScopedEnv(const char* name, const char* value) : name_(name) {
    if (const char* old = std::getenv(name)) old_ = old;
    setenv(name, value, 1);
  }
  ~ScopedEnv() {
    if (old_) {
      setenv(name_.c_str(), old_->c_str(), 1);
    } else {
      unsetenv(name_.c_str());
    }
  }
  ScopedEnv(const ScopedEnv&) = delete;
  ScopedEnv& operator=(const ScopedEnv&) = delete;

 private:
  std::string name_;
  std::optional<std::string> old_;
};

// Counts validation messages from construction on, so cases can share one process.
class ValidationWatch {
 public:
  ValidationWatch() : start_(vulkan_validation_messages()) {}
  std::uint64_t messages() const { return vulkan_validation_messages() - start_; }

 private:
  std::uint64_t start_;
};

VulkanOptions options_for(std::string device, std::uint64_t max_chunk_points = 0) {
  VulkanOptions o;
  o.device = std::move(device);
  o.max_chunk_points = max_chunk_points;
  return o;
}

bool validation_expected() {
  const char* v = std::getenv("MASSREACH_VALIDATION");
  return v != nullptr && std::string(v) == "1";
}

bool contains(const std::string& haystack, const std::string& needle) {
  return haystack.find(needle) != std::string::npos;
}

const DeviceInfo* find_lavapipe(const std::vector<DeviceInfo>& devices) {
  for (const DeviceInfo& d : devices) {
    if (contains(d.name, "llvmpipe")) return &d;
  }
  return nullptr;
}

Frame random_frame(std::mt19937_64& rng, const RetargetOptions& options) {
  const ObjectPose object{random_point(rng, 3.0), random_rotation(rng)};
  return build_frame(object, random_point(rng, 3.0), {0, 1, 0}, options.axis, options.scale);
}

// A plan built directly from frames: demos of the given lengths (hand paths wandering within 3 m,
// encoded in a random demo frame) and `targets` random target frames.
JobPlan random_plan(std::mt19937_64& rng, const std::vector<std::size_t>& lengths,
                    std::uint64_t targets, const RetargetOptions& options) {
  JobPlan job;
  RetargetPlan& plan = job.retarget;
  plan.options = options;
  plan.target_count = targets;
  plan.demo_first_point.push_back(0);
  for (const std::size_t length : lengths) {
    const Frame demo_frame = random_frame(rng, options);
    glm::dvec3 hand = random_point(rng, 2.5);
    for (std::size_t i = 0; i < length; ++i) {
      hand = glm::clamp(hand + random_point(rng, 0.05), glm::dvec3(-3.0), glm::dvec3(3.0));
      plan.local_points.push_back(encode(demo_frame, hand));
    }
    plan.demo_first_point.push_back(plan.local_points.size());
    plan.demo_flags.push_back(demo_frame.flags);
    plan.demo_frame_time.push_back(1.0 / 120.0);
  }
  for (std::uint64_t t = 0; t < targets; ++t)
    plan.target_frames.push_back(random_frame(rng, options));
  return job;
}

struct Difference {
  double max = 0.0;
  double sum = 0.0;
  std::uint64_t values = 0;
  std::uint64_t chunks = 0;
  std::uint64_t points = 0;
  double mean() const { return values > 0 ? sum / static_cast<double>(values) : 0.0; }
};

// Runs the whole job in chunks of at most max_chunk_points and compares every output coordinate
// with the plan decoded in double on the host.
void compare_with_host(Backend& backend, const JobPlan& job, Difference& diff) {
  const RetargetPlan& plan = job.retarget;
  const std::uint64_t limit = backend.max_chunk_points(job);
  std::uint64_t clip = 0;
  while (clip < plan.clip_count()) {
    ClipRange range{clip, 0};
    std::uint64_t points = 0;
    while (clip < plan.clip_count() && points + plan.clip_frames(clip) <= limit) {
      points += plan.clip_frames(clip++);
      ++range.count;
    }
    REQUIRE(range.count > 0);  // every clip fits a chunk
    const ChunkResult result = backend.run(job, range);
    REQUIRE(result.hand.size() == points * 3);
    const std::uint64_t base = plan.clip_first_point(range.first);
    for (std::uint64_t c = range.first; c < range.first + range.count; ++c) {
      const Frame& frame = plan.target_frames[plan.target_of(c)];
      const std::uint64_t demo_first = plan.demo_first_point[plan.demo_of(c)];
      const std::uint64_t out_first = plan.clip_first_point(c) - base;
      for (std::uint32_t i = 0; i < plan.clip_frames(c); ++i) {
        const glm::dvec3 expected = decode(frame, plan.local_points[demo_first + i]);
        for (int k = 0; k < 3; ++k) {
          const double d =
              std::abs(static_cast<double>(result.hand[3 * (out_first + i) + k]) - expected[k]);
          diff.max = std::isnan(d) ? INFINITY : std::max(diff.max, d);
          diff.sum += d;
          ++diff.values;
        }
      }
    }
    diff.points += points;
    ++diff.chunks;
  }
}

}  // namespace

TEST_CASE("device listing reports every device with its limits and one choice", "[gpu]") {
  const ValidationWatch watch;
  const std::vector<DeviceInfo> devices = list_vulkan_devices();
  INFO(format_devices(devices));
  REQUIRE(!devices.empty());
  CHECK(std::count_if(devices.begin(), devices.end(),
                      [](const DeviceInfo& d) { return d.chosen; }) == 1);
  for (const DeviceInfo& d : devices) {
    CHECK(!d.name.empty());
    CHECK((d.chosen ? contains(d.reason, "chosen: ") : contains(d.reason, "passed over: ")));
    if (d.chosen) {
      // Vulkan's required minimums for a compute-capable 1.1 device.
      CHECK(d.max_storage_buffer_range >= (1u << 27));
      CHECK(d.max_compute_work_group_count[0] >= 65535);
      CHECK(d.max_compute_work_group_invocations >= 128);
      CHECK(d.subgroup_size >= 1);
    }
  }
  const DeviceInfo* lavapipe = find_lavapipe(devices);
  if (lavapipe == nullptr) {
    WARN("no lavapipe device here; its exact limits are not checked");
  } else {
    CHECK(lavapipe->type == "CPU");
    CHECK(lavapipe->driver_name == "llvmpipe");
    CHECK(lavapipe->max_storage_buffer_range == (128u << 20));
    CHECK(lavapipe->max_compute_work_group_count ==
          std::array<std::uint32_t, 3>{65535, 65535, 65535});
    CHECK(lavapipe->subgroup_size == 8);
    CHECK(lavapipe->api_version.rfind("1.", 0) == 0);
    if (devices.size() == 1) CHECK(contains(lavapipe->reason, "chosen: CPU"));
  }
  CHECK(!format_devices(devices).empty());
  CHECK(watch.messages() == 0);
}

TEST_CASE("a device override picks by name or index, from options or the environment", "[gpu]") {
  const ValidationWatch watch;
  const std::vector<DeviceInfo> devices = list_vulkan_devices();
  REQUIRE(!devices.empty());
  const DeviceInfo& last = devices.back();  // the ranking may not pick it: the override must
  SECTION("by index") {
    VulkanBackend backend(options_for(std::to_string(last.index)));
    CHECK(backend.device_info().index == last.index);
    CHECK(contains(backend.device_info().reason, "override"));
    CHECK(contains(backend.device_info().reason, "by index"));
  }
  SECTION("by name, ignoring case") {
    std::string upper = last.name.substr(0, 5);
    for (char& c : upper) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
    VulkanBackend backend(options_for(upper));
    CHECK(backend.device_name().substr(0, 5) == last.name.substr(0, 5));
    CHECK(contains(backend.device_info().reason, "by name"));
  }
  SECTION("from MASSREACH_DEVICE") {
    const ScopedEnv env("MASSREACH_DEVICE", std::to_string(last.index).c_str());
    const auto listed = list_vulkan_devices();
    CHECK(listed[last.index].chosen);
    for (const DeviceInfo& d : listed) {
      if (d.index != last.index) CHECK(contains(d.reason, "passed over"));
    }
  }
  CHECK(watch.messages() == 0);
}

TEST_CASE("MASSREACH_VULKAN_BUFFERS chooses where the buffers live and refuses other values",
          "[gpu]") {
  const ValidationWatch watch;
  {
    const ScopedEnv env("MASSREACH_VULKAN_BUFFERS", "device-local");
    CHECK(VulkanBackend(VulkanOptions{}).device_local_buffers());
    // An explicit choice in the options wins over the environment.
    VulkanOptions in_place;
    in_place.buffers = VulkanOptions::Buffers::HostVisible;
    CHECK_FALSE(VulkanBackend(in_place).device_local_buffers());
  }
  {
    const ScopedEnv env("MASSREACH_VULKAN_BUFFERS", "host-visible");
    CHECK_FALSE(VulkanBackend(VulkanOptions{}).device_local_buffers());
  }
  {
    const ScopedEnv env("MASSREACH_VULKAN_BUFFERS", "vram");
    try {
      VulkanBackend backend{VulkanOptions{}};
      FAIL("MASSREACH_VULKAN_BUFFERS=vram was accepted");
    } catch (const VulkanUnavailable& e) {
      FAIL("a bad value must not read as \"Vulkan unavailable\": " << e.what());
    } catch (const Error& e) {
      const std::string what = e.what();
      CHECK(contains(what, "MASSREACH_VULKAN_BUFFERS"));
      CHECK(contains(what, "vram"));
      CHECK(contains(what, "device-local or host-visible"));
    }
    // As README says of the CLI: exit 1 with that message, and no result.
    const test::TempDir dir;
    const test::CliRun run =
        test::run_cli({"retarget", "--backend", "vulkan", "--out", (dir / "out").string()});
    CHECK(run.exit_code == 1);
    CHECK(contains(run.output, "MASSREACH_VULKAN_BUFFERS is \"vram\""));
    CHECK_FALSE(std::filesystem::exists(dir / "out"));
    CHECK_FALSE(std::filesystem::exists(dir / "out.partial"));
  }
  CHECK(watch.messages() == 0);
}

TEST_CASE("a device override that matches nothing is an error listing the devices", "[gpu]") {
  const ValidationWatch watch;
  const std::vector<DeviceInfo> devices = list_vulkan_devices();
  for (const std::string& bad : {std::string("no-such-gpu-xyz"), std::to_string(devices.size())}) {
    try {
      make_vulkan_backend(options_for(bad));
      FAIL("override \"" << bad << "\" was accepted");
    } catch (const VulkanUnavailable& e) {
      FAIL("a bad override must not read as \"Vulkan unavailable\": " << e.what());
    } catch (const Error& e) {
      const std::string what = e.what();
      CHECK(contains(what, "matches no device"));
      CHECK(contains(what, bad));
      CHECK(contains(what, devices.front().name));
    }
  }
  CHECK(watch.messages() == 0);
}

TEST_CASE("without a loader or without devices Vulkan is unavailable", "[gpu]") {
  SECTION("no loader") {
    const ScopedEnv env("MASSREACH_VULKAN_LIBRARY", "/nonexistent/libvulkan.so.1");
    CHECK_THROWS_AS(make_vulkan_backend(), VulkanUnavailable);
    CHECK_THROWS_WITH(list_vulkan_devices(), Catch::Contains("Vulkan loader"));
  }
  SECTION("no drivers") {
    const ScopedEnv env("VK_ICD_FILENAMES", "/nonexistent.json");
    const ScopedEnv env2("VK_DRIVER_FILES", "/nonexistent.json");
    CHECK_THROWS_AS(make_vulkan_backend(), VulkanUnavailable);
  }
  // Afterwards Vulkan works again in the same process.
  CHECK_NOTHROW(list_vulkan_devices());
}

TEST_CASE("GPU retarget matches the plan decoded in double, over many chunks", "[gpu]") {
  const ValidationWatch watch;
  std::mt19937_64 rng(7);
  const RetargetOptions options{FrameKind::ObjectShoulder, AxisMode::Up, true};
  // Demos of different lengths, one of them empty (a demo with no samples gives empty clips).
  const JobPlan job = random_plan(rng, {240, 1, 733, 0, 97, 1500, 311}, 53, options);
  REQUIRE(job.retarget.point_count() >= 100000);
  VulkanBackend backend(options_for("", 20000));
  CHECK(backend.name() == "vulkan");
  if (validation_expected()) CHECK(backend.validation_enabled());
  REQUIRE(backend.max_chunk_points(job) == 20000);

  Difference diff;
  compare_with_host(backend, job, diff);
  CHECK(diff.points == job.retarget.point_count());
  CHECK(diff.chunks > 5);
  WARN("GPU vs double decode: " << diff.points << " points in " << diff.chunks
                                << " chunks, max |diff| " << diff.max << " m, mean " << diff.mean()
                                << " m on " << backend.device_name());
  CHECK(diff.max < 1e-5);
  if (const auto seconds = backend.last_gpu_seconds()) CHECK(*seconds > 0.0);

  SECTION("a second plan is uploaded anew") {
    std::mt19937_64 rng2(8);
    const JobPlan other =
        random_plan(rng2, {50, 400, 1200}, 61, {FrameKind::ObjectHand, AxisMode::Object, false});
    Difference diff2;
    compare_with_host(backend, other, diff2);
    CHECK(diff2.points == other.retarget.point_count());
    CHECK(diff2.max < 1e-5);
  }
  SECTION("a smaller plan is written into the buffers of the one before") {
    // Fewer demo points and targets than `job`: its inputs go into job's buffers, whose ends
    // still hold job's points and frames.
    std::mt19937_64 rng2(9);
    const JobPlan smaller = random_plan(rng2, {300, 1, 650}, 29, options);
    REQUIRE(smaller.retarget.local_points.size() < job.retarget.local_points.size());
    REQUIRE(smaller.retarget.target_frames.size() < job.retarget.target_frames.size());
    Difference diff2;
    compare_with_host(backend, smaller, diff2);
    CHECK(diff2.points == smaller.retarget.point_count());
    CHECK(diff2.max < 1e-5);
  }
  SECTION("a chunk over the limit is refused") {
    CHECK_THROWS_AS(backend.run(job, {0, job.retarget.clip_count()}), Error);
  }
  SECTION("a range outside the job is refused") {
    CHECK_THROWS_AS(backend.run(job, {job.retarget.clip_count(), 1}), Error);
    CHECK(backend.run(job, {0, 0}).hand.empty());
  }
  CHECK(watch.messages() == 0);
}

TEST_CASE("GPU retarget of more clips than one grid row holds", "[gpu]") {
  const ValidationWatch watch;
  std::mt19937_64 rng(9);
  // 3 x 30000 = 90000 clips in one chunk: more than maxComputeWorkGroupCount[0] on lavapipe.
  const JobPlan job = random_plan(rng, {1, 3, 2}, 30000, {});
  VulkanBackend backend(VulkanOptions{});
  REQUIRE(backend.max_chunk_points(job) >= job.retarget.point_count());
  Difference diff;
  compare_with_host(backend, job, diff);
  CHECK(diff.chunks == 1);
  CHECK(diff.points == job.retarget.point_count());
  CHECK(diff.max < 1e-5);
  CHECK(watch.messages() == 0);
}

TEST_CASE("GPU retarget of clips of every length its groups per lane are chosen for", "[gpu]") {
  // retarget.comp takes 1 to 4 groups of four points per lane, as many as make a subgroup's block
  // of frames (subgroup x 4 x groups) hold the chunk's mean clip: clips just under each block
  // size, just over the largest, and mixed lengths around them.
  const ValidationWatch watch;
  VulkanBackend backend(VulkanOptions{});
  const std::size_t block = 4 * std::max<std::size_t>(backend.device_info().subgroup_size, 1);
  std::mt19937_64 rng(12);
  for (const std::size_t blocks : {1u, 2u, 3u, 4u, 5u}) {
    const std::size_t frames = blocks * block - 1;
    for (const std::vector<std::size_t>& lengths :
         {std::vector<std::size_t>{frames, frames}, {frames - 5, frames + 3, frames, 1}}) {
      INFO(lengths.size() << " demos of about " << frames << " frames, blocks of " << block);
      const JobPlan job = random_plan(rng, lengths, 23, {});
      Difference diff;
      compare_with_host(backend, job, diff);
      CHECK(diff.points == job.retarget.point_count());
      CHECK(diff.max < 1e-5);
    }
  }
  CHECK(watch.messages() == 0);
}

TEST_CASE("GPU retarget with work-groups of several subgroups and of part of one", "[gpu]") {
  // 24 lanes: three subgroups of 8 on lavapipe share a work-group's clips; 4 lanes: part of a
  // subgroup, where retarget.comp reads each lane's own frame instead of broadcasting.
  const ValidationWatch watch;
  std::mt19937_64 rng(10);
  const JobPlan job = random_plan(rng, {7, 130, 2, 515}, 37, {});
  for (const std::uint32_t lanes : {24u, 4u}) {
    VulkanOptions options = options_for("", 3000);
    options.work_group_size = lanes;
    VulkanBackend backend(options);
    REQUIRE(backend.work_group_size() == lanes);
    INFO("work-group size " << lanes);
    Difference diff;
    compare_with_host(backend, job, diff);
    CHECK(diff.points == job.retarget.point_count());
    CHECK(diff.chunks > 1);
    CHECK(diff.max < 1e-5);
  }
  CHECK(watch.messages() == 0);
}
