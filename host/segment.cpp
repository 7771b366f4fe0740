// Reach segmentation of a take's effector path (README.md, "Takes"): Gaussian smoothing, the speed
// profile and the shoulder-to-effector extension.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>

#include <glm/geometric.hpp>

#include "massreach/error.hpp"
#include "massreach/take.hpp"

namespace massreach {

namespace {

// Slower than this (m/s) the hand is at rest: a reach ends there at the latest.
constexpr double kStill = 1e-3;

// Gaussian smoothing with standard deviation `sigma` frames; near the ends the weights that fall
// outside are dropped and the rest renormalised, so the ends are not pulled toward zero.
std::vector<glm::dvec3> smooth(const std::vector<glm::dvec3>& path, double sigma) {
  if (sigma <= 0.0) return path;
  const auto radius = static_cast<std::ptrdiff_t>(std::ceil(3.0 * sigma));
  std::vector<double> kernel(static_cast<std::size_t>(2 * radius + 1));
  for (std::ptrdiff_t k = -radius; k <= radius; ++k) {
    const double x = static_cast<double>(k) / sigma;
    kernel[static_cast<std::size_t>(k + radius)] = std::exp(-0.5 * x * x);
  }
  const auto n = static_cast<std::ptrdiff_t>(path.size());
  std::vector<glm::dvec3> out(path.size());
  for (std::ptrdiff_t i = 0; i < n; ++i) {
    glm::dvec3 sum(0.0);
    double weight = 0.0;
    for (std::ptrdiff_t k = std::max(-radius, -i); k <= std::min(radius, n - 1 - i); ++k) {
      const double w = kernel[static_cast<std::size_t>(k + radius)];
      sum += w * path[static_cast<std::size_t>(i + k)];
      weight += w;
    }
    out[static_cast<std::size_t>(i)] = sum / weight;
  }
  return out;
}

std::string number(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.3g", v);
  return buf;
}

void check_rule(double value, bool ok, const char* option, const char* expected) {
  if (!std::isfinite(value) || !ok) {
    throw InputError(option, number(value), std::string("expected ") + expected);
  }
}

void check_rules(const SegmentRules& r) {
  check_rule(r.smoothing, r.smoothing >= 0.0, "--smoothing", "seconds >= 0");
  check_rule(r.start_fraction, r.start_fraction > 0.0 && r.start_fraction < 1.0, "--start-fraction",
             "a fraction between 0 and 1");
  check_rule(r.min_peak_speed, r.min_peak_speed > 0.0, "--min-peak-speed", "m/s > 0");
  check_rule(r.min_duration, r.min_duration >= 0.0, "--min-duration", "seconds >= 0");
  check_rule(r.min_path, r.min_path >= 0.0, "--min-path", "metres >= 0");
  check_rule(r.min_extension, true, "--min-extension", "a finite number of metres");
  check_rule(r.min_displacement, r.min_displacement >= 0.0, "--min-displacement", "metres >= 0");
}

}  // namespace

SegmentProfile segment_profile(const TakeSamples& samples, const SegmentRules& rules) {
  check_rules(rules);
  const double dt = samples.frame_time;
  const double sigma = rules.smoothing / dt;
  SegmentProfile p;
  p.effector = smooth(samples.effector, sigma);
  const std::vector<glm::dvec3> shoulder = smooth(samples.shoulder, sigma);
  const std::size_t n = p.effector.size();
  p.speed.resize(n, 0.0);
  p.extension.resize(n, 0.0);
  for (std::size_t i = 0; i < n; ++i) {
    p.extension[i] = glm::distance(p.effector[i], shoulder[i]);
    if (n < 2) continue;
    // Central differences inside, one-sided at the ends.
    const std::size_t a = i == 0 ? 0 : i - 1;
    const std::size_t b = i + 1 == n ? i : i + 1;
    p.speed[i] = glm::distance(p.effector[b], p.effector[a]) / (static_cast<double>(b - a) * dt);
  }
  return p;
}

std::vector<FrameRange> segment_reaches(const SegmentProfile& profile, double frame_time,
                                        const SegmentRules& rules, const std::string& file) {
  check_rules(rules);
  const std::vector<double>& speed = profile.speed;
  const std::size_t n = speed.size();
  // Local maxima of speed (the first frame of a plateau), fastest first.
  std::vector<std::size_t> peaks;
  for (std::size_t i = 1; i + 1 < n; ++i) {
    if (speed[i] > speed[i - 1] && speed[i] >= speed[i + 1]) peaks.push_back(i);
  }
  std::stable_sort(peaks.begin(), peaks.end(),
                   [&](std::size_t a, std::size_t b) { return speed[a] > speed[b]; });

  // Each candidate claims its frames, so a slower peak inside a faster movement is not a second
  // candidate.
  std::vector<bool> claimed(n, false);
  std::vector<FrameRange> reaches;
  std::size_t candidates = 0, short_duration = 0, short_path = 0, no_extension = 0,
              no_displacement = 0;
  double fastest = 0.0;
  for (const std::size_t k : peaks) {
    fastest = std::max(fastest, speed[k]);
    if (claimed[k] || speed[k] < rules.min_peak_speed) continue;
    const double threshold = rules.start_fraction * speed[k];
    // Back to where the speed rose above the threshold, or to the speed minimum before the
    // peak when the movement runs on from another without slowing that much.
    std::size_t a = k;
    while (a > 0 && !claimed[a - 1] && speed[a - 1] >= threshold && speed[a - 1] < speed[a]) --a;
    // On to the speed minimum that follows, or to where the hand is still.
    std::size_t b = k;
    while (b + 1 < n && !claimed[b + 1] && speed[b + 1] < speed[b] && speed[b] > kStill) ++b;
    std::fill(claimed.begin() + static_cast<std::ptrdiff_t>(a),
              claimed.begin() + static_cast<std::ptrdiff_t>(b) + 1, true);
    ++candidates;

    double path = 0.0;
    for (std::size_t i = a; i < b; ++i) {
      path += glm::distance(profile.effector[i + 1], profile.effector[i]);
    }
    if (static_cast<double>(b - a) * frame_time < rules.min_duration) {
      ++short_duration;
    } else if (path < rules.min_path) {
      ++short_path;
    } else if (profile.extension[b] - profile.extension[a] < rules.min_extension) {
      ++no_extension;
    } else if (glm::distance(profile.effector[b], profile.effector[a]) < rules.min_displacement) {
      ++no_displacement;
    } else {
      reaches.push_back({a, b});
    }
  }
  if (reaches.empty()) {
    std::string what = "no reach found: ";
    if (candidates == 0) {
      what += "no speed peak reaches --min-peak-speed " + number(rules.min_peak_speed) +
              " m/s (the fastest is " + number(fastest) + " m/s)";
    } else {
      what +=
          std::to_string(candidates) + " candidate(s) rejected: " + std::to_string(short_duration) +
          " shorter than --min-duration " + number(rules.min_duration) + " s, " +
          std::to_string(short_path) + " with a path below --min-path " + number(rules.min_path) +
          " m, " + std::to_string(no_extension) + " extending the arm less than --min-extension " +
          number(rules.min_extension) + " m, " + std::to_string(no_displacement) +
          " moving less than --min-displacement " + number(rules.min_displacement) + " m";
    }
    throw InputError(file, "segmentation", what);
  }
  std::sort(reaches.begin(), reaches.end(),
            [](const FrameRange& x, const FrameRange& y) { return x.first < y.first; });
  return reaches;
}

}  // namespace massreach
