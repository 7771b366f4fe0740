#include <cerrno>
#include <cstdio>
#include <cstring>

#include "massreach/error.hpp"
#include "massreach/io.hpp"

namespace massreach {

void write_whole_file(const std::filesystem::path& path, std::string_view text) {
  std::FILE* file = std::fopen(path.string().c_str(), "wb");
  if (file == nullptr) {
    throw Error(path.string() + ": cannot open for writing: " + std::strerror(errno));
  }
  const bool written = std::fwrite(text.data(), 1, text.size(), file) == text.size();
  if (std::fclose(file) != 0 || !written) {
    throw Error(path.string() + ": write failed: " + std::strerror(errno));
  }
}

}  // namespace massreach
