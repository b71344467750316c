#include "landmarc/line_reader.hpp"

#include <fmt/format.h>

#include <cerrno>
#include <cstring>
#include <stdexcept>

namespace landmarc {

LineReader::LineReader(const std::filesystem::path& path, std::size_t max_line)
    : file_(std::fopen(path.c_str(), "rb")), max_line_(max_line) {
  if (!file_)
    throw std::runtime_error(
        fmt::format("{}: cannot open: {}", path.string(), std::strerror(errno)));
}

// Unlocked: a LineReader owns its FILE and is used by one thread.
int LineReader::get() { return getc_unlocked(file_.get()); }

LineReader::Status LineReader::next(std::string& line) {
  line.clear();
  int c = get();
  if (c == EOF) return Status::End;
  ++line_number_;
  bool too_long = false;
  for (; c != EOF && c != '\n'; c = get()) {
    if (too_long) continue;
    if (line.size() >= max_line_) {
      too_long = true;
      line.clear();
      line.shrink_to_fit();
      continue;
    }
    line.push_back(static_cast<char>(c));
  }
  if (too_long) return Status::TooLong;
  if (!line.empty() && line.back() == '\r') line.pop_back();
  return Status::Line;
}

}  // namespace landmarc
