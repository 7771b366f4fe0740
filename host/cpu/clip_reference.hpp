#pragma once

#include <span>

#include "massreach/backend.hpp"
#include "massreach/ik.hpp"

namespace massreach {

// A clip's per-frame IK results (solve_clip's `solves`) as ClipReference's columns.
inline void store_solves(std::span<const FrameSolve> solves, ClipReference& out) {
  out.ik_error.resize(solves.size());
  out.ik_orientation_error.resize(solves.size());
  out.ik_status.resize(solves.size());
  out.ik_iterations.resize(solves.size());
  out.ik_solved_from.resize(solves.size());
  for (std::size_t f = 0; f < solves.size(); ++f) {
    out.ik_error[f] = solves[f].error;
    out.ik_orientation_error[f] = solves[f].orientation_error;
    out.ik_status[f] = solves[f].status;
    out.ik_iterations[f] = solves[f].iterations;
    out.ik_solved_from[f] = solves[f].from;
  }
}

}  // namespace massreach
