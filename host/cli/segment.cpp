// massreach segment: a motion-capture take cut into reaches, written as massreach.demos/1.
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <glm/geometric.hpp>

#include "cli/command.hpp"
#include "massreach/error.hpp"
#include "massreach/io.hpp"
#include "massreach/take.hpp"

namespace massreach::cli {
namespace {

struct SegmentArgs {
  std::string take;
  std::string out = "demos.json";
  std::string effector;
  std::string shoulder;
  std::string units = "m";
  std::string frames;
  std::string objects;
  std::string profile;
  SegmentRules rules;
};

// Per frame: the profiles segmentation saw and the reach each frame belongs to (-1: none), for
// scripts/plot_segments.py.
void write_profile(const std::string& path, const SegmentProfile& profile, double frame_time,
                   const std::vector<FrameRange>& ranges) {
  std::vector<int> reach(profile.speed.size(), -1);
  for (std::size_t r = 0; r < ranges.size(); ++r) {
    for (std::uint64_t f = ranges[r].first; f <= ranges[r].last; ++f) {
      reach[f] = static_cast<int>(r);
    }
  }
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << "frame,time,speed,extension,reach\n";
  char line[128];
  for (std::size_t f = 0; f < reach.size(); ++f) {
    std::snprintf(line, sizeof line, "%zu,%.6f,%.6f,%.6f,%d\n", f,
                  static_cast<double>(f) * frame_time, profile.speed[f], profile.extension[f],
                  reach[f]);
    out << line;
  }
  out.flush();
  if (!out) throw Error("--profile " + path + ": write failed");
}

int run_segment(const SegmentArgs& args) {
  TakeJoints joints{args.effector, args.shoulder, parse_units(args.units, "--units")};
  std::optional<FrameRange> frames;
  if (!args.frames.empty()) frames = parse_frame_range(args.frames, "--frames");
  std::vector<ObjectPose> objects;
  if (!args.objects.empty()) {
    for (const Target& target : read_targets(args.objects).targets) {
      objects.push_back(target.object);
    }
  }

  const TakeSamples samples = sample_take(read_bvh(args.take), args.take, joints);
  const SegmentProfile profile = segment_profile(samples, args.rules);
  const std::vector<FrameRange> ranges =
      frames ? std::vector<FrameRange>{*frames}
             : segment_reaches(profile, samples.frame_time, args.rules, args.take);
  const DemoSet demos = take_demos(samples, ranges, args.take,
                                   args.objects.empty() ? nullptr : &objects, args.objects);
  if (!args.profile.empty()) write_profile(args.profile, profile, samples.frame_time, ranges);
  write_demos(args.out, demos);

  std::printf("massreach: %s: %zu frames at %.4g Hz -> %zu reach(es) in %s\n", args.take.c_str(),
              samples.effector.size(), 1.0 / samples.frame_time, demos.demos.size(),
              args.out.c_str());
  for (std::size_t r = 0; r < ranges.size(); ++r) {
    const FrameRange range = ranges[r];
    double path = 0.0;
    double peak = 0.0;
    for (std::uint64_t f = range.first; f < range.last; ++f) {
      path += glm::distance(profile.effector[f + 1], profile.effector[f]);
      peak = std::max(peak, profile.speed[f]);
    }
    std::printf("  %-28s %.3f s, path %.3f m, extension %+.3f m, peak speed %.2f m/s\n",
                demos.demos[r].name.c_str(),
                static_cast<double>(range.last - range.first) * samples.frame_time, path,
                profile.extension[range.last] - profile.extension[range.first], peak);
  }
  return 0;
}

}  // namespace

Command add_segment_command(CLI::App& app) {
  auto args = std::make_shared<SegmentArgs>();
  CLI::App* cmd = app.add_subcommand(
      "segment", "Cut a motion-capture take (BVH) into reaches, written as massreach.demos/1");
  cmd->add_option("take", args->take, "BVH take")->required();
  cmd->add_option("--out", args->out, "massreach.demos/1 file to write")->capture_default_str();
  cmd->add_option("--effector", args->effector,
                  "Joint the hand path follows (default: the right arm of a known naming scheme)");
  cmd->add_option("--shoulder", args->shoulder,
                  "Shoulder joint, an ancestor of the effector (default: as --effector)");
  cmd->add_option("--units", args->units, "Metres per BVH unit: m, cm, mm, inch or a number")
      ->capture_default_str();
  cmd->add_option("--frames", args->frames, "A:B: this one range (B inclusive), no segmentation");
  cmd->add_option("--objects", args->objects,
                  "massreach.targets/1 file: the object of entry i is reach i's (one per reach)");
  cmd->add_option("--profile", args->profile,
                  "CSV of the smoothed speed and extension per frame and each frame's reach");
  SegmentRules& r = args->rules;
  cmd->add_option("--smoothing", r.smoothing, "Gaussian smoothing of the path, sigma (s)")
      ->capture_default_str();
  cmd->add_option("--start-fraction", r.start_fraction,
                  "A reach starts where speed rises above this fraction of its peak")
      ->capture_default_str();
  cmd->add_option("--min-peak-speed", r.min_peak_speed, "Slowest speed peak of a reach (m/s)")
      ->capture_default_str();
  cmd->add_option("--min-duration", r.min_duration, "Shortest reach (s)")->capture_default_str();
  cmd->add_option("--min-path", r.min_path, "Shortest path along a reach (m)")
      ->capture_default_str();
  cmd->add_option("--min-extension", r.min_extension,
                  "Least gain in shoulder-to-effector distance (m; negative allows retractions)")
      ->capture_default_str();
  cmd->add_option("--min-displacement", r.min_displacement,
                  "Least distance from a reach's start point to its end point (m)")
      ->capture_default_str();
  return {cmd, [args] { return run_segment(*args); }};
}

}  // namespace massreach::cli
