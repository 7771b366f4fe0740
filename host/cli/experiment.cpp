// massreach experiment figure2: the paper's Figure 2 reproduced, with its metrics and the figure.
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <string>

#include "cli/command.hpp"
#include "cli/options.hpp"
#include "massreach/error.hpp"
#include "massreach/experiment.hpp"
#include "massreach/take.hpp"

namespace massreach::cli {
namespace {

namespace fs = std::filesystem;

struct ExperimentArgs {
  std::string name;
  std::string out = "massreach-figure2";
  std::string take = kFigure2Take;
  std::string take_units = "cm";
  bool take_given = false;
  BackendArgs backend;
};

std::string quoted(const std::string& s) {
  std::string out = "'";
  for (const char c : s) out += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return out + "'";
}

// Debian's python3 with python3-matplotlib (not a virtual environment's python3 that lacks it);
// MASSREACH_PYTHON overrides.
std::string python() {
  const char* env = std::getenv("MASSREACH_PYTHON");
  return env != nullptr && *env != '\0' ? env : "/usr/bin/python3";
}

const fs::path kPlotScript = fs::path(MASSREACH_SCRIPTS_DIR) / "plot_figure2.py";

// Draws figure2.png into `dir` when matplotlib is there; says how to draw it otherwise.
bool draw_figure(const fs::path& dir, const std::string& final_dir) {
  const std::string py = python();
  const std::string later = py + " " + kPlotScript.string() + " " + final_dir;
  if (!fs::exists(kPlotScript) ||
      std::system((quoted(py) + " -c 'import matplotlib, numpy' >/dev/null 2>&1").c_str()) != 0) {
    std::printf(
        "figure:   not drawn (needs %s with matplotlib and numpy, Debian's "
        "python3-matplotlib); draw it with:\n          %s\n",
        py.c_str(), later.c_str());
    return false;
  }
  const std::string command = quoted(py) + " " + quoted(kPlotScript.string()) + " " +
                              quoted(dir.string()) + " --out " +
                              quoted((dir / "figure2.png").string());
  if (std::system(command.c_str()) != 0) throw Error("drawing the figure failed: " + command);
  return true;
}

int run_experiment(const ExperimentArgs& args) {
  const Figure2Setup setup =
      figure2_setup({args.take, parse_units(args.take_units, "--take-units"), args.take_given});
  const std::unique_ptr<Backend> backend =
      make_backend(args.backend.backend, args.backend.device, args.backend.threads, 0, /*ik=*/true);
  bool drawn = false;
  const Figure2Result r = run_figure2(setup, *backend, args.out, [&](const fs::path& staging) {
    drawn = draw_figure(staging, args.out);
  });
  std::printf(
      "massreach: the paper's Figure 2: one demonstration, %zu object positions, both "
      "frames, IK on the built-in human\n",
      setup.objects.size());
  const Demo& demo = setup.demos.demos[0];
  if (setup.from_take) {
    std::printf(
        "demo:     %s, reach %zu of the %zu the segmentation finds (it reaches out farthest "
        "from the starting shoulder: +%.3f m), %zu frames\n",
        demo.name.c_str(), setup.reach_index, setup.reaches_found, setup.extension,
        demo.hand.size());
  } else {
    std::printf("demo:     the built-in forward reach: %s\n", setup.fallback.c_str());
  }
  std::printf(
      "placed:   turned %.1f deg about up and scaled %.3f onto the virtual human's shoulder; "
      "the objects %.0f deg left/right and %.0f deg up/down of the demonstrated one\n",
      setup.placement_turn_deg, setup.placement_scale, kFigure2SideTurnDeg, kFigure2LiftDeg);
  std::printf("backend:  %s on %s\n", r.backend.c_str(), r.device.c_str());
  std::printf(
      "frame            object               start gap (m)  end error (m)  IK end (m)  "
      "shape: normalised  procrustes  rotation (deg)  IK procrustes\n");
  for (const ReplayMetrics& m : r.replays) {
    std::printf(
        "%-16s (%5.2f %5.2f %5.2f)  %-13.3g  %-13.3g  %-10.3g  %-17.3f  %-10.2g  %-14.1f  "
        "%.3f\n",
        to_string(m.frame), m.object.x, m.object.y, m.object.z, m.start_gap, m.end_error,
        m.ik_end_error, m.shape.normalised_rms, m.shape.procrustes_rms, m.shape.rotation_deg,
        m.ik_shape.procrustes_rms);
  }
  for (int k = 0; k < 2; ++k) {
    std::printf("verify:   %s: hand max %.3g m, effector max %.3g m vs the CPU reference\n",
                k == 0 ? "object-shoulder" : "object-hand", r.verify[k].hand.max,
                r.verify[k].effector.max);
  }
  std::printf("wrote:    %s/ (metrics.json, demo.npy, object-shoulder/, object-hand/%s)\n",
              args.out.c_str(), drawn ? ", figure2.png" : "");
  return 0;
}

}  // namespace

Command add_experiment_command(CLI::App& app) {
  auto args = std::make_shared<ExperimentArgs>();
  CLI::App* cmd = app.add_subcommand("experiment", "Reproduce the paper's experiment (figure2)");
  cmd->add_option("name", args->name, "Which experiment")
      ->required()
      ->check(CLI::IsMember({"figure2"}));
  cmd->add_option("--take", args->take,
                  "BVH take the demonstration is segmented from (known arm naming); when the "
                  "default is not installed, the built-in reach")
      ->each([args](const std::string&) { args->take_given = true; })
      ->capture_default_str();
  cmd->add_option("--take-units", args->take_units, "Metres per BVH unit of the take")
      ->capture_default_str();
  cmd->add_option("--out", args->out, "Result directory")->capture_default_str();
  add_backend_options(cmd, args->backend);
  return {cmd, [args] { return run_experiment(*args); }};
}

}  // namespace massreach::cli
