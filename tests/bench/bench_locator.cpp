// Throughput of the exact LANDMARC locator core (one thread): the paper's
// size (m = 16 references, n = 4 readers) and a large site (m = 10,000,
// n = 32), one tag at a time and in batches. Items/s = estimates/s.
//
//   bench_locator                       Google Benchmark run
//   bench_locator --export DIR          also write the workloads for
//                                       compare_sklearn.py (raw float64)
#include <benchmark/benchmark.h>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>

#include "landmarc/locator.hpp"
#include "locator_workload.hpp"

namespace landmarc::bench {
namespace {

constexpr int kPaperQueries = 4096;
constexpr int kLargeQueries = 512;

const Workload& paper() {
  static const Workload wl = paper_workload(kPaperQueries);
  return wl;
}
const Workload& large() {
  static const Workload wl = large_workload(kLargeQueries);
  return wl;
}

void run_single(benchmark::State& state, const Workload& wl) {
  LandmarcLocator locator(4, wl.refs);
  Eigen::Index q = 0;
  for (auto _ : state) {
    auto loc = locator.locate(wl.queries.col(q));
    benchmark::DoNotOptimize(loc);
    if (++q == wl.queries.cols()) q = 0;
  }
  state.SetItemsProcessed(state.iterations());
}

void run_batch(benchmark::State& state, const Workload& wl) {
  LandmarcLocator locator(4, wl.refs);
  std::vector<Location> out(static_cast<std::size_t>(wl.queries.cols()));
  for (auto _ : state) {
    locator.locate_batch(wl.queries, out);
    benchmark::DoNotOptimize(out.data());
  }
  state.SetItemsProcessed(state.iterations() * wl.queries.cols());
}

void BM_PaperSingle(benchmark::State& s) { run_single(s, paper()); }
void BM_PaperBatch(benchmark::State& s) { run_batch(s, paper()); }
void BM_LargeSingle(benchmark::State& s) { run_single(s, large()); }
void BM_LargeBatch(benchmark::State& s) { run_batch(s, large()); }

BENCHMARK(BM_PaperSingle);
BENCHMARK(BM_PaperBatch);
BENCHMARK(BM_LargeSingle)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_LargeBatch)->Unit(benchmark::kMillisecond);

void write_matrix(const std::filesystem::path& path, const Eigen::MatrixXd& m) {
  // Row-major float64, shape in a sidecar text file: numpy.fromfile reads it.
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> rm = m;
  std::ofstream(path, std::ios::binary)
      .write(reinterpret_cast<const char*>(rm.data()), static_cast<std::streamsize>(rm.size() * 8));
  std::ofstream(path.string() + ".shape") << m.rows() << " " << m.cols() << "\n";
}

void export_workloads(const std::filesystem::path& dir) {
  std::filesystem::create_directories(dir);
  for (auto [name, wl] : {std::pair{"paper", &paper()}, std::pair{"large", &large()}}) {
    write_matrix(dir / (std::string(name) + "_ref_signals.f64"), wl->refs.signals);
    write_matrix(dir / (std::string(name) + "_ref_positions.f64"), wl->refs.positions);
    write_matrix(dir / (std::string(name) + "_queries.f64"), wl->queries.transpose());
    // Our answers, so the script can check sklearn agrees before timing it.
    LandmarcLocator locator(4, wl->refs);
    std::vector<Location> out(static_cast<std::size_t>(wl->queries.cols()));
    locator.locate_batch(wl->queries, out);
    Eigen::MatrixXd pos(static_cast<Eigen::Index>(out.size()), 3);
    for (std::size_t i = 0; i < out.size(); ++i)
      pos.row(static_cast<Eigen::Index>(i)) = out[i].position;
    write_matrix(dir / (std::string(name) + "_answers.f64"), pos);
  }
}

}  // namespace
}  // namespace landmarc::bench

int main(int argc, char** argv) {
  std::vector<char*> args;
  for (int i = 0; i < argc; ++i) {
    if (std::strcmp(argv[i], "--export") == 0 && i + 1 < argc) {
      landmarc::bench::export_workloads(argv[++i]);
      continue;
    }
    args.push_back(argv[i]);
  }
  int n = static_cast<int>(args.size());
  benchmark::Initialize(&n, args.data());
  if (benchmark::ReportUnrecognizedArguments(n, args.data())) return 2;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
