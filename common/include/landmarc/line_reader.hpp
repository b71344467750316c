#pragma once
// Reads text lines from a file without ever holding more than one bounded
// line in memory: an over-long line is reported and skipped, not buffered.

#include <cstddef>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>

namespace landmarc {

class LineReader {
 public:
  enum class Status { Line, TooLong, End };

  static constexpr std::size_t kDefaultMaxLine = 64 * 1024;

  // Throws std::runtime_error naming the file when it cannot be opened.
  explicit LineReader(const std::filesystem::path& path, std::size_t max_line = kDefaultMaxLine);

  // Next line without its line break (CR LF or LF). On TooLong the rest of the
  // line has been skipped and `line` is empty.
  Status next(std::string& line);

  // 1-based number of the line last returned.
  std::size_t line_number() const { return line_number_; }

 private:
  int get();

  struct Closer {
    void operator()(std::FILE* f) const { std::fclose(f); }
  };
  std::unique_ptr<std::FILE, Closer> file_;
  std::size_t max_line_;
  std::size_t line_number_ = 0;
};

}  // namespace landmarc
