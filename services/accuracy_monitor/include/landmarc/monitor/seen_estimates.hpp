#pragma once
// The (tag, window stamp) pairs a monitor has counted, so a redelivered or
// twice-published estimate is not counted again. Bounded: beyond `capacity`
// the pair counted longest ago is forgotten (not the smallest tag id, which
// would forget a busy tag's newest windows first).

#include <cstddef>
#include <cstdint>
#include <deque>
#include <set>
#include <string>
#include <utility>

namespace landmarc::monitor {

class SeenEstimates {
 public:
  explicit SeenEstimates(std::size_t capacity) : capacity_(capacity) {}

  // True the first time (tag, stamp) is offered while remembered.
  bool first_time(const std::string& tag, std::uint64_t stamp_ns) {
    auto [it, inserted] = seen_.emplace(tag, stamp_ns);
    if (!inserted) return false;
    order_.push_back(it);
    if (order_.size() > capacity_) {
      seen_.erase(order_.front());
      order_.pop_front();
    }
    return true;
  }
  std::size_t size() const { return seen_.size(); }

 private:
  using Set = std::set<std::pair<std::string, std::uint64_t>>;
  std::size_t capacity_;
  Set seen_;
  std::deque<Set::iterator> order_;  // insertion order; set iterators stay valid
};

}  // namespace landmarc::monitor
