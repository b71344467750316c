#include "landmarc/secret_file.hpp"

#include <fmt/format.h>

#include <fstream>
#include <stdexcept>

#include "landmarc/csv.hpp"

namespace landmarc {

std::string read_secret_file(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error(fmt::format("cannot read '{}'", path));
  std::string line;
  std::getline(in, line);
  if (in.bad()) throw std::runtime_error(fmt::format("cannot read '{}'", path));
  return std::string(trim(line));
}

}  // namespace landmarc
