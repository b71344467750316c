#pragma once
// Secrets (an MQTT broker's password) come from a file, never from the
// command line, where every user of the machine can read them in ps.

#include <string>

namespace landmarc {

// The first line of the file at `path`, without surrounding blanks.
// Throws std::runtime_error naming the file when it cannot be read.
std::string read_secret_file(const std::string& path);

}  // namespace landmarc
