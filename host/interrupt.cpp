#include "massreach/interrupt.hpp"

#include <signal.h>

#include <csignal>
#include <cstring>
#include <string>

namespace massreach {

namespace {

volatile std::sig_atomic_t g_signal = 0;

void on_signal(int signal) {
  g_signal = signal;
}

std::string signal_name(int signal) {
  if (signal == SIGINT) return "SIGINT";
  if (signal == SIGTERM) return "SIGTERM";
  std::string name = "signal ";
  name += std::to_string(signal);
  return name;
}

}  // namespace

Interrupted::Interrupted(int signal)
    : Error("interrupted by " + signal_name(signal)), signal_(signal) {}

void install_interrupt_handlers() {
  for (const int signal : {SIGINT, SIGTERM}) {
    struct sigaction old {};
    sigaction(signal, nullptr, &old);
    if (old.sa_handler == SIG_IGN) continue;
    struct sigaction action {};
    action.sa_handler = &on_signal;
    sigemptyset(&action.sa_mask);
    // SA_RESTART: reads and writes in flight finish; SA_RESETHAND: a second signal is not caught.
    action.sa_flags = SA_RESTART | SA_RESETHAND;
    sigaction(signal, &action, nullptr);
  }
}

int pending_interrupt() {
  return g_signal;
}

void throw_if_interrupted() {
  if (g_signal != 0) throw Interrupted(g_signal);
}

}  // namespace massreach
