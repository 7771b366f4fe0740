// massreach verify DIR: a finished result recomputed, in a spread sample, on the independent CPU
// reference after the fact, and compared by the rules of include/massreach/verify.hpp.
#include <memory>
#include <string>

#include "cli/command.hpp"
#include "massreach/engine.hpp"
#include "massreach/verify.hpp"

namespace massreach::cli {

std::vector<CLI::Option*> add_verify_rules(CLI::App* cmd, VerifyRules& rules) {
  return {cmd->add_option("--hand-tolerance,--verify-tolerance", rules.hand_tolerance,
                          "Largest hand difference per coordinate (m)")
              ->capture_default_str(),
          cmd->add_option("--effector-tolerance,--verify-ik-tolerance", rules.effector_tolerance,
                          "Largest effector difference where both converged (m)")
              ->capture_default_str(),
          cmd->add_option("--residual-epsilon", rules.residual_epsilon,
                          "Where not both converged, how much larger the checked error may be (m)")
              ->capture_default_str(),
          cmd->add_option("--residual-agreement", rules.residual_agreement,
                          "Least fraction of those frames within the epsilon")
              ->check(CLI::Range(0.0, 1.0))
              ->capture_default_str(),
          cmd->add_option("--box-tolerance", rules.box_tolerance,
                          "Largest step of the checked joints outside the limits and the "
                          "velocity bound (rad)")
              ->capture_default_str(),
          cmd->add_option("--status-agreement", rules.status_agreement,
                          "Least fraction of frames whose IK statuses agree")
              ->check(CLI::Range(0.0, 1.0))
              ->capture_default_str()};
}

namespace {

struct VerifyArgs {
  std::string dir;
  std::uint64_t clips = 1000;
  std::string report;
  VerifyRules rules;
};

int run_verify(const VerifyArgs& args) {
  const VerifyReport report = verify_result(args.dir, args.clips, args.rules);
  const std::string baseline = "CPU reference (double, independent)";
  print_report(report, baseline, args.dir);
  if (!args.report.empty()) write_report(args.report, report, baseline, args.dir);
  return report.passed() ? 0 : kExitVerifyFailed;
}

}  // namespace

Command add_verify_command(CLI::App& app) {
  auto args = std::make_shared<VerifyArgs>();
  CLI::App* cmd = app.add_subcommand(
      "verify", "Recompute a spread sample of a finished result on the CPU reference and compare");
  cmd->add_option("DIR", args->dir, "Result directory (written by retarget)")->required();
  cmd->add_option("--clips", args->clips, "Clips to recompute, spread over the job")
      ->capture_default_str();
  cmd->add_option("--report", args->report, "Also write the comparison as JSON here");
  add_verify_rules(cmd, args->rules);
  return {cmd, [args] { return run_verify(*args); }};
}

}  // namespace massreach::cli
