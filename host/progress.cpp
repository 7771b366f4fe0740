#include "massreach/progress.hpp"

#include <cmath>
#include <string>

namespace massreach {

namespace {

constexpr double kRedrawSeconds = 0.1;      // on a terminal
constexpr double kPlainLineSeconds = 10.0;  // otherwise, besides every 10%
constexpr int kBarWidth = 30;

std::string clock_text(double seconds) {
  const auto s = static_cast<long long>(std::llround(std::max(seconds, 0.0)));
  char text[32];
  if (s >= 3600) {
    std::snprintf(text, sizeof text, "%lld:%02lld:%02lld", s / 3600, s / 60 % 60, s % 60);
  } else {
    std::snprintf(text, sizeof text, "%lld:%02lld", s / 60, s % 60);
  }
  return text;
}

// "1234/5000 clips (24%), 1.2e+06 frames/s, elapsed 0:02, ETA 0:06"
std::string status_text(const ProgressUpdate& p) {
  const double fraction =
      p.clips_total > 0 ? static_cast<double>(p.clips_done) / static_cast<double>(p.clips_total)
                        : 1.0;
  const double rate = p.seconds > 0.0 ? static_cast<double>(p.points_done) / p.seconds : 0.0;
  const double eta = fraction > 0.0 ? p.seconds * (1.0 - fraction) / fraction : 0.0;
  char text[160];
  std::snprintf(text, sizeof text, "%llu/%llu clips (%3.0f%%), %.3g frames/s, elapsed %s, ETA %s",
                static_cast<unsigned long long>(p.clips_done),
                static_cast<unsigned long long>(p.clips_total), 100.0 * fraction, rate,
                clock_text(p.seconds).c_str(), clock_text(eta).c_str());
  return text;
}

}  // namespace

void ProgressPrinter::update(const ProgressUpdate& p) {
  const bool done = p.clips_done >= p.clips_total;
  if (terminal_) {
    if (!done && p.seconds - last_seconds_ < kRedrawSeconds) return;
    const std::uint64_t filled =
        p.clips_total > 0 ? p.clips_done * kBarWidth / p.clips_total : kBarWidth;
    std::string bar(filled, '#');
    bar.append(kBarWidth - filled, '-');
    // \r returns to the line start, \033[K clears what a longer earlier line left.
    std::fprintf(out_, "\r[%s] %s\033[K", bar.c_str(), status_text(p).c_str());
    drawn_ = true;
  } else {
    const std::uint64_t decile = p.clips_total > 0 ? p.clips_done * 10 / p.clips_total : 10;
    if (decile <= last_decile_ && p.seconds - last_seconds_ < kPlainLineSeconds) return;
    last_decile_ = decile;
    std::fprintf(out_, "progress: %s\n", status_text(p).c_str());
  }
  last_seconds_ = p.seconds;
  std::fflush(out_);
}

void ProgressPrinter::finish() {
  if (terminal_ && drawn_) std::fprintf(out_, "\n");
  drawn_ = false;
}

}  // namespace massreach
