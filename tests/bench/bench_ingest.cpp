// Ingest throughput: the readings CSV parser (rows/s on one core) and the
// site loader on a site with 100,000 tags. Prints its figures; with
// --export DIR it also leaves the workload there for compare_sklearn.py
// (site.json, readings.csv and the raw float64 matrices).
//
//   bench_ingest [--export DIR [--reuse]] [--repeats N]
//
// The readings workload: a 100 m site, 36 readers on a 6 x 6 grid, 10,000
// reference tags on a 1 m grid and 20,000 tracking tags, every tag heard by
// every reader once: 1.08 M rows, values at the 0.1 dB resolution of real
// readers.
#include <fmt/format.h>
#include <fmt/os.h>

#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <string>

#include <time.h>
#include <unistd.h>

#include "landmarc/csv.hpp"
#include "landmarc/locator.hpp"
#include "landmarc/site.hpp"
#include "landmarc/tag_table.hpp"
#include "landmarc/worker_pool.hpp"
#include "locator_workload.hpp"

namespace landmarc::bench {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

constexpr int kRefsSide = 100, kReadersSide = 6, kTracking = 20'000;
constexpr double kSizeM = 100.0;

double seconds_since(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

// CPU time of this thread: on a shared machine the wall time also counts the
// time other processes held the core.
double thread_cpu_s() {
  timespec ts{};
  ::clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

std::string reader_id(int r) { return fmt::format("R{:02}", r); }
std::string ref_id(int j) { return fmt::format("REF{:05}", j); }
std::string tag_id(int q) { return fmt::format("TAG{:05}", q); }

void write_matrix(const fs::path& path, const Eigen::MatrixXd& m) {
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> rm = m;
  std::ofstream(path, std::ios::binary)
      .write(reinterpret_cast<const char*>(rm.data()), static_cast<std::streamsize>(rm.size() * 8));
  std::ofstream(path.string() + ".shape") << m.rows() << " " << m.cols() << "\n";
}

// The workload's signals rounded to 0.1 dB, exactly as the CSV states them.
Workload issue_workload() {
  Workload wl = make_workload(kRefsSide, kReadersSide, kReadersSide, kSizeM, kTracking, 16);
  auto round_tenth = [](double v) { return std::round(v * 10.0) / 10.0; };
  wl.refs.signals = wl.refs.signals.unaryExpr(round_tenth);
  wl.queries = wl.queries.unaryExpr(round_tenth);
  return wl;
}

// Writes site.json, readings.csv and the matrices of the workload.
void write_workload(const fs::path& dir) {
  const Workload wl = issue_workload();
  const int n = kReadersSide * kReadersSide;
  {
    auto site = fmt::output_file((dir / "site.json").string());
    site.print(
        "{{\"name\": \"bench-36x10000\", \"signal\": \"RSSI_DBM\", \"locator\": {{\"k\": "
        "4}},\n\"readers\": [");
    for (int i = 0; i < kReadersSide; ++i)
      for (int j = 0; j < kReadersSide; ++j)
        site.print("{}{{\"id\": \"{}\", \"position\": {{\"x\": {}, \"y\": {}}}}}",
                   i + j == 0 ? "" : ",\n", reader_id(i * kReadersSide + j),
                   (i + 0.5) * kSizeM / kReadersSide, (j + 0.5) * kSizeM / kReadersSide);
    site.print("],\n\"reference_tags\": [");
    for (Eigen::Index j = 0; j < wl.refs.positions.rows(); ++j)
      site.print("{}{{\"id\": \"{}\", \"position\": {{\"x\": {}, \"y\": {}}}}}",
                 j == 0 ? "" : ",\n", ref_id(static_cast<int>(j)), wl.refs.positions(j, 0),
                 wl.refs.positions(j, 1));
    site.print("],\n\"tracking_tags\": [");
    for (int q = 0; q < kTracking; ++q)
      site.print("{}{{\"id\": \"{}\"}}", q == 0 ? "" : ",\n", tag_id(q));
    site.print("]}}\n");
  }
  {
    auto csv = fmt::output_file((dir / "readings.csv").string());
    csv.print("time_s,reader_id,tag_id,value\n");
    for (Eigen::Index j = 0; j < wl.refs.signals.rows(); ++j)
      for (int r = 0; r < n; ++r)
        csv.print("0.5,{},{},{:.1f}\n", reader_id(r), ref_id(static_cast<int>(j)),
                  wl.refs.signals(j, r));
    for (int q = 0; q < kTracking; ++q)
      for (int r = 0; r < n; ++r)
        csv.print("0.5,{},{},{:.1f}\n", reader_id(r), tag_id(q), wl.queries(r, q));
  }
  write_matrix(dir / "issue_ref_signals.f64", wl.refs.signals);
  write_matrix(dir / "issue_ref_positions.f64", wl.refs.positions);
  write_matrix(dir / "issue_queries.f64", wl.queries.transpose());
}

// A site listing 100,000 tags one by one (10,000 reference, 90,000 tracking):
// the loader's worst case, no generators.
void write_big_site(const fs::path& path) {
  auto site = fmt::output_file(path.string());
  site.print("{{\"name\": \"bench-100k-tags\", \"readers\": [");
  for (int r = 0; r < 64; ++r)
    site.print("{}{{\"id\": \"W{:02}\", \"position\": {{\"x\": {}, \"y\": {}, \"z\": 4}}}}",
               r == 0 ? "" : ",\n", r, 6.25 + 12.5 * (r % 8), 6.25 + 12.5 * (r / 8));
  site.print("],\n\"reference_tags\": [");
  for (int j = 0; j < 10'000; ++j)
    site.print("{}{{\"id\": \"{}\", \"position\": {{\"x\": {}, \"y\": {}}}}}", j == 0 ? "" : ",\n",
               ref_id(j), j % 100 + 0.5, j / 100 + 0.5);
  site.print("],\n\"tracking_tags\": [");
  for (int q = 0; q < 90'000; ++q) site.print("{}{{\"id\": \"T{:05}\"}}", q == 0 ? "" : ",\n", q);
  site.print("]}}\n");
}

int run(const fs::path& dir, int repeats, bool reuse) {
  if (!reuse || !fs::exists(dir / "readings.csv")) write_workload(dir);
  const Site site = load_site(dir / "site.json");
  const auto csv = dir / "readings.csv";
  const double mib = static_cast<double>(fs::file_size(csv)) / (1 << 20);
  double best = INFINITY, best_cpu = INFINITY;
  std::size_t rows = 0;
  for (int i = 0; i < repeats; ++i) {
    TagTable tags(site);
    const auto start = Clock::now();
    const double cpu_start = thread_cpu_s();
    const auto file = read_readings(csv, site, tags);
    best = std::min(best, seconds_since(start));
    best_cpu = std::min(best_cpu, thread_cpu_s() - cpu_start);
    rows = file.readings.size() + file.rejected.total();
    if (file.rejected.total() != 0 || file.readings.size() != 1'080'000) {
      std::cerr << "bench_ingest: unexpected parse: " << file.readings.size() << " rows, "
                << file.rejected.summary() << "\n";
      return 1;
    }
  }
  fmt::print(
      "readings_csv rows={} MiB={:.1f} wall_s={:.4f} rows_per_s={:.0f} MiB_per_s={:.0f} "
      "cpu_s={:.4f} rows_per_cpu_s={:.0f}\n",
      rows, mib, best, rows / best, mib / best, best_cpu, rows / best_cpu);
  // The same file read in parts on every core, as `landmarc locate` reads it.
  {
    WorkerPool pool(WorkerPool::hardware_threads());
    double wall = INFINITY;
    for (int i = 0; i < repeats; ++i) {
      TagTable tags(site);
      const auto start = Clock::now();
      const auto file = read_readings(csv, site, tags, &pool);
      wall = std::min(wall, seconds_since(start));
      if (file.readings.size() + file.rejected.total() != rows) {
        std::cerr << "bench_ingest: the read in parts differs from the one-thread read\n";
        return 1;
      }
    }
    fmt::print("readings_csv_parts threads={} rows={} wall_s={:.4f} rows_per_s={:.0f}\n",
               pool.size(), rows, wall, rows / wall);
  }
  if (reuse) return 0;

  // The locator alone on the same workload (what compare_sklearn.py sets
  // beside scikit-learn and FAISS): one thread, then every core.
  {
    const Workload wl = issue_workload();
    LandmarcLocator locator(4, wl.refs);
    std::vector<Location> out(static_cast<std::size_t>(wl.queries.cols()));
    for (unsigned threads : {1u, WorkerPool::hardware_threads()}) {
      WorkerPool pool(threads);
      double wall = INFINITY;
      for (int i = 0; i < repeats; ++i) {
        const auto start = Clock::now();
        locator.locate_batch(wl.queries, out, &pool);
        wall = std::min(wall, seconds_since(start));
      }
      fmt::print("locate_compute threads={} tags={} wall_s={:.4f} estimates_per_s={:.0f}\n",
                 threads, out.size(), wall, static_cast<double>(out.size()) / wall);
    }
  }

  const auto big = dir / "site-100k-tags.json";
  write_big_site(big);
  // Site loading: wall time (best of the repeats) and CPU time.
  for (const auto& [label, path] :
       {std::pair{"site_100k_listed", big},
        std::pair{"site_warehouse", fs::path(LANDMARC_SITES_DIR) / "warehouse.json"}}) {
    double site_best = INFINITY, site_cpu = INFINITY;
    std::size_t tags = 0;
    for (int i = 0; i < repeats; ++i) {
      const auto start = Clock::now();
      const double cpu_start = thread_cpu_s();
      const Site s = load_site(path);
      site_best = std::min(site_best, seconds_since(start));
      site_cpu = std::min(site_cpu, thread_cpu_s() - cpu_start);
      tags = s.reference_tags.size() + s.tracking_tags.size();
    }
    fmt::print("{} tags={} wall_s={:.4f} cpu_s={:.4f}\n", label, tags, site_best, site_cpu);
  }
  return 0;
}

}  // namespace
}  // namespace landmarc::bench

int main(int argc, char** argv) {
  std::filesystem::path dir;
  int repeats = 3;
  bool reuse = false;
  for (int i = 1; i < argc; ++i) {
    if (std::strcmp(argv[i], "--export") == 0 && i + 1 < argc) {
      dir = argv[++i];
    } else if (std::strcmp(argv[i], "--reuse") == 0) {
      reuse = true;  // parse an exported workload again, nothing else
    } else if (std::strcmp(argv[i], "--repeats") == 0 && i + 1 < argc) {
      repeats = std::max(1, std::atoi(argv[++i]));
    } else {
      std::cerr << "usage: bench_ingest [--export DIR] [--repeats N]\n";
      return 2;
    }
  }
  const bool temporary = dir.empty();
  if (temporary)
    dir = std::filesystem::temp_directory_path() / fmt::format("bench_ingest.{}", ::getpid());
  std::filesystem::create_directories(dir);
  int rc = 0;
  try {
    rc = landmarc::bench::run(dir, repeats, reuse);
  } catch (const std::exception& e) {
    std::cerr << "bench_ingest: " << e.what() << "\n";
    rc = 1;
  }
  if (temporary) std::filesystem::remove_all(dir);
  return rc;
}
