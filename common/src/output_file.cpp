#include "landmarc/output_file.hpp"

#include <fmt/format.h>

#include <cerrno>
#include <cstring>

namespace landmarc {

std::string with_reason(std::string_view what, int error) {
  return fmt::format("{}: {}", what, std::strerror(error));
}

OutputFile::OutputFile(const std::filesystem::path& path)
    : name_(path == "-" ? "standard output" : path.string()), is_stdout_(path == "-") {
  if (is_stdout_) {
    file_ = stdout;
    return;
  }
  file_ = std::fopen(path.c_str(), "wb");
  if (!file_) fail("cannot write", errno);
}

OutputFile::~OutputFile() {
  if (file_ && !is_stdout_) std::fclose(file_);
}

void OutputFile::fail(std::string_view what, int error) const {
  throw WriteError(with_reason(fmt::format("{}: {}", name_, what), error));
}

void OutputFile::write(std::string_view text) {
  if (!file_) throw WriteError(fmt::format("{}: written after it was closed", name_));
  errno = 0;
  if (std::fwrite(text.data(), 1, text.size(), file_) != text.size())
    fail("write failed", errno ? errno : EIO);
}

void OutputFile::finish() {
  if (!file_) return;
  std::FILE* f = file_;
  file_ = nullptr;
  errno = 0;
  if (is_stdout_) {
    if (std::fflush(f) != 0 || std::ferror(f)) fail("write failed", errno ? errno : EIO);
    return;
  }
  const bool flushed = std::fflush(f) == 0 && !std::ferror(f);
  const int flush_error = errno;
  const bool closed = std::fclose(f) == 0;
  if (!flushed) fail("write failed", flush_error ? flush_error : EIO);
  if (!closed) fail("write failed", errno ? errno : EIO);
}

void finish_stdout() {
  errno = 0;
  if (std::fflush(stdout) != 0 || std::ferror(stdout))
    throw WriteError(with_reason("standard output: write failed", errno ? errno : EIO));
}

}  // namespace landmarc
