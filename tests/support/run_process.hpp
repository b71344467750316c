#pragma once
// Runs a program as a real child process and captures its exit status and
// output, for tests of the command-line interface.

#include <string>
#include <vector>

#include "landmarc/process.hpp"

namespace landmarc::testing {

struct ProcessResult {
  int exit_code = -1;
  std::string out;  // stdout
  std::string err;  // stderr
};

// `s` as one word for sh -c: single-quoted, each ' written as '\''.
inline std::string shell_quote(const std::string& s) {
  std::string q = "'";
  for (char c : s) {
    if (c == '\'')
      q += "'\\''";
    else
      q += c;
  }
  return q + "'";
}

inline ProcessResult run_process(const std::vector<std::string>& argv, const std::string& tmp_dir) {
  const std::string err_file = tmp_dir + "/stderr.txt";
  process::SpawnOptions o;
  o.argv = argv;
  o.capture_stdout = true;
  o.stderr_log = err_file;
  ProcessResult r;
  process::Child child(o);
  r.out = child.read_all();
  r.exit_code = child.wait().shell_code();
  r.err = process::read_text(err_file);
  return r;
}

}  // namespace landmarc::testing
