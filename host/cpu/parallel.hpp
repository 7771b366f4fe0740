#pragma once
// Splits [0, count) into one contiguous range per thread and runs them in parallel.
#include <algorithm>
#include <cstdint>
#include <exception>
#include <thread>
#include <vector>

namespace massreach {

inline unsigned resolve_thread_count(unsigned requested) {
  if (requested != 0) return requested;
  return std::max(1u, std::thread::hardware_concurrency());
}

// fn(begin, end) runs on up to `threads` threads; the first exception is rethrown here.
template <typename Fn>
void parallel_for(std::uint64_t count, unsigned threads, const Fn& fn) {
  const std::uint64_t workers = std::min<std::uint64_t>(threads, count);
  if (workers <= 1) {
    if (count > 0) fn(std::uint64_t{0}, count);
    return;
  }
  std::vector<std::thread> pool;
  std::vector<std::exception_ptr> errors(workers);
  for (std::uint64_t w = 0; w < workers; ++w) {
    pool.emplace_back([&, w] {
      try {
        fn(count * w / workers, count * (w + 1) / workers);
      } catch (...) {
        errors[w] = std::current_exception();
      }
    });
  }
  for (std::thread& t : pool) t.join();
  for (const std::exception_ptr& e : errors) {
    if (e) std::rethrow_exception(e);
  }
}

}  // namespace massreach
