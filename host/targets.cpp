#include "massreach/targets.hpp"

#include <cmath>
#include <string>

#include <glm/gtc/constants.hpp>
#include <nlohmann/json.hpp>

#include "io/json_fields.hpp"
#include "massreach/error.hpp"
#include "massreach/io.hpp"

namespace massreach {

std::uint64_t SplitMix64::next() {
  std::uint64_t z = (state_ += 0x9e3779b97f4a7c15ull);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
  return z ^ (z >> 31);
}

double SplitMix64::uniform() {
  return static_cast<double>(next() >> 11) * 0x1.0p-53;
}

glm::dvec3 actor_shoulder(const ChainModel& chain, const Actor& actor) {
  return glm::dvec3(chain_base(chain, actor) * glm::dvec4(chain.dofs.at(0).offset, 1.0));
}

namespace {

// Bad ranges are bad input: InputError("targets", the field, what is wrong).
void check_spec(const TargetSpec& spec) {
  const ReachShell& s = spec.shell;
  const auto fail = [](const char* field, const char* what) {
    throw InputError("targets", field, what);
  };
  if (!(s.min_fraction >= 0.0 && s.min_fraction <= s.max_fraction)) {
    fail("reach", "expected MIN:MAX with 0 <= MIN <= MAX (fractions of the arm's length)");
  }
  if (!(s.sector_degrees > 0.0 && s.sector_degrees <= 360.0)) {
    fail("sector", "expected degrees within (0, 360]");
  }
  if (!(s.min_elevation_degrees >= -90.0 && s.min_elevation_degrees <= s.max_elevation_degrees &&
        s.max_elevation_degrees <= 90.0)) {
    fail("elevation", "expected MIN:MAX with -90 <= MIN <= MAX <= 90 degrees");
  }
  const bool grid = spec.grid[0] > 0 || spec.grid[1] > 0 || spec.grid[2] > 0;
  if (grid && (spec.grid[0] == 0 || spec.grid[1] == 0 || spec.grid[2] == 0)) {
    fail("grid", "every count must be at least 1");
  }
  if (grid == (spec.samples > 0)) fail("grid", "give either a grid or a sample count");
}

// Uniform over rotations (Shoemake 1992, "Uniform random rotations").
glm::dquat random_rotation(SplitMix64& rng) {
  const double u1 = rng.uniform(), u2 = rng.uniform(), u3 = rng.uniform();
  const double two_pi = 2.0 * glm::pi<double>();
  const double a = std::sqrt(1.0 - u1), b = std::sqrt(u1);
  return glm::dquat(b * std::cos(two_pi * u3), a * std::sin(two_pi * u2), a * std::cos(two_pi * u2),
                    b * std::sin(two_pi * u3));
}

}  // namespace

TargetSet generate_targets(const TargetSpec& spec, const ChainModel& chain,
                           const std::vector<Actor>& actors) {
  check_spec(spec);
  if (actors.empty()) throw InputError("targets", "actors", "no actors");
  const ReachShell& s = spec.shell;
  const double length = chain_reach(chain);
  const double r_min = s.min_fraction * length, r_max = s.max_fraction * length;
  const double half_sector = glm::radians(s.sector_degrees) / 2.0;
  const double el_min = glm::radians(s.min_elevation_degrees);
  const double el_max = glm::radians(s.max_elevation_degrees);
  SplitMix64 rng(spec.seed);
  TargetSet set;
  for (const Actor& actor : actors) {
    const glm::dvec3 shoulder = actor_shoulder(chain, actor);
    const glm::dmat3 axes = glm::mat3_cast(actor.root_orientation);  // columns: its x, y, z
    // Distance, azimuth (from the actor's +Z towards its +X) and elevation -> world position.
    const auto place = [&](double r, double azimuth, double elevation) {
      Target target;
      const glm::dvec3 direction =
          std::cos(elevation) * (std::sin(azimuth) * axes[0] + std::cos(azimuth) * axes[2]) +
          std::sin(elevation) * axes[1];
      target.object.position = shoulder + r * direction;
      target.object.orientation = spec.random_orientation ? random_rotation(rng) : spec.orientation;
      target.actor = actor;
      set.targets.push_back(target);
    };
    if (spec.samples == 0) {
      // Cell centres, evenly spaced in distance, azimuth and elevation.
      const auto centre = [](double lo, double hi, std::uint32_t i, std::uint32_t n) {
        return lo + (hi - lo) * (i + 0.5) / n;
      };
      for (std::uint32_t i = 0; i < spec.grid[0]; ++i) {
        for (std::uint32_t j = 0; j < spec.grid[1]; ++j) {
          for (std::uint32_t k = 0; k < spec.grid[2]; ++k) {
            place(centre(r_min, r_max, i, spec.grid[0]),
                  centre(-half_sector, half_sector, j, spec.grid[1]),
                  centre(el_min, el_max, k, spec.grid[2]));
          }
        }
      }
      continue;
    }
    // Uniform in volume: r^3, sin(elevation) and azimuth uniform.
    for (std::uint64_t n = 0; n < spec.samples; ++n) {
      const double r = std::cbrt(rng.uniform(r_min * r_min * r_min, r_max * r_max * r_max));
      const double azimuth = rng.uniform(-half_sector, half_sector);
      const double elevation = std::asin(rng.uniform(std::sin(el_min), std::sin(el_max)));
      place(r, azimuth, elevation);
    }
  }
  return set;
}

std::vector<Actor> actor_grid(std::uint32_t nx, std::uint32_t nz, double spacing,
                              double root_height) {
  std::vector<Actor> actors;
  for (std::uint32_t ix = 0; ix < nx; ++ix) {
    for (std::uint32_t iz = 0; iz < nz; ++iz) {
      actors.push_back(
          Actor{{spacing * (ix - (nx - 1) / 2.0), root_height, spacing * (iz - (nz - 1) / 2.0)},
                {1.0, 0.0, 0.0, 0.0}});
    }
  }
  return actors;
}

std::vector<Actor> read_actors(const std::filesystem::path& path) {
  namespace jf = json_fields;
  const nlohmann::json doc = jf::parse_document(path, "massreach.actors/1");
  const jf::Context root{path.string(), {}};
  jf::only_fields(doc, {"format", "actors"}, root);
  const jf::Context list_ctx = root.field("actors");
  const nlohmann::json& list = jf::array(jf::require(doc, "actors", root), list_ctx);
  if (list.empty()) list_ctx.fail("expected at least one actor, found an empty array");
  std::vector<Actor> actors;
  for (std::size_t i = 0; i < list.size(); ++i) {
    const jf::Context ctx = list_ctx.index(i);
    jf::only_fields(list[i], {"position", "orientation"}, ctx);
    Actor actor;
    actor.root_position = jf::vec3(jf::require(list[i], "position", ctx), ctx.field("position"));
    if (const nlohmann::json* q = jf::optional(list[i], "orientation", ctx)) {
      actor.root_orientation = jf::quaternion(*q, ctx.field("orientation"));
    }
    actors.push_back(actor);
  }
  return actors;
}

void write_targets(const std::filesystem::path& path, const TargetSet& targets) {
  const auto vec3 = [](const glm::dvec3& v) { return nlohmann::json{v.x, v.y, v.z}; };
  const auto quat = [](const glm::dquat& q) { return nlohmann::json{q.w, q.x, q.y, q.z}; };
  std::string text = "{\"format\": \"massreach.targets/1\",\n\"targets\": [";
  for (std::size_t i = 0; i < targets.targets.size(); ++i) {
    const Target& t = targets.targets[i];
    nlohmann::json entry = {
        {"object",
         {{"position", vec3(t.object.position)}, {"orientation", quat(t.object.orientation)}}}};
    if (t.shoulder) entry["shoulder"] = vec3(*t.shoulder);
    if (t.hand) entry["hand"] = vec3(*t.hand);
    if (t.actor) {
      entry["actor"] = {{"position", vec3(t.actor->root_position)},
                        {"orientation", quat(t.actor->root_orientation)}};
    }
    text += i == 0 ? "\n" : ",\n";
    text += entry.dump();
  }
  text += "\n]}\n";
  write_whole_file(path, text);
}

}  // namespace massreach
