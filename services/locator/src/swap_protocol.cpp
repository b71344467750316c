#include "landmarc/locator_service/swap_protocol.hpp"

#include <fmt/format.h>

#include <algorithm>

#include "landmarc/exit_codes.hpp"

namespace landmarc::locator_service::swap {

namespace {

void note(Effects& e, Level level, std::string text) {
  e.notes.push_back({level, std::move(text)});
}

// Publishes everything from now on (and what was held while joining).
void activate(State& s, Effects& e, const Config& config, const char* why) {
  if (!s.has_writer) {
    s.has_writer = true;
    s.strength = config.strength;
    e.create_writer = config.strength;
  }
  s.role = Role::Active;
  e.activate = true;
  note(e, Level::Info, fmt::format("publishing landmarc/locations: {}", why));
}

// The old instance: a new one asks for the shard.
void on_request(State& s, Effects& e, const Config& config, const bus::LocatorHandover& h,
                const std::string& from, const MessageContext& c) {
  if (s.role != Role::Active || (!s.peer.empty() && s.peer != from)) {
    if (h.session() != s.session)
      note(e, Level::Warn,
           fmt::format("swap request from '{}' ignored: this locator is in another swap", from));
    return;
  }
  if (h.session() == s.session && s.peer == from) return;  // repeated
  s.session = h.session();
  if (h.shard().to_string() != config.shard) {
    note(e, Level::Error,
         fmt::format("swap request from '{}' refused: it serves shard {}, this one {}", from,
                     h.shard().to_string(), config.shard));
    e.send.push_back({from, bus::HANDOVER_REFUSED,
                      fmt::format("shard {} differs from '{}''s shard {}", h.shard().to_string(),
                                  config.id, config.shard)});
    return;
  }
  s.peer = from;
  s.offered = true;
  s.reclaim = h.reason().to_string() == kReclaim;
  s.step_since = c.now;
  note(e, Level::Info,
       fmt::format("swap requested by '{}': offering strength {}, {} subscriber(s)", from,
                   s.strength, c.writer_matched));
  e.send.push_back({from, bus::HANDOVER_OFFER, {}});
}

// The new instance: the old one has named the first sample that is ours.
void on_yielded(State& s, Effects& e, const Config& config, const bus::LocatorHandover& h,
                const MessageContext& c) {
  s.boundary = {h.incarnation(), h.from_sequence()};
  s.has_boundary = true;
  std::size_t earlier = 0;
  for (const auto& held : c.held)
    if (!s.boundary.belongs_to_new(held.incarnation, held.sequence)) ++earlier;
  s.awaiting_own_sample = earlier == c.held.size();
  if (!c.held.empty() && c.held.front().incarnation == s.boundary.incarnation &&
      c.held.front().sequence > s.boundary.sequence)
    note(e, Level::Error,
         fmt::format("samples {}..{} were dropped while joining: their estimates are lost",
                     s.boundary.sequence, c.held.front().sequence - 1));
  note(e, Level::Info,
       fmt::format("'{}' yielded from sample {} ({} held samples were its to publish)",
                   h.sender().to_string(), s.boundary.sequence, earlier));
  // Every tag seen while joining must come from us before the old one may
  // go: until then it stays matched (silent), so no weaker standby takes a
  // tag over for a window we publish too.
  s.taking_over = true;
  s.step_since = c.now;
  activate(s, e, config, s.reclaim ? "took the shard back" : "took over in a planned swap");
}

}  // namespace

const char* to_string(Role role) {
  switch (role) {
    case Role::Active:
      return "active";
    case Role::Joining:
      return "joining";
    case Role::Yielding:
      return "yielding";
  }
  return "unknown";
}

State initial_state(const Config& config) {
  State s;
  s.replace = config.replace;
  if (!config.replace.empty()) {
    s.role = Role::Joining;
  } else if (config.discover > Clock::duration::zero()) {
    s.role = Role::Joining;
    s.discovering = true;
  } else {
    s.has_writer = true;
    s.strength = config.strength;
  }
  return s;
}

Step on_resumed(const State& state, const Config& config) {
  Step step{state, {}};
  if (!config.replace.empty() || state.role != Role::Active || state.taking_over || state.offered ||
      config.discover == Clock::duration::zero())
    return step;
  auto& s = step.state;
  s = initial_state(config);
  s.session = state.session;  // replies to an old session stay ignored
  step.effects.drop_writer = state.has_writer;
  note(step.effects, Level::Warn,
       "continued after a stop: subscribers may follow another locator now; joining again");
  return step;
}

Step on_message(const State& state, const Config& config, const bus::LocatorHandover& h,
                const MessageContext& c) {
  Step step{state, {}};
  State& s = step.state;
  Effects& e = step.effects;
  if (h.receiver().to_string() != config.id) return step;
  const std::string from = h.sender().to_string();
  const bool from_replaced = from == s.replace && h.session() == s.session;
  const bool from_peer = from == s.peer && h.session() == s.session;
  switch (h.state()) {
    case bus::HANDOVER_REQUEST:
      on_request(s, e, config, h, from, c);
      break;
    case bus::HANDOVER_READY:  // old instance: go silent from the sample after next
      if (!from_peer || s.role != Role::Active) break;
      // One sample of lead: the old one still publishes the next sample, so
      // YIELDED has a whole update interval to reach the new one before the
      // first sample that is its own arrives.
      {
        const std::uint64_t last = c.last_seen.sequence;
        const std::uint64_t step =
            c.previous_seen && c.previous_seen < last ? last - c.previous_seen : 1;
        s.boundary = {c.last_seen.incarnation, last + 2 * step};
      }
      s.has_boundary = true;
      s.role = Role::Yielding;
      s.offered = false;
      s.step_since = c.now;
      note(e, Level::Info,
           fmt::format("yielding to '{}' from signals sample {} of aggregator run {}", from,
                       s.boundary.sequence, s.boundary.incarnation));
      e.send.push_back({from, bus::HANDOVER_YIELDED, {}});
      break;
    case bus::HANDOVER_TAKEN:
      if (!from_peer || s.role != Role::Yielding) break;
      if (s.reclaim) {
        // The stronger one is back: stay matched, in reserve.
        note(e, Level::Info,
             fmt::format("'{}' publishes from sample {} on: handed back, in reserve now", from,
                         s.boundary.sequence));
        s.role = Role::Active;
        s.has_boundary = false;
        s.reclaim = false;
        s.peer.clear();
        break;
      }
      note(e, Level::Info,
           fmt::format("'{}' publishes from sample {} on: handed over, stopping", from,
                       s.boundary.sequence));
      e.stop = true;
      break;
    case bus::HANDOVER_OFFER: {  // the new instance
      if (s.role != Role::Joining || !from_replaced || s.has_writer) break;
      if (s.reclaim && h.strength() >= static_cast<std::uint32_t>(std::max(config.strength, 0))) {
        // Not the stronger: publish too, in reserve (subscribers keep
        // following '{}'), and let it drop its offer.
        note(e, Level::Info,
             fmt::format("'{}' (strength {}) is at least as strong as this one ({}): in reserve",
                         from, h.strength(), config.strength));
        e.send.push_back({from, bus::HANDOVER_REFUSED, "in reserve"});
        s.reclaim = false;
        s.replace.clear();
        activate(s, e, config, "in reserve behind a stronger locator");
        break;
      }
      int strength = config.strength;
      if (strength <= static_cast<int>(h.strength())) {
        strength = static_cast<int>(h.strength()) + 1;
        note(e, Level::Info,
             fmt::format("strength {} raised to {} to outrank '{}'", config.strength, strength,
                         from));
      }
      s.has_writer = true;
      s.strength = strength;
      e.create_writer = strength;
      s.peer_matched_readers = static_cast<int>(h.matched_readers());
      s.step_since = c.now;
      note(e, Level::Info,
           fmt::format("'{}' offers the handover; waiting for {} subscriber(s) to match", from,
                       s.peer_matched_readers));
      break;
    }
    case bus::HANDOVER_YIELDED:
      if (s.role != Role::Joining || !from_replaced || !s.ready_sent) break;
      on_yielded(s, e, config, h, c);
      break;
    case bus::HANDOVER_REFUSED:
      if (from_peer && s.offered) {  // a reclaim by a weaker one: it stays in reserve
        s.offered = false;
        s.reclaim = false;
        s.peer.clear();
        break;
      }
      if (!from_replaced) break;
      note(e, Level::Error, fmt::format("'{}' refused the swap: {}", from, h.reason().to_string()));
      e.exit_code = kExitUsage;  // the other side refused: a configuration mistake
      e.stop = true;
      break;
  }
  return step;
}

bool wants_acknowledgment(const State& s, const Config& config, Clock::time_point now,
                          bool expected_published) {
  if (s.role != Role::Active || !s.taking_over) return false;
  const bool late = now - s.step_since > config.timeout / 2;
  return late || (expected_published && !s.awaiting_own_sample);
}

Step on_tick(const State& state, const Config& config, const TickContext& c) {
  Step step{state, {}};
  State& s = step.state;
  Effects& e = step.effects;
  const auto since_step = c.now - s.step_since;
  if (s.role == Role::Joining && s.discovering) {
    if (s.step_since == Clock::time_point{}) s.step_since = c.now;
    if (!c.publisher_seen.empty() && c.publisher_seen != config.id) {
      // Someone publishes the shard: take it over by the swap protocol if
      // we are the stronger, else stay in reserve (decided at OFFER).
      s.discovering = false;
      s.reclaim = true;
      s.replace = c.publisher_seen;
      s.session = 0;
      note(e, Level::Info,
           fmt::format("'{}' publishes shard {}: asking for it (strength {})", s.replace,
                       config.shard, config.strength));
    } else if (c.now - s.step_since > config.discover) {
      s.discovering = false;
      activate(s, e, config, "no other locator publishes this shard");
      return step;
    } else {
      return step;
    }
  }
  if (s.role == Role::Joining) {
    if (s.session == 0) {
      s.session = c.new_session;
      s.step_since = c.now;
      note(e, Level::Info,
           fmt::format("asking '{}' to hand shard {} over", s.replace, config.shard));
      e.send.push_back({s.replace, bus::HANDOVER_REQUEST, s.reclaim ? kReclaim : ""});
    }
    if (s.has_writer && !s.ready_sent) {
      // The subscribers the old one has must know our writer before it stops,
      // and our first window must not wait for a calibration: windows that
      // waited were lost in a burst on subscribers still settling on the
      // new writer.
      const bool matched = c.writer_matched >= s.peer_matched_readers;
      const bool prepared = matched && c.calibrated;
      if (prepared && s.prepared_at == Clock::time_point{}) s.prepared_at = c.now;
      if ((prepared && c.now - s.prepared_at > std::chrono::milliseconds(200)) ||
          c.now - s.step_since > config.timeout / 2) {
        if (!matched)
          note(e, Level::Warn,
               fmt::format("only {} of {} subscribers matched; handing over anyway",
                           c.writer_matched, s.peer_matched_readers));
        else if (!c.calibrated)
          note(e, Level::Warn, "no calibration has arrived; handing over anyway");
        s.ready_sent = true;
        s.step_since = c.now;
        e.send.push_back({s.replace, bus::HANDOVER_READY, {}});
      }
    }
    if (c.now - s.step_since > config.timeout) {
      note(e, Level::Warn,
           fmt::format("'{}' did not complete the handover in time (gone already?)", s.replace));
      activate(s, e, config, "no answer from the instance it replaces");
    }
  } else if (s.role == Role::Active && s.taking_over) {
    const bool late = since_step > config.timeout / 2;
    const bool published_all = c.expected_published && !s.awaiting_own_sample;
    if (!published_all && !late) return step;
    // Every subscriber must hold our estimates before the old one unmatches;
    // one that has not matched our writer yet cannot acknowledge them, so
    // until it does the old one stays matched and keeps ownership.
    const bool acknowledged = c.acknowledged.value_or(false);
    if (!acknowledged && !late) return step;
    if (!published_all)
      note(e, Level::Warn,
           fmt::format("tags of '{}' not all estimated since the handover; releasing it",
                       s.replace));
    else if (!acknowledged)
      note(e, Level::Warn,
           fmt::format("not every subscriber acknowledged the estimates in time; releasing '{}'",
                       s.replace));
    s.taking_over = false;
    s.awaiting_own_sample = false;
    e.send.push_back({s.replace, bus::HANDOVER_TAKEN, {}});
  } else if (s.role == Role::Yielding && since_step > config.timeout) {
    note(e, Level::Warn, fmt::format("'{}' did not take over in time: publishing again", s.peer));
    s.role = Role::Active;
    s.has_boundary = false;
    s.peer.clear();
  } else if (s.role == Role::Active && s.offered && since_step > config.timeout) {
    s.offered = false;
    s.peer.clear();  // an offer that was never taken up
  }
  return step;
}

SampleStep on_sample(const State& state, SampleId sample) {
  SampleStep step{state, SampleUse::Locate};
  if (state.role == Role::Joining) {
    step.use = SampleUse::Hold;
  } else if (state.awaiting_own_sample && may_publish(state, sample)) {
    // Taking over with nothing held: the first sample that is ours names
    // the tags every subscriber must have from us before the old one goes.
    step.state.awaiting_own_sample = false;
    step.use = SampleUse::ExpectAndLocate;
  }
  return step;
}

bus::LocatorHandover to_message(const Config& config, const State& s, const Outgoing& m,
                                int matched_readers) {
  bus::LocatorHandover h;
  h.sender(config.id);
  h.receiver(m.to);
  h.state(m.kind);
  h.session(s.session);
  h.shard(config.shard);
  h.strength(static_cast<std::uint32_t>(std::max(s.strength, config.strength)));
  h.matched_readers(static_cast<std::uint32_t>(matched_readers));
  h.incarnation(s.boundary.incarnation);
  h.from_sequence(s.boundary.sequence);
  h.reason(m.reason.substr(0, 128));
  return h;
}

bool may_publish(const State& s, SampleId sample) {
  if (!s.has_boundary) return true;
  const bool theirs_or_mine = s.boundary.belongs_to_new(sample.incarnation, sample.sequence);
  return s.role == Role::Yielding ? !theirs_or_mine : theirs_or_mine;
}

}  // namespace landmarc::locator_service::swap
