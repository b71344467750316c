// The `landmarc` executable as a user runs it: golden answers on the real
// data sets, usage errors, and one-line errors for bad inputs.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <map>

#include "landmarc/csv.hpp"
#include "run_process.hpp"
#include "temp_dir.hpp"

namespace landmarc {
namespace {

namespace fs = std::filesystem;
using testing::ProcessResult;
using testing::TempDir;

const std::string kLandmarc = LANDMARC_CLI_PATH;

ProcessResult landmarc(std::vector<std::string> args, const TempDir& dir) {
  args.insert(args.begin(), kLandmarc);
  return testing::run_process(args, dir.path().string());
}

bool one_line(const std::string& s) { return !s.empty() && s.find('\n') == s.size() - 1; }

// ---- golden tests over ../shared/datasets/spachos ----------------------------

fs::path datasets_dir() { return fs::path(LANDMARC_DATASETS_DIR) / "spachos"; }

std::vector<std::string> dataset_names() {
  std::vector<std::string> names;
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(datasets_dir(), ec))
    if (fs::exists(entry.path() / "expected_landmarc_k4.csv"))
      names.push_back(entry.path().filename().string());
  std::sort(names.begin(), names.end());
  return names;
}

TEST(Datasets, Present) {
  if (!dataset_names().empty()) return;
  if (std::getenv("LANDMARC_REQUIRE_DATASETS"))
    FAIL() << "no data sets under " << datasets_dir() << " but LANDMARC_REQUIRE_DATASETS is set";
  GTEST_SKIP() << "shared data sets not found at " << datasets_dir() << ": golden tests not run";
}

class Golden : public ::testing::TestWithParam<std::string> {};

TEST_P(Golden, LocateReproducesExpectedAnswers) {
  TempDir dir;
  const fs::path d = datasets_dir() / GetParam();
  const auto out = dir.path() / "estimates.csv";
  auto r = landmarc({"locate", "--site", (d / "site.json").string(), "--readings",
                     (d / "readings.csv").string(), "--out", out.string()},
                    dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto got = read_estimates(out);
  auto want = read_estimates(d / "expected_landmarc_k4.csv");
  ASSERT_EQ(got.rejected.total(), 0u);
  ASSERT_FALSE(want.estimates.empty());
  ASSERT_EQ(got.estimates.size(), want.estimates.size());
  std::map<std::pair<double, std::string>, const Estimate*> by_key;
  for (const auto& e : got.estimates) by_key[{e.window_start_s, e.tag_id}] = &e;
  for (const auto& w : want.estimates) {
    auto it = by_key.find({w.window_start_s, w.tag_id});
    ASSERT_NE(it, by_key.end()) << "no estimate for " << w.tag_id;
    EXPECT_LE((it->second->position - w.position).cwiseAbs().maxCoeff(), 1e-6) << w.tag_id;
    EXPECT_EQ(it->second->neighbors, w.neighbors) << w.tag_id;
  }
}

INSTANTIATE_TEST_SUITE_P(Spachos, Golden, ::testing::ValuesIn(dataset_names()),
                         [](const auto& info) {
                           std::string n = info.param;
                           std::replace(n.begin(), n.end(), '-', '_');
                           return n;
                         });
GTEST_ALLOW_UNINSTANTIATED_PARAMETERIZED_TEST(Golden);

// ---- a small site written by the tests ---------------------------------------

struct Fixture {
  TempDir dir;
  fs::path site, readings, truth;
  Fixture() {
    site = dir.write("site.json", R"({"name":"cli","readers":[{"id":"R1"},{"id":"R2"}],
      "reference_tags":[{"id":"A","position":{"x":0,"y":0}},{"id":"B","position":{"x":2,"y":0}},
                        {"id":"C","position":{"x":0,"y":2}}],
      "tracking_tags":[{"id":"T","position":{"x":1,"y":0}}]})");
    readings = dir.write("readings.csv",
                         "time_s,reader_id,tag_id,value\n"
                         "0,R1,A,-50\n0,R2,A,-70\n0,R1,B,-70\n0,R2,B,-50\n"
                         "0,R1,C,-60\n0,R2,C,-80\n0,R1,T,-60\n0,R2,T,-60\n"
                         "0,R7,T,-60\n0,R1,T,strong\n");
    truth = dir.write("truth.csv", "time_s,tag_id,x,y,z\n0,T,1,0,\n");
  }
};

TEST(Cli, LocateWritesEstimatesAndReportsSkippedRows) {
  Fixture f;
  auto out = f.dir.path() / "e.csv";
  auto r = landmarc({"locate", "--site", f.site.string(), "--readings", f.readings.string(),
                     "--out", out.string(), "--k", "2"},
                    f.dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("2 rows skipped (1 bad value, 1 unknown reader)"), std::string::npos)
      << r.err;
  EXPECT_NE(r.err.find("readings.csv:10"), std::string::npos) << r.err;
  auto e = read_estimates(out);
  ASSERT_EQ(e.estimates.size(), 1u);
  EXPECT_EQ(e.estimates[0].neighbors, (std::vector<std::string>{"A", "B"}));
  EXPECT_NEAR(e.estimates[0].position.x(), 1.0, 1e-12);  // symmetric: halfway
}

TEST(Cli, EvaluatePrintsContractJson) {
  Fixture f;
  auto r = landmarc({"evaluate", "--site", f.site.string(), "--readings", f.readings.string(),
                     "--truth", f.truth.string(), "--k", "2", "--json"},
                    f.dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  ASSERT_TRUE(one_line(r.out)) << r.out;
  for (const char* key :
       {"\"count\": 1", "\"mean_m\": ", "\"p50_m\": ", "\"p90_m\": ", "\"max_m\": "})
    EXPECT_NE(r.out.find(key), std::string::npos) << key << " in " << r.out;
  EXPECT_EQ(r.out.find("\"k\""), std::string::npos);
}

TEST(Cli, EvaluateWithSeveralKWritesOneRowAndOneCurveEach) {
  Fixture f;
  auto svg = f.dir.path() / "cdf.svg";
  auto r = landmarc({"evaluate", "--site", f.site.string(), "--readings", f.readings.string(),
                     "--truth", f.truth.string(), "--k", "1,2,3", "--cdf", svg.string()},
                    f.dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  std::size_t lines = std::count(r.out.begin(), r.out.end(), '\n');
  EXPECT_EQ(lines, 4u) << r.out;  // header + 3 rows
  ASSERT_TRUE(fs::exists(svg));
  std::ifstream in(svg);
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  std::size_t curves = 0;
  for (auto p = text.find("<polyline"); p != std::string::npos; p = text.find("<polyline", p + 1))
    ++curves;
  EXPECT_EQ(curves, 3u);
}

TEST(Cli, HelpOnEverySubcommandExitsZero) {
  TempDir dir;
  for (std::vector<std::string> args :
       {std::vector<std::string>{"--help"}, {"locate", "--help"}, {"evaluate", "--help"}}) {
    auto r = landmarc(args, dir);
    EXPECT_EQ(r.exit_code, 0) << args.front();
    EXPECT_NE(r.out.find("--"), std::string::npos);
  }
}

struct BadCall {
  const char* name;
  std::vector<std::string> args;
  const char* message;
};

TEST(Cli, UsageErrorsExitTwoWithOneLine) {
  Fixture f;
  const std::string s = f.site.string(), rd = f.readings.string(),
                    o = (f.dir.path() / "o").string();
  const std::vector<BadCall> calls = {
      {"no subcommand", {}, "subcommand"},
      {"unknown subcommand", {"fly"}, "fly"},
      {"missing option", {"locate", "--site", s}, "--readings"},
      {"unknown option", {"locate", "--site", s, "--readings", rd, "--out", o, "--fast"}, "--fast"},
      {"k = 0", {"locate", "--site", s, "--readings", rd, "--out", o, "--k", "0"}, "--k"},
      {"k not a number",
       {"locate", "--site", s, "--readings", rd, "--out", o, "--k", "four"},
       "--k"},
      {"k list for locate",
       {"locate", "--site", s, "--readings", rd, "--out", o, "--k", "1,2"},
       "--k"},
      {"window 0",
       {"locate", "--site", s, "--readings", rd, "--out", o, "--window", "0"},
       "--window"},
      {"window nan",
       {"locate", "--site", s, "--readings", rd, "--out", o, "--window", "nan"},
       "--window"},
      {"unknown algorithm",
       {"locate", "--site", s, "--readings", rd, "--out", o, "--algorithm", "x"},
       "algorithm"},
  };
  for (const auto& c : calls) {
    auto r = landmarc(c.args, f.dir);
    EXPECT_EQ(r.exit_code, 2) << c.name << ": " << r.err;
    EXPECT_TRUE(one_line(r.err)) << c.name << ": '" << r.err << "'";
    EXPECT_NE(r.err.find(c.message), std::string::npos) << c.name << ": " << r.err;
  }
}

TEST(Cli, RangeErrorsOfNumericOptionsAreShortAndReadable) {
  // CLI11's own positive-number check printed the largest double in full
  // (309 digits); ours names the rule and the value.
  TempDir dir;
  const std::vector<BadCall> calls = {
      {"up --window 0", {"up", "--window", "0"}, "--window: must be a finite number > 0, got 0"},
      {"up --speed -2", {"up", "--speed", "-2"}, "--speed: must be a finite number > 0, got -2"},
      {"up --run-for -1",
       {"up", "--run-for", "-1"},
       "--run-for: must be a finite number >= 0, got -1"},
      {"up --window x", {"up", "--window", "x"}, "'x' is not a number"},
      {"up --http-port 70000", {"up", "--http-port", "70000"}, "--http-port"},
      {"swap-locator --timeout 0",
       {"swap-locator", "--site", "s.json", "--old", "a", "--new", "b", "--timeout", "0"},
       "--timeout: must be a finite number > 0, got 0"},
      {"swap-locator --strength -1",
       {"swap-locator", "--site", "s.json", "--old", "a", "--new", "b", "--strength", "-1"},
       "--strength: must be a finite number >= 0, got -1"},
      {"up --standby-aggregator in sliding mode",
       {"up", "--standby-aggregator", "--window-mode", "sliding"},
       "--standby-aggregator needs tumbling windows"},
      // Site time in ticks of an int64: 1e300 s would overflow the conversion.
      {"simulate --duration 1e300",
       {"simulate", "--site", (fs::path(LANDMARC_SITES_DIR) / "paper-standard.json").string(),
        "--duration", "1e300", "--seed", "1", "--readings", (dir.path() / "r.csv").string(),
        "--truth", (dir.path() / "t.csv").string()},
       "--duration: must be a positive number of seconds up to"},
  };
  for (const auto& c : calls) {
    auto r = landmarc(c.args, dir);
    EXPECT_EQ(r.exit_code, 2) << c.name << ": " << r.err;
    EXPECT_TRUE(one_line(r.err)) << c.name << ": '" << r.err << "'";
    EXPECT_LT(r.err.size(), 160u) << c.name << ": " << r.err;
    EXPECT_NE(r.err.find(c.message), std::string::npos) << c.name << ": " << r.err;
  }
}

TEST(Cli, BadInputFilesExitTwoNamingTheProblem) {
  Fixture f;
  const auto bad_site = f.dir.write("bad.json", R"({"readers":[{"id":"R1"},{"id":"R1"}]})");
  const auto nan_site = f.dir.write(
      "nan.json",
      R"({"readers":[{"id":"R"}],"reference_tags":[{"id":"A","position":{"x":"NaN","y":0}}]})");
  const auto empty = f.dir.write("empty.csv", "");
  const auto no_value = f.dir.write("nocol.csv", "time_s,reader_id,tag_id\n0,R1,T\n");
  const std::string o = (f.dir.path() / "o.csv").string();
  const std::vector<BadCall> calls = {
      {"duplicate reader",
       {"locate", "--site", bad_site.string(), "--readings", f.readings.string(), "--out", o},
       "duplicate id 'R1'"},
      {"NaN position",
       {"locate", "--site", nan_site.string(), "--readings", f.readings.string(), "--out", o},
       "reference_tags[0].position.x"},
      {"missing site",
       {"locate", "--site", "/no/such.json", "--readings", f.readings.string(), "--out", o},
       "/no/such.json"},
      {"empty readings",
       {"locate", "--site", f.site.string(), "--readings", empty.string(), "--out", o},
       "empty file"},
      {"missing column",
       {"locate", "--site", f.site.string(), "--readings", no_value.string(), "--out", o},
       "missing column 'value'"},
  };
  for (const auto& c : calls) {
    auto r = landmarc(c.args, f.dir);
    EXPECT_EQ(r.exit_code, 2) << c.name << ": " << r.err;
    EXPECT_TRUE(one_line(r.err)) << c.name << ": '" << r.err << "'";
    EXPECT_NE(r.err.find(c.message), std::string::npos) << c.name << ": " << r.err;
    EXPECT_FALSE(fs::exists(o)) << c.name << ": wrote output despite the error";
  }
}

// ---- write errors: a full disk is an error with its reason ------------------

// Runs landmarc with standard output sent to /dev/full; returns exit status
// and standard error.
ProcessResult landmarc_to_full_stdout(std::vector<std::string> args, const TempDir& dir) {
  std::string cmd = testing::shell_quote(kLandmarc);
  for (const auto& a : args) {
    cmd += ' ';
    cmd += testing::shell_quote(a);
  }
  // stderr into the pipe, then stdout onto the full device.
  return testing::run_process({"sh", "-c", cmd + " 2>&1 >/dev/full"}, dir.path().string());
}

TEST(CliWriteErrors, StandardOutputOnAFullDeviceExitsOneWithTheReason) {
  if (!fs::exists("/dev/full")) GTEST_SKIP() << "no /dev/full on this system";
  Fixture f;
  const std::vector<std::vector<std::string>> calls = {
      {"locate", "--site", f.site.string(), "--readings", f.readings.string(), "--out", "-"},
      {"evaluate", "--site", f.site.string(), "--readings", f.readings.string(), "--truth",
       f.truth.string(), "--json"},
      {"evaluate", "--site", f.site.string(), "--readings", f.readings.string(), "--truth",
       f.truth.string()},
  };
  for (const auto& args : calls) {
    auto r = landmarc_to_full_stdout(args, f.dir);
    EXPECT_EQ(r.exit_code, 1) << args[0] << ": " << r.out;
    EXPECT_NE(r.out.find("standard output: write failed: No space left on device"),
              std::string::npos)
        << args[0] << ": " << r.out;
  }
}

TEST(CliWriteErrors, LocateOutToStandardOutputWritesTheEstimates) {
  Fixture f;
  auto r = landmarc({"locate", "--site", f.site.string(), "--readings", f.readings.string(),
                     "--out", "-", "--k", "2"},
                    f.dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(r.out.rfind("window_start_s,tag_id,x,y,z,neighbors\n0.00000000,T,", 0), 0u) << r.out;
  EXPECT_FALSE(fs::exists(f.dir.path() / "-"));
}

TEST(CliWriteErrors, FilesOnAFullDeviceOrUnwritableExitOneWithTheReason) {
  if (!fs::exists("/dev/full")) GTEST_SKIP() << "no /dev/full on this system";
  Fixture f;
  const std::string missing_dir = (f.dir.path() / "no" / "such" / "dir" / "x").string();
  struct Call {
    std::vector<std::string> args;
    std::string message;
  };
  const std::vector<Call> calls = {
      {{"locate", "--site", f.site.string(), "--readings", f.readings.string(), "--out",
        "/dev/full"},
       "/dev/full: write failed: No space left on device"},
      {{"locate", "--site", f.site.string(), "--readings", f.readings.string(), "--out",
        missing_dir},
       missing_dir + ": cannot write: No such file or directory"},
      {{"evaluate", "--site", f.site.string(), "--readings", f.readings.string(), "--truth",
        f.truth.string(), "--cdf", "/dev/full"},
       "/dev/full: write failed: No space left on device"},
      {{"simulate", "--site", (fs::path(LANDMARC_SITES_DIR) / "paper-standard.json").string(),
        "--duration", "60", "--seed", "1", "--readings", "/dev/full", "--truth",
        (f.dir.path() / "t.csv").string()},
       "/dev/full: write failed: No space left on device"},
      {{"simulate", "--site", (fs::path(LANDMARC_SITES_DIR) / "paper-standard.json").string(),
        "--duration", "60", "--seed", "1", "--readings", (f.dir.path() / "r.csv").string(),
        "--truth", "/dev/full"},
       "/dev/full: write failed: No space left on device"},
  };
  for (const auto& c : calls) {
    auto r = landmarc(c.args, f.dir);
    EXPECT_EQ(r.exit_code, 1) << c.args[0] << ": " << r.err;
    EXPECT_NE(r.err.find(c.message), std::string::npos) << c.args[0] << ": " << r.err;
  }
}

}  // namespace
}  // namespace landmarc
