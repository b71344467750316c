#pragma once
// The planned-swap protocol of two locators (docs/services.md, "Planned
// swap") as a pure state machine: every transition takes the state and one
// event and returns the next state plus the effects the service must carry
// out (messages to send, a writer to create, held samples to publish, a stop
// to request). No DDS, no clock, no logging inside, so every path is tested
// deterministically (tests/integration/test_services_unit.cpp).

#include <atomic>
#include <chrono>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "landmarc_internal.h"

namespace landmarc::locator_service {

// Where a planned swap splits the signals stream: samples of aggregator run
// `incarnation` from `sequence` on belong to the new instance, earlier ones
// to the old. A sample of another run belongs to the new instance (the old
// one is gone or leaving); incarnation 0 gives everything to the new one.
struct HandoverBoundary {
  std::uint64_t incarnation = 0;
  std::uint64_t sequence = 0;
  bool belongs_to_new(std::uint64_t inc, std::uint64_t seq) const {
    return incarnation == 0 || inc != incarnation || seq >= sequence;
  }
};

namespace swap {

using Clock = std::chrono::steady_clock;

// Joining holds every sample until the old instance yields; Yielding
// publishes only samples before the boundary.
enum class Role : std::uint8_t { Active, Joining, Yielding };
const char* to_string(Role role);

struct Config {
  std::string id;       // this locator's --id
  std::string replace;  // --replace: the locator taken over from; empty: none
  std::string shard;    // --shard
  int strength = 0;     // --strength
  Clock::duration timeout = std::chrono::seconds(10);  // --handover-timeout
  // Without --replace: how long a starting (or resumed) locator watches
  // landmarc/locations for another one that publishes its shard before it
  // publishes itself; zero starts it active at once.
  Clock::duration discover = Clock::duration::zero();
};

// The reason a REQUEST carries when it is a reclaim: the old instance goes
// back to reserve afterwards instead of stopping.
inline constexpr const char* kReclaim = "reclaim";

// A signals sample by its place in the aggregator's stream.
struct SampleId {
  std::uint64_t incarnation = 0;
  std::uint64_t sequence = 0;
};

struct State {
  Role role = Role::Active;
  std::string replace;       // the locator taken over from: --replace, or one found publishing
  bool discovering = false;  // Joining: still looking for a locator that publishes the shard
  bool reclaim = false;      // the swap is a reclaim: the old instance stays, in reserve
  HandoverBoundary boundary;
  bool has_boundary = false;
  std::string peer;              // the other locator of a swap in progress
  std::uint64_t session = 0;     // the swap's id (the new instance's start time)
  int strength = 0;              // ownership strength of our writer (0 until it exists)
  bool has_writer = false;       // the landmarc/locations writer exists
  int peer_matched_readers = 0;  // Joining: subscribers the old one had
  bool ready_sent = false;
  bool offered = false;              // old side: OFFER sent, READY not yet received
  bool taking_over = false;          // publishing from the boundary, old one not released yet
  bool awaiting_own_sample = false;  // took over with no held sample of ours yet
  Clock::time_point step_since{}, prepared_at{};
};

// A message to send; session, shard, strength and boundary come from the
// state after the transition.
struct Outgoing {
  std::string to;
  bus::HandoverState kind;
  std::string reason;
};

enum class Level : std::uint8_t { Info, Warn, Error };
struct Note {
  Level level;
  std::string text;
};

struct Effects {
  std::vector<Outgoing> send;
  std::optional<int> create_writer;  // create the locations writer with this strength
  bool activate = false;             // publish from now on, held samples first
  bool stop = false;                 // this instance is done
  bool drop_writer = false;          // delete the locations writer (resumed after a pause)
  std::optional<int> exit_code;
  std::vector<Note> notes;  // for the log
};

struct Step {
  State state;
  Effects effects;
};

// Before any event: Joining with no writer when `replace` is set, else
// Active with the writer at --strength.
State initial_state(const Config& config);

// What the service knows when a handover message arrives.
struct MessageContext {
  Clock::time_point now;
  SampleId last_seen;                // the newest signals sample received
  int writer_matched = 0;            // subscribers matched to our writer now
  std::span<const SampleId> held{};  // Joining: the samples held so far, oldest first
  // The sequence number of the sample received before last_seen, in the
  // same aggregator run (0: none). Tumbling samples are numbered by window,
  // so the step between the two is what "one sample later" means.
  std::uint64_t previous_seen = 0;
};
Step on_message(const State& state, const Config& config, const bus::LocatorHandover& message,
                const MessageContext& context);

// What the service knows at each worker tick.
struct TickContext {
  Clock::time_point now;
  std::uint64_t new_session = 0;  // the session id to use if a swap starts now
  int writer_matched = 0;
  bool expected_published = false;     // every tag expected since the takeover was estimated
  std::optional<bool> acknowledged{};  // asked only when wants_acknowledgment() says so
  // Discovering: the id of another locator seen publishing tags of this
  // shard since the discovery began (empty: none).
  std::string publisher_seen{};
  // Joining: a calibration is at hand, so the first window that is ours
  // can be located as soon as it arrives.
  bool calibrated = true;
};
// Taking over: whether this tick must ask the writer if every subscriber
// acknowledged our estimates (a blocking call, so the service makes it).
bool wants_acknowledgment(const State& state, const Config& config, Clock::time_point now,
                          bool expected_published);
Step on_tick(const State& state, const Config& config, const TickContext& context);

// The process was stopped (SIGSTOP, then SIGCONT), perhaps for longer than
// its lease: subscribers may have dropped it and follow a standby now. Its
// writer goes (its history would take the tags back from the standby when
// it is matched again) and it joins again as at start-up, reclaiming the
// shard from whoever publishes it. Not during a planned swap.
Step on_resumed(const State& state, const Config& config);

// What the service does with a signals sample that just arrived.
enum class SampleUse : std::uint8_t {
  Hold,             // joining: keep it until the old one yields
  ExpectAndLocate,  // the first sample of ours after a takeover: its tags are expected
  Locate,
};
struct SampleStep {
  State state;
  SampleUse use;
};
SampleStep on_sample(const State& state, SampleId sample);

// The message for `m` as this instance sends it: session, shard, strength
// and boundary from `state`, `matched_readers` subscribers of our writer.
bus::LocatorHandover to_message(const Config& config, const State& state, const Outgoing& m,
                                int matched_readers);

// Whether this instance publishes the estimates of `sample`.
bool may_publish(const State& state, SampleId sample);

// The role as the HTTP thread reads it while the worker changes it.
class SharedRole {
 public:
  void set(Role role) { role_.store(role, std::memory_order_release); }
  Role get() const { return role_.load(std::memory_order_acquire); }

 private:
  std::atomic<Role> role_{Role::Active};
};

}  // namespace swap
}  // namespace landmarc::locator_service
