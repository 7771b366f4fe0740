#include "cpu/reach_map.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <deque>
#include <mutex>
#include <utility>

#include <glm/mat3x3.hpp>

#include "cpu/ik_solver.hpp"
#include "cpu/parallel.hpp"

namespace massreach {

namespace {

// A uniform double in [0, 1) from a counter (splitmix64): sample i's postures are the same on any
// number of threads.
double uniform(std::uint64_t counter) {
  std::uint64_t z = counter + 0x9e3779b97f4a7c15ull;
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
  z ^= z >> 31;
  return double(z >> 11) * 0x1.0p-53;
}

// What the map depends on: each DOF's offset, axis and limits, and the effector's offset.
std::vector<double> map_key(const ChainModel& chain) {
  std::vector<double> key;
  for (const ChainDof& dof : chain.dofs) {
    key.insert(key.end(),
               {dof.offset.x, dof.offset.y, dof.offset.z, double(dof.axis), dof.lower, dof.upper});
  }
  key.insert(key.end(),
             {chain.effector_offset.x, chain.effector_offset.y, chain.effector_offset.z});
  return key;
}

}  // namespace

ReachMap::ReachMap(const ChainModel& chain, unsigned threads) {
  const double reach = chain_reach(chain);
  cell_ = kReachMapCell * reach;
  // The effector stays within reach of the first joint: a cell's margin on each side.
  cells_ = 2 * int(std::ceil(1.0 / kReachMapCell)) + 2;
  corner_ = chain.dofs.front().offset - glm::dvec3(0.5 * cells_ * cell_);
  occupied_.assign(std::size_t(cells_) * std::size_t(cells_) * std::size_t(cells_), 0);

  const std::size_t n = chain.dofs.size();
  std::vector<std::int64_t> cell_of(kReachMapSamples);
  parallel_for(
      kReachMapSamples, resolve_thread_count(threads), [&](std::uint64_t begin, std::uint64_t end) {
        std::array<double, kMaxChainDofs> q{};
        for (std::uint64_t i = begin; i < end; ++i) {
          for (std::size_t k = 0; k < n; ++k) {
            const ChainDof& dof = chain.dofs[k];
            const std::uint64_t counter = (i * kMaxChainDofs + k) * 2;
            const double pick = uniform(counter);
            q[k] = pick < kReachMapOnLimit ? dof.lower
                   : pick < 2 * kReachMapOnLimit
                       ? dof.upper
                       : dof.lower + uniform(counter + 1) * (dof.upper - dof.lower);
          }
          cell_of[i] = offset(glm::floor(
              (detail::forward<double>(chain, q.data(), nullptr, nullptr) - corner_) / cell_));
        }
      });
  for (const std::int64_t c : cell_of) {
    if (c >= 0) occupied_[std::size_t(c)] = 1;
  }
}

std::int64_t ReachMap::offset(const glm::dvec3& index) const {
  // Written so that a non-finite index, which compares false, is outside too.
  const bool inside = glm::all(glm::greaterThanEqual(index, glm::dvec3(0.0))) &&
                      glm::all(glm::lessThan(index, glm::dvec3(cells_)));
  return inside ? (std::int64_t(index.z) * cells_ + std::int64_t(index.y)) * cells_ +
                      std::int64_t(index.x)
                : -1;
}

bool ReachMap::near(const glm::dmat4& base, const glm::dvec3& target) const {
  const glm::dvec3 index = glm::floor((in_base_frame(base, target) - corner_) / cell_);
  for (int dz = -1; dz <= 1; ++dz) {
    for (int dy = -1; dy <= 1; ++dy) {
      for (int dx = -1; dx <= 1; ++dx) {
        const std::int64_t at = offset(index + glm::dvec3(dx, dy, dz));
        if (at >= 0 && occupied_[std::size_t(at)]) return true;
      }
    }
  }
  return false;
}

std::shared_ptr<const ReachMap> reach_map(const ChainModel& chain) {
  // A test suite builds many chains and a job one: the last few suffice.
  constexpr std::size_t kKept = 4;
  static std::mutex mutex;
  static std::deque<std::pair<std::vector<double>, std::shared_ptr<const ReachMap>>> kept;
  std::vector<double> key = map_key(chain);
  const std::lock_guard<std::mutex> lock(mutex);
  for (const auto& [k, map] : kept) {
    if (k == key) return map;
  }
  auto map = std::make_shared<const ReachMap>(chain);
  kept.emplace_front(std::move(key), map);
  if (kept.size() > kKept) kept.pop_back();
  return map;
}

}  // namespace massreach
