// Internals of the Vulkan backend that need host/vk: the device ranking on made-up devices, the
// validation message counter on a real validation error and a real synchronization hazard, and a
// lost device injected at submission. The one test file that includes Vulkan-Hpp (through
// vk/context.hpp).
#include <array>

#include <catch2/catch.hpp>

#include "massreach/backend.hpp"
#include "massreach/defaults.hpp"
#include "massreach/engine.hpp"
#include "massreach/vulkan.hpp"
#include "support.hpp"
#include "vk/context.hpp"
#include "vk/resources.hpp"
#include "vk/vulkan_backend.hpp"

using namespace massreach;
using massreach::test::directory_files;
using massreach::test::TempDir;
namespace fs = std::filesystem;

namespace {

int g_submissions_before_loss = 0;

bool lose_device_after_some() {
  return --g_submissions_before_loss < 0;
}

std::vector<DeviceInfo> fake_devices() {
  std::vector<DeviceInfo> devices;
  const std::vector<std::pair<std::string, std::string>> spec{
      {"llvmpipe (LLVM 15)", "CPU"},    {"Intel Iris Xe", "integrated GPU"},
      {"NVIDIA H100", "discrete GPU"},  {"AMD Radeon Pro", "discrete GPU"},
      {"Old Discrete", "discrete GPU"}, {"NoCompute Discrete", "discrete GPU"},
      {"virtio-gpu", "virtual GPU"}};
  for (std::uint32_t i = 0; i < spec.size(); ++i) {
    DeviceInfo d;
    d.index = i;
    d.name = spec[i].first;
    d.type = spec[i].second;
    devices.push_back(d);
  }
  return devices;
}

const std::vector<std::string> kUnusable{"", "", "", "", "Vulkan 1.0 only", "no compute queue", ""};

}  // namespace

TEST_CASE("device ranking: discrete > integrated > virtual > CPU, with reasons", "[cpu][vulkan]") {
  auto devices = fake_devices();
  REQUIRE(vkx::choose_device(devices, kUnusable, "") == 2);
  CHECK(devices[2].chosen);
  CHECK(devices[2].reason == "chosen: discrete GPU, the highest-ranked usable device");
  CHECK(devices[0].reason == "passed over: CPU ranks below discrete GPU 2 \"NVIDIA H100\"");
  CHECK(devices[1].reason ==
        "passed over: integrated GPU ranks below discrete GPU 2 \"NVIDIA H100\"");
  CHECK(devices[3].reason == "passed over: ranks the same as 2 \"NVIDIA H100\", which comes first");
  CHECK(devices[4].reason == "passed over: Vulkan 1.0 only");
  CHECK(devices[5].reason == "passed over: no compute queue");
  CHECK(devices[6].reason == "passed over: virtual GPU ranks below discrete GPU 2 \"NVIDIA H100\"");
  for (std::size_t i = 0; i < devices.size(); ++i) CHECK(devices[i].chosen == (i == 2));

  // Without the discrete GPUs the integrated one wins, then the virtual one, then the CPU.
  std::vector<std::string> unusable = kUnusable;
  unusable[2] = unusable[3] = "no compute queue";
  devices = fake_devices();
  CHECK(vkx::choose_device(devices, unusable, "") == 1);
  unusable[1] = "no compute queue";
  devices = fake_devices();
  CHECK(vkx::choose_device(devices, unusable, "") == 6);
  unusable[6] = "Vulkan 1.0 only";
  devices = fake_devices();
  CHECK(vkx::choose_device(devices, unusable, "") == 0);
  CHECK(devices[0].reason == "chosen: CPU, the highest-ranked usable device");
  unusable[0] = "Vulkan 1.0 only";
  devices = fake_devices();
  CHECK_THROWS_AS(vkx::choose_device(devices, unusable, ""), VulkanUnavailable);
}

TEST_CASE("device override by name or index, and overrides that match nothing", "[cpu][vulkan]") {
  auto devices = fake_devices();
  CHECK(vkx::choose_device(devices, kUnusable, "iNtEl") == 1);
  CHECK(devices[1].reason == "chosen: matches the device override \"iNtEl\" (by name)");
  CHECK(devices[2].reason == "passed over: does not match the override \"iNtEl\"");
  devices = fake_devices();
  CHECK(vkx::choose_device(devices, kUnusable, "0") == 0);
  CHECK(devices[0].reason == "chosen: matches the device override \"0\" (by index)");
  // A name matching several devices picks the best-ranked among them.
  devices = fake_devices();
  CHECK(vkx::choose_device(devices, kUnusable, "e") == 3);  // AMD: the only usable discrete "e"
  devices = fake_devices();
  CHECK_THROWS_WITH(vkx::choose_device(devices, kUnusable, "Old"),
                    Catch::Contains("matches only devices that cannot run massreach") &&
                        Catch::Contains("Vulkan 1.0 only"));
  devices = fake_devices();
  try {
    vkx::choose_device(devices, kUnusable, "quantum");
    FAIL("override matched");
  } catch (const VulkanUnavailable&) {
    FAIL("a bad override is not \"Vulkan unavailable\"");
  } catch (const Error& e) {
    const std::string what = e.what();
    CHECK(what.find("matches no device") != std::string::npos);
    for (const DeviceInfo& d : fake_devices()) CHECK(what.find(d.name) != std::string::npos);
  }
  devices = fake_devices();
  CHECK_THROWS_WITH(vkx::choose_device(devices, kUnusable, "7"),
                    Catch::Contains("matches no device"));
}

