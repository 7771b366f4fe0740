#pragma once
// SIGINT and SIGTERM as a request to stop: the handler only sets a flag, and long loops call
// throw_if_interrupted() at points where stopping is clean (run_job: once per chunk), so the
// exception unwinds through the RAII owners that remove what the run made.
#include "massreach/error.hpp"

namespace massreach {

class Interrupted : public Error {
 public:
  explicit Interrupted(int signal);
  int signal() const { return signal_; }
  // The shell's convention: 128 + the signal number (130 for SIGINT, 143 for SIGTERM).
  int exit_code() const { return 128 + signal_; }

 private:
  int signal_;
};

// Installs the flag-setting handlers for SIGINT and SIGTERM (once per process). A signal that was
// ignored when the process started (a background job of a non-interactive shell, nohup) stays
// ignored. After the first signal the default action is back, so a second one ends the process at
// once.
void install_interrupt_handlers();

// The signal received since the handlers were installed, 0 if none.
int pending_interrupt();

// Throws Interrupted when a signal has arrived.
void throw_if_interrupted();

}  // namespace massreach
