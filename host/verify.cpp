// The comparison rules of include/massreach/verify.hpp, and the three ways in: a backend's chunks
// against the independent reference, a finished result against it, two results.
#include "massreach/verify.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <span>

#include <glm/geometric.hpp>
#include <nlohmann/json.hpp>

#include "io/job_json.hpp"
#include "massreach/error.hpp"
#include "massreach/reference.hpp"
#include "massreach/result.hpp"

namespace massreach {

namespace fs = std::filesystem;
using nlohmann::json;

void CheckResult::add(double value, const FrameLocation& at) {
  if (!std::isfinite(value)) value = std::numeric_limits<double>::infinity();
  if (frames == 0 || value > max) {
    max = value;
    worst = at;
  }
  ++frames;
  mean += (value - mean) / static_cast<double>(frames);
}

double VerifyReport::status_agreement() const {
  if (!ik || frames == 0) return 1.0;
  return static_cast<double>(status_matches) / static_cast<double>(frames);
}

double VerifyReport::residual_agreement() const {
  if (residual.frames == 0) return 1.0;
  return static_cast<double>(residual_within) / static_cast<double>(residual.frames);
}

bool VerifyReport::passed() const {
  return hand_ok() && (!ik || (effector_ok() && residual_ok() && box_ok() && status_ok())) &&
         (!oriented || orientation_ok());
}

bool in_spread_sample(std::uint64_t clip, std::uint64_t clip_count, std::uint64_t wanted) {
  if (wanted == 0) return false;
  if (wanted >= clip_count) return true;
  return clip % (clip_count / wanted) == 0 && clip / (clip_count / wanted) < wanted;
}

std::vector<std::uint64_t> clip_offsets(const DemoSet& demos, std::uint64_t target_count) {
  std::vector<std::uint64_t> offsets{0};
  offsets.reserve(demos.demos.size() * target_count + 1);
  for (const Demo& demo : demos.demos) {
    for (std::uint64_t t = 0; t < target_count; ++t) {
      offsets.push_back(offsets.back() + demo.hand.size());
    }
  }
  return offsets;
}

void compare_clip(const PreparedJob& job, std::uint64_t clip, const ClipReference& baseline,
                  const ClipReference& checked, VerifyReport& report,
                  std::span<const ClipReference> followed) {
  const std::size_t frames = baseline.hand.size();
  if (checked.hand.size() != frames) {
    throw Error("clip " + std::to_string(clip) + ": " + std::to_string(checked.hand.size()) +
                " frames against " + std::to_string(frames));
  }
  ++report.clips;
  report.frames += frames;
  static const char* const kAxes[] = {"x", "y", "z"};
  for (std::size_t f = 0; f < frames; ++f) {
    for (int k = 0; k < 3; ++k) {
      report.hand.add(std::abs(checked.hand[f][k] - baseline.hand[f][k]),
                      {clip, static_cast<std::uint32_t>(f), kAxes[k]});
    }
  }
  if (!job.plan.ik) return;
  report.ik = true;
  const ChainModel& chain = job.plan.ik->chain;
  const glm::dmat4& base = job.plan.ik->target_base[clip % job.situations.size()];
  const std::size_t dofs = chain.dofs.size();
  const std::vector<double>& time = job.demos.demos[clip / job.situations.size()].time;
  const double frame_time = time.size() > 1 ? time[1] - time[0] : 0.0;
  // Orientation-aware: the effector rotations by FK, against the plan's orientation targets.
  const bool oriented = job.plan.ik->settings.orientation_weight > 0.0;
  std::vector<glm::dquat> orientations;
  if (oriented) {
    report.oriented = true;
    clip_orientations(job.plan.retarget, clip, orientations);
  }
  for (std::size_t f = 0; f < frames; ++f) {
    const std::span<const double> qb(baseline.joints.data() + f * dofs, dofs);
    const std::span<const double> qc(checked.joints.data() + f * dofs, dofs);
    // How far the checked joints leave the frame's box, at the DOF that leaves it most.
    double outside = 0.0;
    std::size_t outside_dof = 0;
    for (std::size_t k = 0; k < dofs; ++k) {
      const ChainDof& dof = chain.dofs[k];
      double d = std::max({dof.lower - qc[k], qc[k] - dof.upper, 0.0});
      if (f > 0 && frame_time > 0.0) {
        d = std::max(d, std::abs(qc[k] - checked.joints[(f - 1) * dofs + k]) -
                            dof.max_velocity * frame_time);
      }
      if (!std::isfinite(qc[k])) d = std::numeric_limits<double>::infinity();
      if (d > outside || k == 0) {
        outside = d;
        outside_dof = k;
      }
    }
    report.box.add(outside, {clip, static_cast<std::uint32_t>(f), chain.dofs[outside_dof].name});
    // The frame's differences are located at the DOF that differs most.
    double joint = -1.0;
    std::size_t worst = 0;
    for (std::size_t k = 0; k < dofs; ++k) {
      double d = std::abs(qc[k] - qb[k]);
      if (!std::isfinite(d)) d = std::numeric_limits<double>::infinity();
      if (d > joint) {
        joint = d;
        worst = k;
      }
    }
    const FrameLocation at{clip, static_cast<std::uint32_t>(f), chain.dofs[worst].name};
    const glm::dvec3 effector_b = effector_position(chain, base, qb);
    const glm::dvec3 effector_c = effector_position(chain, base, qc);
    const glm::dquat rotation_b = oriented ? effector_rotation(chain, base, qb) : glm::dquat();
    const glm::dquat rotation_c = oriented ? effector_rotation(chain, base, qc) : glm::dquat();
    if (baseline.ik_status[f] == IkStatus::Converged &&
        checked.ik_status[f] == IkStatus::Converged) {
      report.effector.add(glm::length(effector_c - effector_b), at);
      report.joints.add(joint, at);
      if (oriented) report.orientation.add(rotation_angle(rotation_b, rotation_c), at);
    } else {
      // Residuals from the joints, against the baseline's target: a recorded error is not trusted.
      const glm::dvec3& target = baseline.hand[f];
      double allowed = glm::length(effector_b - target);
      for (const ClipReference& arbiter : followed) {
        const std::span<const double> qf(arbiter.joints.data() + f * dofs, dofs);
        allowed = std::max(allowed, glm::length(effector_position(chain, base, qf) - target));
      }
      const double excess = glm::length(effector_c - target) - allowed;
      report.residual.add(excess > 0.0 || std::isnan(excess) ? excess : 0.0, at);
      bool within = excess <= report.rules.residual_epsilon;
      if (oriented) {
        double allowed_turn = rotation_angle(rotation_b, orientations[f]);
        for (const ClipReference& arbiter : followed) {
          const std::span<const double> qf(arbiter.joints.data() + f * dofs, dofs);
          allowed_turn = std::max(
              allowed_turn, rotation_angle(effector_rotation(chain, base, qf), orientations[f]));
        }
        const double turn_excess = rotation_angle(rotation_c, orientations[f]) - allowed_turn;
        report.orientation_residual.add(
            turn_excess > 0.0 || std::isnan(turn_excess) ? turn_excess : 0.0, at);
        within = within && turn_excess <= report.rules.orientation_epsilon;
      }
      if (within) ++report.residual_within;
    }
    if (baseline.ik_status[f] == checked.ik_status[f] ||
        std::any_of(followed.begin(), followed.end(), [&](const ClipReference& arbiter) {
          return arbiter.ik_status[f] == checked.ik_status[f];
        })) {
      ++report.status_matches;
    } else if (!report.first_status_mismatch) {
      report.first_status_mismatch = at;
      const auto name = [](IkStatus s) {
        return static_cast<std::uint8_t>(s) <= 3 ? std::string(to_string(s))
                                                 : "code " + std::to_string(static_cast<int>(s));
      };
      report.first_status_mismatch_statuses =
          "baseline " + name(baseline.ik_status[f]) + ", checked " + name(checked.ik_status[f]);
    }
  }
}

namespace {

// Frames [at, at + frames) of a backend's chunk, as doubles.
void chunk_clip(const ChunkResult& result, std::uint64_t at, std::size_t frames, std::size_t dofs,
                ClipReference& out) {
  out.hand.resize(frames);
  for (std::size_t f = 0; f < frames; ++f) {
    const float* p = result.hand.data() + (at + f) * 3;
    out.hand[f] = glm::dvec3(p[0], p[1], p[2]);
  }
  if (dofs == 0) return;
  const auto joints = result.joints.subspan(at * dofs, frames * dofs);
  out.joints.assign(joints.begin(), joints.end());
  const auto errors = result.ik_error.subspan(at, frames);
  out.ik_error.assign(errors.begin(), errors.end());
  out.ik_status.resize(frames);
  for (std::size_t f = 0; f < frames; ++f) {
    out.ik_status[f] = static_cast<IkStatus>(result.ik_status[at + f]);
  }
}

std::uint64_t target_count(const PreparedJob& job) {
  return job.situations.size();
}

// The job made again must be the one the result holds: a changed input file would otherwise be
// reported as differences in every frame.
void check_same_job(const PreparedJob& job, const ResultReader& result) {
  const std::string file = (result.dir() / "clips.json").string();
  const RetargetPlan& rp = job.plan.retarget;
  if (rp.clip_count() != result.job().clip_count || rp.point_count() != result.job().point_count) {
    throw InputError(file, "job",
                     "its inputs now make " + std::to_string(rp.clip_count()) + " clips of " +
                         std::to_string(rp.point_count()) + " points, the result holds " +
                         std::to_string(result.job().clip_count) + " of " +
                         std::to_string(result.job().point_count) + ": were they changed?");
  }
  std::vector<std::string> dofs;
  if (job.plan.ik) {
    for (const ChainDof& dof : job.plan.ik->chain.dofs) dofs.push_back(dof.name);
  }
  if (dofs != result.job().dofs) {
    throw InputError(file, "job.dofs", "the chain made again has other DOFs than the result");
  }
}

// The reference following `checked` from each frame's next one, for a clip where checked has a
// frame that does not converge (else none is needed: a converged frame is judged by position).
std::span<const ClipReference> followed_from_next(const PreparedJob& job, std::uint64_t clip,
                                                  const ClipReference& checked, IkWorkspace& ws,
                                                  ClipReference& out) {
  if (!job.plan.ik || std::all_of(checked.ik_status.begin(), checked.ik_status.end(),
                                  [](IkStatus s) { return s == IkStatus::Converged; })) {
    return {};
  }
  independent_reference_clip(job, clip, ws, out, checked.joints, FollowFrom::Next);
  return {&out, 1};
}

}  // namespace

ReferenceCheck::ReferenceCheck(const PreparedJob& job, std::uint64_t clips,
                               const VerifyRules& rules)
    : job_(job), wanted_(clips), offsets_(clip_offsets(job.demos, target_count(job))) {
  report_.rules = rules;
}

void ReferenceCheck::check_chunk(ClipRange range, const ChunkResult& result) {
  const std::uint64_t clip_count = offsets_.size() - 1;
  const std::size_t dofs = job_.plan.ik ? job_.plan.ik->chain.dofs.size() : 0;
  for (std::uint64_t c = range.first; c < range.first + range.count; ++c) {
    if (!in_spread_sample(c, clip_count, wanted_)) continue;
    chunk_clip(result, offsets_[c] - offsets_[range.first], offsets_[c + 1] - offsets_[c], dofs,
               checked_);
    independent_reference_clip(job_, c, ws_, reference_, checked_.joints);
    compare_clip(job_, c, reference_, checked_, report_,
                 followed_from_next(job_, c, checked_, ws_, from_next_));
  }
}

VerifyReport verify_result(const fs::path& dir, std::uint64_t clips, const VerifyRules& rules) {
  ResultReader result(dir);
  const PreparedJob job = prepare_job(result.job().spec);
  check_same_job(job, result);
  const std::vector<std::uint64_t> offsets = clip_offsets(job.demos, target_count(job));
  VerifyReport report;
  report.rules = rules;
  IkWorkspace ws;
  ClipReference reference, recorded, from_next;
  for (std::uint64_t c = 0; c + 1 < offsets.size(); ++c) {
    if (!in_spread_sample(c, offsets.size() - 1, clips)) continue;
    result.read(offsets[c], static_cast<std::uint32_t>(offsets[c + 1] - offsets[c]), recorded);
    independent_reference_clip(job, c, ws, reference, recorded.joints);
    compare_clip(job, c, reference, recorded, report,
                 followed_from_next(job, c, recorded, ws, from_next));
  }
  return report;
}

VerifyReport compare_results(const fs::path& baseline, const fs::path& checked, std::uint64_t clips,
                             const VerifyRules& rules) {
  ResultReader a(baseline), b(checked);
  // The same job: every recorded setting equal (backend and device may differ).
  json ja, jb;
  record_job_spec(a.job().spec, "", ja);
  record_job_spec(b.job().spec, "", jb);
  for (const auto& [key, value] : ja.items()) {
    // Paths are not compared: B may come from another machine. The job is made from A's inputs,
    // and check_same_job holds B to its counts and DOFs.
    if (key == "demos_file" || key == "targets_file" || key == "skeleton" || key == "limits_file") {
      continue;
    }
    if (jb[key] != value) {
      throw InputError((checked / "clips.json").string(), "job." + key,
                       jb[key].dump() + " here, " + value.dump() + " in " +
                           (baseline / "clips.json").string() + ": not the same job");
    }
  }
  const PreparedJob job = prepare_job(a.job().spec);
  check_same_job(job, a);
  check_same_job(job, b);
  const std::vector<std::uint64_t> offsets = clip_offsets(job.demos, target_count(job));
  VerifyReport report;
  report.rules = rules;
  IkWorkspace ws;
  ClipReference from_a, from_b;
  std::array<ClipReference, 2> followed;
  for (std::uint64_t c = 0; c + 1 < offsets.size(); ++c) {
    if (!in_spread_sample(c, offsets.size() - 1, clips)) continue;
    const auto frames = static_cast<std::uint32_t>(offsets[c + 1] - offsets[c]);
    a.read(offsets[c], frames, from_a);
    b.read(offsets[c], frames, from_b);
    if (!job.plan.ik) {
      compare_clip(job, c, from_a, from_b, report);
      continue;
    }
    independent_reference_clip(job, c, ws, followed[0], from_b.joints);
    independent_reference_clip(job, c, ws, followed[1], from_b.joints, FollowFrom::Next);
    compare_clip(job, c, from_a, from_b, report, followed);
  }
  return report;
}

namespace {

std::string where(const CheckResult& check) {
  if (check.frames == 0) return "-";
  return "clip " + std::to_string(check.worst.clip) + ", frame " +
         std::to_string(check.worst.frame) + ", " + check.worst.component;
}

void print_row(const char* name, const CheckResult& check, const char* unit, const char* what,
               const std::string& limit, const char* verdict) {
  std::printf("  %-9s %9llu  %-22s %10.3g %-3s %10.3g %-3s %-12s %-9s %s\n", name,
              static_cast<unsigned long long>(check.frames), what, check.max, unit, check.mean,
              unit, limit.c_str(), verdict, where(check).c_str());
}

std::string limit_text(const char* op, double value, const char* unit) {
  char buf[48];
  std::snprintf(buf, sizeof buf, "%s %.3g %s", op, value, unit);
  return buf;
}

json location_json(const FrameLocation& at) {
  return {{"clip", at.clip}, {"frame", at.frame}, {"component", at.component}};
}

json check_json(const CheckResult& check, const char* limit_name, double limit, bool passed) {
  json j = {{"frames", check.frames}, {"max", check.max}, {"mean", check.mean}};
  if (limit_name != nullptr) {
    j[limit_name] = limit;
    j["passed"] = passed;
  } else {
    j["judged"] = false;
  }
  if (check.frames > 0) j["worst"] = location_json(check.worst);
  return j;
}

}  // namespace

void print_report(const VerifyReport& r, const std::string& baseline, const std::string& checked) {
  std::printf("verify:   %s (checked) against %s (baseline): %llu clips, %llu frames\n",
              checked.c_str(), baseline.c_str(), static_cast<unsigned long long>(r.clips),
              static_cast<unsigned long long>(r.frames));
  std::printf("  %-9s %9s  %-22s %14s %14s %-12s %-9s %s\n", "check", "frames", "compared",
              "max     ", "mean     ", "limit", "verdict", "largest at");
  const auto verdict = [](bool ok) { return ok ? "ok" : "FAILED"; };
  const VerifyRules& rules = r.rules;
  print_row("hand", r.hand, "m", "every frame, per axis",
            limit_text("<=", rules.hand_tolerance, "m"), verdict(r.hand_ok()));
  if (r.ik) {
    print_row("effector", r.effector, "m", "both converged",
              limit_text("<=", rules.effector_tolerance, "m"), verdict(r.effector_ok()));
    print_row("joints", r.joints, "rad", "both converged", "not judged", "-");
    char residual[48];
    std::snprintf(residual, sizeof residual, "%.3g%% <=%.3g", 100.0 * rules.residual_agreement,
                  rules.residual_epsilon);
    print_row("residual", r.residual, "m", "not both converged", residual,
              verdict(r.residual_ok()));
    std::printf("  %-9s %9llu  %-22s %29.4f%% of them within %.3g m\n", "",
                static_cast<unsigned long long>(r.residual_within), "within epsilon",
                100.0 * r.residual_agreement(), rules.residual_epsilon);
    print_row("box", r.box, "rad", "every frame, checked",
              limit_text("<=", rules.box_tolerance, "rad"), verdict(r.box_ok()));
    if (r.oriented) {
      print_row("orient", r.orientation, "rad", "both converged",
                limit_text("<=", rules.orientation_tolerance, "rad"), verdict(r.orientation_ok()));
      print_row("turn res.", r.orientation_residual, "rad", "not both converged",
                limit_text("<=", rules.orientation_epsilon, "rad"), "(residual)");
    }
    char agreement[40];
    std::snprintf(agreement, sizeof agreement, "%.4f%% agree", 100.0 * r.status_agreement());
    std::string first = "-";
    if (r.first_status_mismatch) {
      first = "first differs: clip " + std::to_string(r.first_status_mismatch->clip) + ", frame " +
              std::to_string(r.first_status_mismatch->frame) + " (" +
              r.first_status_mismatch_statuses + ")";
    }
    std::printf("  %-9s %9llu  %-22s %29s %-12s %-9s %s\n", "status",
                static_cast<unsigned long long>(r.frames), "every frame", agreement,
                limit_text(">=", 100.0 * rules.status_agreement, "%").c_str(),
                verdict(r.status_ok()), first.c_str());
  }
  std::printf("verify:   %s\n", r.passed() ? "ok" : "FAILED");
}

void write_report(const fs::path& path, const VerifyReport& r, const std::string& baseline,
                  const std::string& checked) {
  const VerifyRules& rules = r.rules;
  json checks = {{"hand", check_json(r.hand, "tolerance", rules.hand_tolerance, r.hand_ok())}};
  if (r.ik) {
    checks["effector"] =
        check_json(r.effector, "tolerance", rules.effector_tolerance, r.effector_ok());
    checks["joints"] = check_json(r.joints, nullptr, 0.0, true);
    checks["residual"] = check_json(r.residual, "epsilon", rules.residual_epsilon, r.residual_ok());
    checks["residual"]["within_epsilon"] = r.residual_within;
    checks["residual"]["agreement"] = r.residual_agreement();
    checks["residual"]["threshold"] = rules.residual_agreement;
    checks["box"] = check_json(r.box, "tolerance", rules.box_tolerance, r.box_ok());
    if (r.oriented) {
      checks["orientation"] =
          check_json(r.orientation, "tolerance", rules.orientation_tolerance, r.orientation_ok());
      // Judged with the residual rule (a frame is within it when both parts are).
      checks["orientation_residual"] = check_json(r.orientation_residual, nullptr, 0.0, true);
      checks["orientation_residual"]["epsilon"] = rules.orientation_epsilon;
    }
    checks["status"] = {{"frames", r.frames},
                        {"matching", r.status_matches},
                        {"agreement", r.status_agreement()},
                        {"threshold", rules.status_agreement},
                        {"passed", r.status_ok()}};
    if (r.first_status_mismatch) {
      checks["status"]["first_mismatch"] = location_json(*r.first_status_mismatch);
      checks["status"]["first_mismatch"]["statuses"] = r.first_status_mismatch_statuses;
    }
  }
  const json report = {{"format", "massreach.verify/1"},
                       {"baseline", baseline},
                       {"checked", checked},
                       {"passed", r.passed()},
                       {"clips", r.clips},
                       {"frames", r.frames},
                       {"checks", checks}};
  std::ofstream out(path);
  out << report.dump(1) << "\n";
  if (!out.good()) throw Error(path.string() + ": cannot write the report");
}

}  // namespace massreach
