#pragma once
// The one error type of massreach. Bad input names the file, the place in it and what is wrong.
#include <stdexcept>
#include <string>
#include <utility>

namespace massreach {

class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Malformed or invalid input. `place` is a field path ("demos[3].hand[17]") or "line 12".
class InputError : public Error {
 public:
  InputError(std::string file, std::string place, const std::string& what)
      : Error(file + ": " + place + ": " + what),
        file_(std::move(file)),
        place_(std::move(place)) {}
  const std::string& file() const { return file_; }
  const std::string& place() const { return place_; }

 private:
  std::string file_;
  std::string place_;
};

}  // namespace massreach
