// --source sim: the built-in radio simulator, on a simulated clock.
#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>
#include <thread>

#include "batcher.hpp"
#include "landmarc/gateway/gateway.hpp"
#include "landmarc/gateway/source.hpp"
#include "landmarc/tag_table.hpp"
#ifdef LANDMARC_HAVE_SIMULATOR
#include "landmarc/simulator.hpp"
#endif

namespace landmarc::gateway {

namespace {

#ifdef LANDMARC_HAVE_SIMULATOR
class SimSource final : public Source {
 public:
  explicit SimSource(const SourceContext& c) : c_(c) {
    if (c.options.clock_origin_s > 0) {
      if (c.speed == 0) throw dds::ConfigError("--clock-origin needs a numeric --speed, not max");
      if (c.options.clock_origin_s > wall_s())
        throw dds::ConfigError(
            fmt::format("--clock-origin: {} is in the future", c.options.clock_origin_s));
    }
  }

  static double wall_s() { return static_cast<double>(dds::wall_ns()) / 1e9; }

  int run(SourceHost& host, dds::StopSource& stop) override {
    using Clock = std::chrono::steady_clock;
    const auto& site = c_.site;
    const auto& o = c_.options;
    Simulator sim(site, o.seed);
    TagTable tags(site);
    spdlog::info("simulating site '{}' ({} readers, {} reference and {} tracking tags) at {}",
                 site.name, site.reader_count(), site.reference_tags.size(),
                 site.tracking_tags.size(),
                 c_.speed == 0 ? std::string("maximum speed")
                               : fmt::format("{}x real time (simulated clock)", c_.speed));
    host.wait_for_subscriber(stop);
    // Site time goes on from where a gateway started at the origin would be
    // now, so a restarted gateway does not go back in event time (whole
    // milliseconds, as the simulator's times are).
    if (o.clock_origin_s > 0) {
      offset_s_ = std::round((wall_s() - o.clock_origin_s) * c_.speed * 1000) / 1000;
      spdlog::info("site time starts at {:.3f} s (--clock-origin)", offset_s_);
    }
    auto& batcher = host.batcher();
    std::vector<Reading> out;
    bus::TruthPosition truth;
    double next_truth = 0;
    // A still tag's truth goes out until one write of it is accepted.
    std::vector<char> still_sent(site.tracking_tags.size(), 0);
    std::uint64_t truth_refused = 0;
    const auto report_refused = [&] {
      if (truth_refused > 0)
        spdlog::warn("{} ground-truth writes refused by the DDS writer", truth_refused);
    };
    const auto start = Clock::now();
    const auto step = std::chrono::milliseconds(20);
    // At most this much site time per step, so that a gateway held up by
    // back-pressure (an aggregator waiting for a slow locator) catches up in
    // steps of bounded size: one step over the minutes it fell behind held
    // all their readings at once (600 MB on the live warehouse).
    const double max_step_s = std::max(1.0, 0.5 * c_.speed);
    bool behind = false;
    while (!stop.stop_requested()) {
      double target = sim.now() + 1.0;  // maximum speed: one site second per step
      if (c_.speed > 0) {
        if (!behind) std::this_thread::sleep_for(step);
        target = std::chrono::duration<double>(Clock::now() - start).count() * c_.speed;
      }
      if (o.duration_s > 0) target = std::min(target, o.duration_s);
      behind = target > sim.now() + max_step_s;
      target = std::min(target, sim.now() + max_step_s);
      while (next_truth <= target) {
        for (std::size_t i = 0; i < site.tracking_tags.size(); ++i) {
          // A tag that does not move has one truth, sent in the first round
          // (the topic is TRANSIENT_LOCAL, so later subscribers get it too):
          // resending it every period would be 100,000 samples a second on
          // the warehouse for every truth subscriber to take.
          if (!sim.is_moving(i) && still_sent[i]) continue;
          const Vec3 p = sim.true_position(i, next_truth);
          truth.tag_id(site.tracking_tags[i].id);
          truth.x(p.x());
          truth.y(p.y());
          truth.z(p.z());
          truth.stamp_ns(dds::to_stamp_ns(next_truth + offset_s_));
          if (host.truth_writer().write(truth)) {
            still_sent[i] = 1;
          } else if (truth_refused++ == 0) {
            spdlog::warn(
                "tag '{}': ground truth refused by the DDS writer; sent again next "
                "period (the total is logged at the end)",
                site.tracking_tags[i].id);
          }
        }
        next_truth += o.truth_period_s;
      }
      out.clear();
      if (target > sim.now()) sim.advance(target, out);
      for (const auto& r : out)
        batcher.add(r.reader, tags.id(r.tag), r.value, r.time_s + offset_s_, &stop);
      batcher.flush(&stop);
      host.heartbeat();
      if (o.duration_s > 0 && sim.now() >= o.duration_s) {
        report_refused();
        host.finish_stream();
        return dds::kExitOk;
      }
    }
    batcher.flush(nullptr);
    report_refused();
    return dds::kExitOk;
  }

 private:
  SourceContext c_;
  double offset_s_ = 0;
};
#endif

}  // namespace

std::unique_ptr<Source> make_sim_source(const SourceContext& c) {
#ifdef LANDMARC_HAVE_SIMULATOR
  return std::make_unique<SimSource>(c);
#else
  (void)c;
  throw dds::ConfigError("--source sim: this build has no simulator; use replay or tcp");
#endif
}

}  // namespace landmarc::gateway
