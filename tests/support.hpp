#pragma once
// What tests need around the code under test: scratch directories, whole files, shell commands,
// what assimp makes of a BVH file, and the massreach binary run the way a user runs it.
#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <stdlib.h>
#include <sys/resource.h>
#include <sys/wait.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <regex>
#include <span>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include <glm/geometric.hpp>
#include <glm/gtc/quaternion.hpp>
#include <nlohmann/json.hpp>

#include "massreach/ik.hpp"
#include "massreach/io.hpp"
#include "massreach/job.hpp"

extern char** environ;

namespace massreach::test {

// Debian's assimp-testmodels takes, read in place.
inline const std::filesystem::path kBvhDir = MASSREACH_BVH_DIR;

// A fresh directory per instance (mkdtemp: unique even across parallel test processes), removed
// with everything in it.
class TempDir {
 public:
  TempDir() {
    std::string templ = (std::filesystem::temp_directory_path() / "massreach-test-XXXXXX").string();
    if (mkdtemp(templ.data()) == nullptr) throw std::runtime_error("mkdtemp failed: " + templ);
    path_ = templ;
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;

  const std::filesystem::path& path() const { return path_; }
  std::filesystem::path operator/(const std::string& name) const { return path_ / name; }

 private:
  std::filesystem::path path_;
};

// Whole files as bytes; a file that cannot be read or written throws, naming it.
inline std::string read_text(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(path.string() + ": cannot open for reading");
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// Every file under `dir` (relative path -> bytes): two results are byte-identical when these are.
inline std::map<std::string, std::string> directory_files(const std::filesystem::path& dir) {
  std::map<std::string, std::string> files;
  for (const auto& entry : std::filesystem::recursive_directory_iterator(dir)) {
    if (entry.is_regular_file()) {
      files[std::filesystem::relative(entry.path(), dir).string()] = read_text(entry.path());
    }
  }
  return files;
}

// Returns `path`, so a test can write a file where it passes it on.
inline std::filesystem::path write_text(const std::filesystem::path& path,
                                        const std::string& text) {
  std::ofstream out(path, std::ios::binary);
  out << text;
  if (!out.good()) throw std::runtime_error(path.string() + ": write failed");
  return path;
}

// `s` as one word for /bin/sh.
inline std::string shell_quote(const std::string& s) {
  std::string out = "'";
  for (const char c : s) out += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return out + "'";
}

struct ShellResult {
  int status = -1;     // exit status, -1 when killed by a signal
  std::string output;  // stdout and stderr together
};

// Runs `command` under /bin/sh. XDG_RUNTIME_DIR is set because assimp warns on stderr without it.
inline ShellResult run_shell(const std::string& command) {
  std::FILE* pipe =
      popen(("XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-/tmp} " + command + " 2>&1").c_str(), "r");
  if (pipe == nullptr) throw std::runtime_error("popen failed: " + command);
  ShellResult r;
  char buf[4096];
  std::size_t n = 0;
  while ((n = std::fread(buf, 1, sizeof buf, pipe)) > 0) r.output.append(buf, n);
  const int status = pclose(pipe);
  r.status = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

inline bool have_command(const std::string& name) {
  return run_shell("command -v " + shell_quote(name)).status == 0;
}

// What assimp makes of a BVH: `assimp info` counts, and from `assimp dump` the animation's length
// in ticks, its ticks per second and the key count of its first channel.
struct AssimpView {
  long nodes = 0, bones = 0, animations = 0, animation_channels = 0;
  double duration = 0, ticks_per_second = 0;
  long keys = 0;
};

// The first match's group 1 of `pattern` in `text`, or throws naming `what`.
inline std::string assimp_field(const std::string& text, const std::string& pattern,
                                const std::string& what) {
  std::smatch m;
  if (!std::regex_search(text, m, std::regex(pattern))) {
    throw std::runtime_error("assimp output has no " + what + ":\n" + text);
  }
  return m[1];
}

// Throws when assimp fails on the file or prints something other than expected.
inline AssimpView assimp_view(const std::filesystem::path& bvh) {
  const ShellResult info = run_shell("assimp info " + shell_quote(bvh.string()));
  if (info.status != 0) throw std::runtime_error("assimp info failed:\n" + info.output);
  // A figure `assimp info` prints, e.g. "Nodes:              38".
  const auto count = [&](const std::string& label) {
    return std::stol(assimp_field(info.output, label + ":\\s+(\\d+)", label));
  };
  AssimpView v;
  v.nodes = count("Nodes");
  v.bones = count("Bones");
  v.animations = count("Animations");
  v.animation_channels = count("Animation Channels");
  const TempDir scratch;
  const std::filesystem::path xml = scratch / "dump.assxml";
  const ShellResult dump =
      run_shell("assimp dump " + shell_quote(bvh.string()) + " " + shell_quote(xml.string()));
  if (dump.status != 0) throw std::runtime_error("assimp dump failed:\n" + dump.output);
  const std::string text = read_text(xml);
  v.duration = std::stod(assimp_field(text, "duration=\"([^\"]+)\"", "duration"));
  v.ticks_per_second = std::stod(assimp_field(text, "tick_cnt=\"([^\"]+)\"", "tick_cnt"));
  v.keys = std::stol(assimp_field(text, "KeyList num=\"(\\d+)\"", "KeyList"));
  return v;
}

// Jobs as the massreach.demos/1 and massreach.targets/1 files a user gives the CLI.
inline nlohmann::json json_vec3(const glm::dvec3& v) {
  return {v.x, v.y, v.z};
}

inline nlohmann::json json_quat(const glm::dquat& q) {
  return {q.w, q.x, q.y, q.z};
}

inline nlohmann::json demos_json(const DemoSet& set) {
  nlohmann::json doc = {{"format", "massreach.demos/1"}, {"up", json_vec3(set.up)}};
  for (const Demo& demo : set.demos) {
    nlohmann::json hand = nlohmann::json::array();
    for (const glm::dvec3& p : demo.hand) hand.push_back(json_vec3(p));
    doc["demos"].push_back({{"name", demo.name},
                            {"time", demo.time},
                            {"hand", hand},
                            {"shoulder", json_vec3(demo.shoulder)},
                            {"object",
                             {{"position", json_vec3(demo.object.position)},
                              {"orientation", json_quat(demo.object.orientation)}}}});
  }
  return doc;
}

inline nlohmann::json targets_json(const TargetSet& set) {
  nlohmann::json doc = {{"format", "massreach.targets/1"}};
  for (const Target& target : set.targets) {
    nlohmann::json t = {{"object",
                         {{"position", json_vec3(target.object.position)},
                          {"orientation", json_quat(target.object.orientation)}}}};
    if (target.shoulder) t["shoulder"] = json_vec3(*target.shoulder);
    if (target.hand) t["hand"] = json_vec3(*target.hand);
    if (target.actor) {
      t["actor"] = {{"position", json_vec3(target.actor->root_position)},
                    {"orientation", json_quat(target.actor->root_orientation)}};
    }
    doc["targets"].push_back(t);
  }
  return doc;
}

struct CliRun {
  int exit_code = -1;
  std::string output;  // stdout and stderr together
  long max_rss_kib = 0;
};

// A Vulkan validation message in the massreach binary's output fails the test.
inline void throw_on_validation_messages(const std::string& output) {
  if (output.find("massreach: vulkan validation") != std::string::npos) {
    throw std::runtime_error("Vulkan validation messages from massreach:\n" + output);
  }
}

// The massreach binary started in the background, stdin from /dev/null, stdout and stderr to a
// log. Spawned directly (no shell), so the memory is the binary's own, and with SIGINT and SIGTERM
// at their default dispositions (a child of a non-interactive shell would ignore SIGINT), so tests
// can interrupt it. A Vulkan validation message in its output fails the test (wait() throws).
class CliProcess {
 public:
  explicit CliProcess(const std::vector<std::string>& args) {
    std::vector<std::string> argv_storage{MASSREACH_CLI};
    argv_storage.insert(argv_storage.end(), args.begin(), args.end());
    std::vector<char*> argv;
    for (std::string& a : argv_storage) argv.push_back(a.data());
    argv.push_back(nullptr);
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_addopen(&actions, 1, log_.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    posix_spawn_file_actions_adddup2(&actions, 1, 2);
    posix_spawn_file_actions_addopen(&actions, 0, "/dev/null", O_RDONLY, 0);
    posix_spawnattr_t attr;
    posix_spawnattr_init(&attr);
    sigset_t defaults;
    sigemptyset(&defaults);
    sigaddset(&defaults, SIGINT);
    sigaddset(&defaults, SIGTERM);
    posix_spawnattr_setsigdefault(&attr, &defaults);
    posix_spawnattr_setflags(&attr, POSIX_SPAWN_SETSIGDEF);
    const int spawned = posix_spawn(&pid_, argv[0], &actions, &attr, argv.data(), environ);
    posix_spawn_file_actions_destroy(&actions);
    posix_spawnattr_destroy(&attr);
    if (spawned != 0) throw std::runtime_error(std::string("cannot start ") + MASSREACH_CLI);
  }
  ~CliProcess() {
    if (pid_ > 0) {
      ::kill(pid_, SIGKILL);
      waitpid(pid_, nullptr, 0);
    }
  }
  CliProcess(const CliProcess&) = delete;
  CliProcess& operator=(const CliProcess&) = delete;

  void signal(int sig) const { ::kill(pid_, sig); }
  pid_t pid() const { return pid_; }

  // Waits for the exit; exit_code is 128 + the signal number when a signal ended it.
  CliRun wait() {
    int status = 0;
    rusage usage{};
    wait4(pid_, &status, 0, &usage);
    pid_ = -1;
    CliRun run;
    run.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    run.max_rss_kib = usage.ru_maxrss;
    run.output = read_text(log_);
    throw_on_validation_messages(run.output);
    return run;
  }

 private:
  TempDir scratch_;
  std::filesystem::path log_ = scratch_ / "log.txt";
  pid_t pid_ = -1;
};

// Runs the massreach binary with `args` and reports what it did: exit code, output, and peak
// resident memory.
inline CliRun run_cli(const std::vector<std::string>& args) {
  return CliProcess(args).wait();
}

// Validation messages that tests provoked on purpose; tests/main.cpp fails the run when the
// layer reported more than these.
inline std::uint64_t g_expected_validation_messages = 0;

// One clip of a result directory, gathered from clips.json's tables and the clip_*.npy columns.
struct ResultClip {
  std::uint64_t index = 0, demo = 0, target = 0;
  std::uint64_t frame_offset = 0, frame_count = 0;
  double frame_time = 0.0;
  std::uint8_t flags = 0;
  // With IK: frames per status (converged, iteration cap, unreachable, limit-bound), the largest
  // error and the largest joint step between consecutive frames.
  std::uint32_t ik_counts[4] = {0, 0, 0, 0};
  float ik_max_error = 0.0f;
  float max_joint_step = 0.0f;
  std::string bvh;  // "bvh/clip_N.bvh", or empty when the clip has none
};

inline std::vector<ResultClip> read_result_clips(const std::filesystem::path& dir) {
  const nlohmann::json doc = nlohmann::json::parse(read_text(dir / "clips.json"));
  const nlohmann::json& job = doc["job"];
  const nlohmann::json& columns = job["clip_columns"];
  const std::uint64_t targets = job["target_count"];
  const std::uint64_t first_clip =
      doc.contains("shard") ? doc["shard"]["first_clip"].get<std::uint64_t>() : 0;
  const NpyArray offsets = read_npy(dir / columns["frame_offset"].get<std::string>());
  const NpyArray flags = read_npy(dir / columns["flags"].get<std::string>());
  const bool ik = columns.contains("ik_status_counts");
  const std::uint64_t bvh_clips =
      job.contains("bvh") ? job["bvh"]["clips"].get<std::uint64_t>() : 0;
  std::vector<ResultClip> clips(offsets.shape.at(0));
  for (std::uint64_t k = 0; k < clips.size(); ++k) {
    ResultClip& c = clips[k];
    c.index = first_clip + k;
    c.demo = c.index / targets;
    c.target = c.index % targets;
    c.frame_offset = offsets.uint64s()[k];
    c.frame_count = doc["demos"][c.demo]["frame_count"];
    c.frame_time = doc["demos"][c.demo]["frame_time"];
    c.flags = flags.bytes()[k];
    if (c.index < bvh_clips) c.bvh = "bvh/clip_" + std::to_string(c.index) + ".bvh";
  }
  if (!ik) return clips;
  const NpyArray counts = read_npy(dir / columns["ik_status_counts"].get<std::string>());
  const NpyArray max_error = read_npy(dir / columns["ik_max_error"].get<std::string>());
  const NpyArray max_step = read_npy(dir / columns["max_joint_step"].get<std::string>());
  for (std::uint64_t k = 0; k < clips.size(); ++k) {
    for (int s = 0; s < 4; ++s) clips[k].ik_counts[s] = counts.uint32s()[k * 4 + s];
    clips[k].ik_max_error = max_error.floats()[k];
    clips[k].max_joint_step = max_step.floats()[k];
  }
  return clips;
}

// A point uniformly in the cube [-extent, extent]^3.
inline glm::dvec3 random_point(std::mt19937_64& rng, double extent) {
  std::uniform_real_distribution<double> u(-extent, extent);
  return {u(rng), u(rng), u(rng)};
}

// A rotation uniformly distributed over SO(3) (a normalised 4-D Gaussian).
inline glm::dquat random_rotation(std::mt19937_64& rng) {
  std::normal_distribution<double> n;
  return glm::normalize(glm::dquat(n(rng), n(rng), n(rng), n(rng)));
}

// World position of the joint where chain DOF `dof` starts (its offset's end), by FK of the DOFs
// before it with that offset as the effector: the chain's own FK, apart from the solver.
inline glm::dvec3 dof_joint_position(const ChainModel& chain, std::uint32_t dof,
                                     const glm::dmat4& base, std::span<const double> q) {
  ChainModel upper;
  upper.dofs.assign(chain.dofs.begin(), chain.dofs.begin() + dof);
  upper.effector_offset = chain.dofs[dof].offset;
  return effector_position(upper, base, q.first(dof));
}

}  // namespace massreach::test
