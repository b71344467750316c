#include "landmarc/gateway/live_ingest.hpp"

#include <spdlog/spdlog.h>

#include <cmath>

namespace landmarc::gateway {

LiveIngest::LiveIngest(const Site& site, GatewayCounters& counters, double max_clock_skew_s)
    : site_(site),
      counters_(counters),
      max_skew_s_(max_clock_skew_s),
      range_(physical_range(site.signal)) {}

Reject LiveIngest::check(const RawDetection& d, double receive_s) const {
  if (!range_.contains(d.value)) return Reject::OutOfRange;
  // Written so that NaN fails too.
  if (!(std::fabs(d.time_s - receive_s) <= max_skew_s_)) return Reject::ClockSkew;
  return Reject::None;
}

bool LiveIngest::admit(const RawDetection& d, double receive_s, std::string_view peer,
                       DetectionSink& sink) {
  if (const auto r = check(d, receive_s); r != Reject::None) {
    reject(peer, r, {},
           r == Reject::OutOfRange
               ? fmt::format("value {} outside [{}, {}]", d.value, range_.min, range_.max)
               : fmt::format("time_s {:.3f} is {:.3f} s from the receive time (limit {} s)",
                             d.time_s, d.time_s - receive_s, max_skew_s_));
    return false;
  }
  sink.add(d.reader, d.tag_id, d.value, d.time_s);
  return true;
}

void LiveIngest::reject(std::string_view peer, Reject r, std::string_view unknown_id,
                        std::string_view detail) {
  counters_.reject(r);
  std::lock_guard lock(log_mutex_);
  if (r == Reject::UnknownReader) {
    // Once per id; the set is bounded so a hostile client cannot grow it.
    std::string id(unknown_id.substr(0, kMaxIdLength));
    if (unknown_logged_.size() < kLoggedUnknownIds && unknown_logged_.insert(id).second)
      spdlog::warn(
          "{}: reader '{}' is not in site '{}' (its detections are counted and dropped; "
          "logged once)",
          escape_for_log(peer), escape_for_log(unknown_id), escape_for_log(site_.name));
    return;
  }
  const int n = ++logged_[static_cast<int>(r)];
  if (n > kLoggedPerCause) return;
  spdlog::warn(
      "{}: rejected input ({}{}{}){}", escape_for_log(peer), to_string(r),
      detail.empty() ? "" : ": ", escape_for_log(detail, 160),
      n == kLoggedPerCause ? "; further rejects of this kind are counted, not logged" : "");
}

}  // namespace landmarc::gateway
