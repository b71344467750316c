#pragma once
// An output file whose every failure is reported with the path and the
// system's reason ("out.csv: write failed: No space left on device"), so a
// full disk or a closed pipe is an error, never a silent success. The path
// "-" is standard output.

#include <cstdio>
#include <filesystem>
#include <stdexcept>
#include <string>
#include <string_view>

namespace landmarc {

class WriteError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class OutputFile {
 public:
  explicit OutputFile(const std::filesystem::path& path);  // WriteError if it cannot be created
  ~OutputFile();  // closes without checking when finish() was not reached (an error unwinds)
  OutputFile(const OutputFile&) = delete;
  OutputFile& operator=(const OutputFile&) = delete;

  void write(std::string_view text);
  // Flushes and closes; WriteError if anything written did not reach the file.
  void finish();
  const std::string& name() const { return name_; }

 private:
  [[noreturn]] void fail(std::string_view what, int error) const;
  std::string name_;
  std::FILE* file_ = nullptr;
  bool is_stdout_ = false;
};

// "{what}: {strerror(error)}", the reason in the system's words.
std::string with_reason(std::string_view what, int error);

// Flushes standard output; WriteError with the reason if any of it was lost.
void finish_stdout();

}  // namespace landmarc
