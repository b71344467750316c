#pragma once
// The exit statuses every program of the project uses (README, "Command
// line"): a script can tell a mistake in what it was given from a failure
// while running.

namespace landmarc {

inline constexpr int kExitOk = 0;
inline constexpr int kExitFailure = 1;  // a runtime failure: I/O, DDS, a crashed child
inline constexpr int kExitUsage = 2;    // a bad command line, site or input file

}  // namespace landmarc
