// massreach compare DIR_A DIR_B: two results of the same job (say lavapipe and a GPU, or two
// driver versions), B checked against A by the rules of include/massreach/verify.hpp.
#include <memory>
#include <string>

#include "cli/command.hpp"
#include "massreach/engine.hpp"
#include "massreach/verify.hpp"

namespace massreach::cli {
namespace {

struct CompareArgs {
  std::string baseline;
  std::string checked;
  std::uint64_t clips = kAllClips;
  std::string report;
  VerifyRules rules;
};

int run_compare(const CompareArgs& args) {
  const VerifyReport report = compare_results(args.baseline, args.checked, args.clips, args.rules);
  print_report(report, args.baseline, args.checked);
  if (!args.report.empty()) write_report(args.report, report, args.baseline, args.checked);
  return report.passed() ? 0 : kExitVerifyFailed;
}

}  // namespace

Command add_compare_command(CLI::App& app) {
  auto args = std::make_shared<CompareArgs>();
  CLI::App* cmd =
      app.add_subcommand("compare", "Compare two results of the same job (B checked against A)");
  cmd->add_option("DIR_A", args->baseline, "Baseline result directory")->required();
  cmd->add_option("DIR_B", args->checked, "Result directory checked against it")->required();
  cmd->add_option("--clips", args->clips, "Clips to compare, spread over the job (default all)");
  cmd->add_option("--report", args->report, "Also write the comparison as JSON here");
  add_verify_rules(cmd, args->rules);
  return {cmd, [args] { return run_compare(*args); }};
}

}  // namespace massreach::cli
