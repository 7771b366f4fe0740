#include "io/json_output.hpp"

#include <cstdio>
#include <string>

#include "massreach/error.hpp"

namespace massreach {

void write_json(const std::filesystem::path& path, const nlohmann::json& doc) {
  const std::string text = doc.dump(1) + "\n";
  std::FILE* file = std::fopen(path.string().c_str(), "wb");
  if (file == nullptr) throw Error(path.string() + ": cannot open for writing");
  const bool written = std::fwrite(text.data(), 1, text.size(), file) == text.size();
  if (std::fclose(file) != 0 || !written) throw Error(path.string() + ": write failed");
}

}  // namespace massreach
