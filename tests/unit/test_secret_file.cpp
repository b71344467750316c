#include "landmarc/secret_file.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <string>

namespace {

namespace fs = std::filesystem;

fs::path write_file(const std::string& name, const std::string& text) {
  const fs::path p = fs::temp_directory_path() / (name + "-" + std::to_string(::getpid()));
  std::ofstream(p, std::ios::binary) << text;
  return p;
}

TEST(SecretFile, FirstLineWithoutBlanksOrLineBreak) {
  const auto p = write_file("secret-crlf", "  s3cret pass \r\nsecond line\n");
  EXPECT_EQ(landmarc::read_secret_file(p.string()), "s3cret pass");
  fs::remove(p);
}

TEST(SecretFile, EmptyFileGivesAnEmptySecret) {
  const auto p = write_file("secret-empty", "");
  EXPECT_EQ(landmarc::read_secret_file(p.string()), "");
  fs::remove(p);
}

TEST(SecretFile, MissingFileIsAnErrorNamingIt) {
  const std::string path = "/nonexistent/landmarc-secret";
  try {
    landmarc::read_secret_file(path);
    FAIL() << "no error for a missing file";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(path), std::string::npos) << e.what();
  }
}

}  // namespace
