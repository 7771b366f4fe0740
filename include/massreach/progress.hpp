#pragma once
// Progress of a long job, as a user watches it: a bar redrawn in place on a terminal, plain lines
// (every 10% or every 10 s) when the output goes to a file or a pipe.
#include <cstdio>

#include "massreach/engine.hpp"

namespace massreach {

class ProgressPrinter {
 public:
  // `terminal`: redraw one line in place; otherwise append plain lines.
  ProgressPrinter(std::FILE* out, bool terminal) : out_(out), terminal_(terminal) {}
  void update(const ProgressUpdate& p);
  // Ends the bar's line on a terminal, so what follows starts on its own.
  void finish();

 private:
  std::FILE* out_;
  bool terminal_;
  bool drawn_ = false;
  double last_seconds_ = 0.0;
  std::uint64_t last_decile_ = 0;
};

}  // namespace massreach
