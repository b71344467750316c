// --source replay: a readings CSV, paced by its time_s (or --rate).
#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <optional>
#include <thread>

#include "batcher.hpp"
#include "landmarc/csv.hpp"
#include "landmarc/gateway/gateway.hpp"
#include "landmarc/gateway/source.hpp"
#include "landmarc/tag_table.hpp"

namespace landmarc::gateway {

namespace {

class ReplaySource final : public Source {
 public:
  explicit ReplaySource(const SourceContext& c) : c_(c) {
    if (c.options.readings.empty()) throw dds::ConfigError("--source replay needs --readings FILE");
  }

  int run(SourceHost& host, dds::StopSource& stop) override {
    using Clock = std::chrono::steady_clock;
    const auto& o = c_.options;
    TagTable tags(c_.site);
    std::optional<obs::StageTimer> decoding(std::in_place, c_.counters.stage_decode);
    auto file = read_readings(o.readings, c_.site, tags);
    if (file.rejected.total()) spdlog::warn("{}: {}", o.readings, file.rejected.summary());
    const auto unknown = file.rejected.of(RejectReason::UnknownReader);
    c_.counters.reject(Reject::UnknownReader, unknown);
    c_.counters.reject(Reject::BadValue, file.rejected.total() - unknown);
    auto& rows = file.readings;
    // Event-time order, so no window is closed before all of its data is
    // in; equal times keep file order.
    std::stable_sort(rows.begin(), rows.end(),
                     [](const Reading& a, const Reading& b) { return a.time_s < b.time_s; });
    decoding->set_items(rows.size());
    decoding.reset();
    spdlog::info("replaying {} detections from {} at {}", rows.size(), o.readings,
                 o.rate > 0      ? fmt::format("{} detections/s", o.rate)
                 : c_.speed == 0 ? std::string("maximum speed")
                                 : fmt::format("{}x real time", c_.speed));
    host.wait_for_subscriber(stop);
    auto& batcher = host.batcher();
    const auto start = Clock::now();
    const double t0 = rows.empty() ? 0 : rows.front().time_s;
    for (std::size_t i = 0; i < rows.size() && !stop.stop_requested(); ++i) {
      const auto& r = rows[i];
      double due_s = -1;
      if (o.rate > 0)
        due_s = static_cast<double>(i) / o.rate;
      else if (c_.speed > 0)
        due_s = (r.time_s - t0) / c_.speed;
      if (due_s >= 0) {
        const auto due = start + std::chrono::duration_cast<Clock::duration>(
                                     std::chrono::duration<double>(due_s));
        while (Clock::now() < due && !stop.stop_requested()) {
          batcher.maybe_flush(&stop);
          std::this_thread::sleep_for(
              std::min<Clock::duration>(due - Clock::now(), batcher.time_to_flush()));
        }
      }
      batcher.add(r.reader, tags.id(r.tag), r.value, r.time_s, &stop);
      if ((i & 1023) == 0) {
        batcher.maybe_flush(&stop);
        host.heartbeat();
      }
    }
    if (stop.stop_requested()) {
      spdlog::info("replay stopped after {} of {} detections", c_.counters.detections_in.load(),
                   rows.size());
      batcher.flush(nullptr);
      return dds::kExitOk;
    }
    host.finish_stream();
    host.heartbeat(true);
    return dds::kExitOk;
  }

 private:
  SourceContext c_;
};

}  // namespace

std::unique_ptr<Source> make_replay_source(const SourceContext& c) {
  return std::make_unique<ReplaySource>(c);
}

}  // namespace landmarc::gateway
