#include "landmarc/line_reader.hpp"

#include <fcntl.h>
#include <fmt/format.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <stdexcept>

namespace landmarc {

LineReader::LineReader(const std::filesystem::path& path, std::size_t max_line)
    : LineReader(path, max_line, ReadSize{kChunk}) {}

LineReader::LineReader(const std::filesystem::path& path, std::size_t max_line, ReadSize read)
    : path_(path), max_line_(max_line), capacity_(max_line + read.bytes) {
  fd_ = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd_ < 0)
    throw std::runtime_error(
        fmt::format("{}: cannot open: {}", path.string(), std::strerror(errno)));
  struct stat st {};
  if (::fstat(fd_, &st) == 0) {
    if (S_ISDIR(st.st_mode)) {
      ::close(fd_);
      throw std::runtime_error(fmt::format("{}: is a directory, expected a file", path.string()));
    }
    if (S_ISREG(st.st_mode)) {
      size_hint_ = static_cast<std::size_t>(st.st_size);
      ::posix_fadvise(fd_, 0, 0, POSIX_FADV_SEQUENTIAL);
    }
  }
  buffer_ = std::make_unique_for_overwrite<char[]>(capacity_);
}

LineReader::LineReader(const std::filesystem::path& path, std::size_t begin, std::size_t end,
                       std::size_t max_line)
    : LineReader(path, max_line, ReadSize{kRangeChunk}) {
  ranged_ = true;
  read_pos_ = begin;
  limit_ = std::max(begin, end);
}

LineReader::~LineReader() {
  if (fd_ >= 0) ::close(fd_);
}

bool LineReader::refill() {
  if (eof_) return false;
  if (begin_ > 0) {
    std::memmove(buffer_.get(), buffer_.get() + begin_, end_ - begin_);
    end_ -= begin_;
    begin_ = 0;
  }
  while (end_ < capacity_) {
    const std::size_t want = std::min(capacity_ - end_, limit_ - read_pos_);
    const ssize_t n = want == 0 ? 0
                      : ranged_
                          ? ::pread(fd_, buffer_.get() + end_, want, static_cast<off_t>(read_pos_))
                          : ::read(fd_, buffer_.get() + end_, want);
    if (n > 0) {
      end_ += static_cast<std::size_t>(n);
      read_pos_ += static_cast<std::size_t>(n);
      return true;
    }
    if (n == 0) {
      eof_ = true;
      return false;
    }
    if (errno != EINTR)
      throw std::runtime_error(
          fmt::format("{}: read failed: {}", path_.string(), std::strerror(errno)));
  }
  return true;
}

void LineReader::skip_line() {
  while (true) {
    const char* start = buffer_.get() + begin_;
    if (const void* nl = std::memchr(start, '\n', end_ - begin_)) {
      begin_ += static_cast<std::size_t>(static_cast<const char*>(nl) - start) + 1;
      return;
    }
    begin_ = end_ = 0;
    if (!refill()) return;
  }
}

LineReader::Status LineReader::next(std::string_view& line) {
  line = {};
  std::size_t scanned = 0;  // bytes after begin_ known to hold no line break
  while (true) {
    const char* start = buffer_.get() + begin_;
    const std::size_t available = end_ - begin_;
    const void* nl = std::memchr(start + scanned, '\n', available - scanned);
    if (nl != nullptr || (eof_ && available > 0)) {
      const std::size_t length =
          nl != nullptr ? static_cast<std::size_t>(static_cast<const char*>(nl) - start)
                        : available;
      ++line_number_;
      begin_ += nl != nullptr ? length + 1 : length;
      if (length > max_line_) return Status::TooLong;
      line = std::string_view(start, length);
      if (line.ends_with('\r')) line.remove_suffix(1);
      return Status::Line;
    }
    if (available > max_line_) {
      ++line_number_;
      begin_ = end_;
      skip_line();
      return Status::TooLong;
    }
    scanned = available;
    if (!refill()) {
      if (end_ == begin_) return Status::End;
      scanned = 0;  // eof_ is set: the rest is the last line
    }
  }
}

LineReader::Status LineReader::next(std::string& line) {
  std::string_view view;
  const Status status = next(view);
  line.assign(view);
  return status;
}

}  // namespace landmarc