TEST_CASE("the validation counter counts a deliberate validation error", "[gpu]") {
  VulkanOptions options;
  options.validation = true;
  const vkx::Context context(options);
  if (!context.validation_enabled()) {
    WARN("VK_LAYER_KHRONOS_validation is not installed: nothing to count");
    return;
  }
  const std::uint64_t before = vulkan_validation_messages();
  // A buffer without usage flags breaks VUID-VkBufferCreateInfo-usage-requiredbitmask; drivers
  // still create it, so only the layer notices.
  const vk::raii::Buffer buffer(context.device(), vk::BufferCreateInfo{.size = 16});
  CHECK(vulkan_validation_messages() > before);
  test::g_expected_validation_messages += vulkan_validation_messages() - before;
}

TEST_CASE("synchronization validation sees two writes to one buffer without a barrier", "[gpu]") {
#ifdef MASSREACH_SANITIZED
  // The layer's synchronization validation leaves ~4 KB it never frees, and the loader dlclose()s
  // the layer at vkDestroyInstance, so LeakSanitizer reports them from an unnamed module that no
  // suppression can match. The plain build's run checks this.
  WARN("skipped in the sanitizer build: the validation layer's own leaks cannot be suppressed");
  return;
#endif
  VulkanOptions options;
  options.validation = true;
  const vkx::Context context(options);
  if (!context.validation_enabled()) {
    WARN("VK_LAYER_KHRONOS_validation is not installed: nothing to count");
    return;
  }
  const std::array<vk::DeviceSize, 1> sizes{256};
  const vkx::BufferArena arena(context, sizes, vkx::MemoryUse::Readback);
  vkx::Submission submission(context);
  const auto two_fills = [&](bool barrier) {
    const std::uint64_t before = vulkan_validation_messages();
    const vk::raii::CommandBuffer& cmd = submission.begin();
    cmd.fillBuffer(arena.buffer(0), 0, VK_WHOLE_SIZE, 1u);
    if (barrier) {
      const vk::MemoryBarrier write_then_write{.srcAccessMask = vk::AccessFlagBits::eTransferWrite,
                                               .dstAccessMask = vk::AccessFlagBits::eTransferWrite};
      cmd.pipelineBarrier(vk::PipelineStageFlagBits::eTransfer,
                          vk::PipelineStageFlagBits::eTransfer, {}, write_then_write, nullptr,
                          nullptr);
    }
    cmd.fillBuffer(arena.buffer(0), 0, VK_WHOLE_SIZE, 2u);
    submission.submit_and_wait();
    return vulkan_validation_messages() - before;
  };
  // The control first: with the barrier the same two writes are clean.
  CHECK(two_fills(true) == 0);
  const std::uint64_t hazards = two_fills(false);
  CHECK(hazards > 0);  // SYNC-HAZARD-WRITE-AFTER-WRITE
  test::g_expected_validation_messages += hazards;
}

TEST_CASE("a lost device ends the job with its error and leaves the earlier result whole",
          "[gpu]") {
  const TempDir dir;
  const JobPlan plan = random_reach_plan(20, 30, 1);
  RunOptions options;
  options.out_dir = dir / "out";
  options.max_chunk_points = 200;
  run_job(plan, *make_cpu_backend(1), options);
  const auto earlier = directory_files(dir / "out");

  VulkanBackend backend(VulkanOptions{});
  g_submissions_before_loss = 2;
  vkx::Submission::set_fault_hook_for_testing(&lose_device_after_some);
  try {
    run_job(plan, backend, options);
    FAIL("the job ran through a lost device");
  } catch (const VulkanError& e) {
    CHECK(e.result() == "ErrorDeviceLost");
    CHECK_THAT(e.what(), Catch::Contains("vkQueueSubmit"));
  }
  vkx::Submission::set_fault_hook_for_testing(nullptr);
  CHECK(g_submissions_before_loss < 0);  // it failed mid-job, after two chunks
  CHECK(directory_files(dir / "out") == earlier);
  CHECK_FALSE(fs::exists(dir / "out.partial"));
}
