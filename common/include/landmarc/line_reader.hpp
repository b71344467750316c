#pragma once
// Reads text lines from a file through one large buffer, without ever holding
// more than one bounded line in memory: an over-long line is reported and
// skipped, not buffered. Lines come back as views into the buffer, so a
// reader of millions of rows allocates nothing per row.

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <string_view>

namespace landmarc {

class LineReader {
 public:
  enum class Status { Line, TooLong, End };

  static constexpr std::size_t kDefaultMaxLine = 64 * 1024;
  static constexpr std::size_t kChunk = 1 << 20;  // bytes read per system call
  // The same for one of several readers of a file, whose buffers together
  // should stay small.
  static constexpr std::size_t kRangeChunk = 1 << 18;

  // Throws std::runtime_error naming the file when it cannot be opened or is
  // a directory.
  explicit LineReader(const std::filesystem::path& path, std::size_t max_line = kDefaultMaxLine);
  // Only the bytes [begin, end) of a regular file, `begin` the start of a
  // line: one of several readers sharing a file. line_number() counts from
  // the range's first line.
  LineReader(const std::filesystem::path& path, std::size_t begin, std::size_t end,
             std::size_t max_line = kDefaultMaxLine);
  ~LineReader();
  LineReader(const LineReader&) = delete;
  LineReader& operator=(const LineReader&) = delete;

  // Next line without its line break (CR LF or LF), valid until the next
  // call. On TooLong the rest of the line has been skipped and `line` is
  // empty. Throws std::runtime_error on a read error.
  Status next(std::string_view& line);

  // The same, copied into `line`.
  Status next(std::string& line);

  // 1-based number of the line last returned.
  std::size_t line_number() const { return line_number_; }

  // Size of the file when it was opened (0 for a pipe or a device).
  std::size_t size_hint() const { return size_hint_; }

  // Byte offset in the file of the first line not yet returned.
  std::size_t offset() const { return read_pos_ - (end_ - begin_); }

 private:
  struct ReadSize {
    std::size_t bytes;
  };
  LineReader(const std::filesystem::path& path, std::size_t max_line, ReadSize read);
  // Moves the unread bytes to the front and reads more after them; false at
  // the end of the file.
  bool refill();
  // Discards input up to and including the next line break.
  void skip_line();

  std::filesystem::path path_;
  int fd_ = -1;
  std::size_t max_line_;
  std::size_t capacity_;
  std::unique_ptr<char[]> buffer_;
  std::size_t begin_ = 0, end_ = 0;
  bool eof_ = false;
  std::size_t line_number_ = 0;
  std::size_t size_hint_ = 0;
  std::size_t read_pos_ = 0;      // file offset of the next byte to read
  std::size_t limit_ = SIZE_MAX;  // file offset where the range ends
  bool ranged_ = false;           // reads with pread from read_pos_
};

}  // namespace landmarc
