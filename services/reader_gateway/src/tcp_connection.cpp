#include "landmarc/gateway/tcp_connection.hpp"

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "landmarc/csv.hpp"
#include "landmarc/input_limits.hpp"

namespace landmarc::gateway {

namespace {

double seconds_of(Clock::duration d) { return std::chrono::duration<double>(d).count(); }

}  // namespace

TcpConnection::TcpConnection(std::unique_ptr<Transport> transport, bool proto, std::string peer,
                             const ConnectionPolicy& policy, LiveIngest& ingest,
                             Clock::time_point now)
    : transport_(std::move(transport)),
      proto_(proto),
      peer_(std::move(peer)),
      policy_(policy),
      ingest_(ingest),
      handshake_done_(!policy.tls),
      authenticated_(policy.tokens == nullptr),
      frames_(policy.max_frame_bytes),
      lines_(policy.max_line_bytes),
      ready_since_(now),
      partial_since_(now),
      last_complete_(now),
      last_read_(now),
      now_(now) {}

std::string TcpConnection::summary() const {
  return fmt::format("connection {} closed ({}): {} detections accepted, rejected: {}", peer_, why_,
                     accepted_, rejects_.summary());
}

void TcpConnection::close(const std::string& why, std::optional<Refusal> refusal) {
  if (closed_) return;
  closed_ = true;
  why_ = why;
  refusal_ = refusal;
  transport_->shutdown();
}

void TcpConnection::reject(Reject r, const std::string& unknown) {
  rejects_.add(r);
  ingest_.reject(peer_, r, unknown);
}

bool TcpConnection::fail_auth(const std::string& why) {
  close("authentication failed: " + why, Refusal::Unauthenticated);
  return false;
}

bool TcpConnection::authenticate(std::string_view reader_id, std::string_view token) {
  const auto reader = policy_.tokens->verify(reader_id, token);
  if (!reader)
    return fail_auth(
        fmt::format("no token or a wrong one for reader '{}'", escape_for_log(reader_id)));
  authenticated_ = true;
  reader_ = *reader;
  spdlog::info("{}: authenticated as reader '{}'", peer_,
               escape_for_log(ingest_.site().readers[*reader].id));
  return true;
}

TcpConnection::Next TcpConnection::service(DetectionSink& sink, Clock::time_point now,
                                           double wall_s) {
  using Status = Transport::Status;
  now_ = now;
  if (closed_) return Next::Closed;
  if (!handshake_done_) {
    const auto s = transport_->handshake();
    if (s == Status::WantRead) return Next::Read;
    if (s == Status::WantWrite) return Next::Write;
    if (s != Status::Ok) {
      close("TLS handshake failed: " + transport_->error(), Refusal::TlsFailed);
      return Next::Closed;
    }
    handshake_done_ = true;
    ready_since_ = last_read_ = last_complete_ = now;
    spdlog::info("{}: {}", peer_, transport_->describe());
  }
  char buf[65536];
  for (int round = 0; round < 16; ++round) {
    std::size_t got = 0;
    const auto s = transport_->read(buf, sizeof buf, got);
    if (s == Status::Ok) {
      last_read_ = now;
      const std::size_t before = buffered();
      const std::uint64_t units_before = units_;
      std::string_view bytes(buf, got);
      if (!(proto_ ? consume_frames(bytes, sink, wall_s) : consume_lines(bytes, sink, wall_s)))
        return Next::Closed;
      // The unit now buffered began in this read unless it was already
      // waiting and nothing completed.
      if (before == 0 || units_ != units_before) partial_since_ = now;
      continue;
    }
    if (s == Status::WantRead) return Next::Read;
    if (s == Status::WantWrite) return Next::Write;
    const bool pending = buffered() > 0;
    if (pending) reject(Reject::Truncated);
    std::string why = pending ? "closed by peer in the middle of a frame" : "closed by peer";
    if (s == Status::Failed) why += fmt::format(" ({})", transport_->error());
    close(why);
    return Next::Closed;
  }
  // Level-triggered epoll wakes the listener again for bytes left in the
  // socket, but not for bytes TLS already took out of it.
  return transport_->pending() ? Next::Again : Next::Read;
}

bool TcpConnection::check_timeouts(Clock::time_point now) {
  if (closed_) return true;
  const auto stall = policy_.stall_timeout;
  if (!handshake_done_ || !authenticated_) {
    if (now - ready_since_ > stall) {
      const auto r = handshake_done_ ? Refusal::Unauthenticated : Refusal::TlsFailed;
      close(fmt::format("{} not finished within {} s",
                        r == Refusal::TlsFailed ? "TLS handshake" : "authentication",
                        seconds_of(stall)),
            r);
    }
    return closed_;
  }
  if ((buffered() > 0 && now - partial_since_ > stall) ||
      (transport_->partial_input() && now - last_read_ > stall)) {
    reject(Reject::Truncated);
    close(fmt::format("a frame or line not complete within {} s", seconds_of(stall)));
    return true;
  }
  if (now - last_complete_ > policy_.idle_timeout) {
    close(fmt::format("nothing received for {} s", seconds_of(policy_.idle_timeout)),
          Refusal::Idle);
    return true;
  }
  return false;
}

bool TcpConnection::consume_lines(std::string_view bytes, DetectionSink& sink, double wall_s) {
  lines_.append(bytes);
  std::string line, unknown;
  RawDetection d;
  while (true) {
    const auto status = lines_.next(line);
    if (status == LineSplitter::Status::NeedMore) return true;
    if (status == LineSplitter::Status::Oversized) {
      close(fmt::format("line longer than {} bytes", policy_.max_line_bytes));
      return false;
    }
    ++units_;
    last_complete_ = now_;
    const auto t = trim(line);
    if (t.empty() || t.front() == '#') continue;
    if (is_auth_line(t)) {
      std::string_view reader_id, token;
      if (authenticated_) continue;  // a repeated AUTH, or a gateway without --tokens
      if (!parse_auth_line(t, reader_id, token)) return fail_auth("expected AUTH reader_id token");
      if (!authenticate(reader_id, token)) return false;
      continue;
    }
    if (!authenticated_) return fail_auth("a detection before AUTH");
    auto r = parse_text_line(t, ingest_.site(), wall_s, d, &unknown);
    if (r == Reject::None && reader_ && d.reader != *reader_) r = Reject::WrongReader;
    if (r == Reject::None) r = ingest_.check(d, wall_s);
    if (r != Reject::None) {
      reject(r, unknown);
      continue;
    }
    ++accepted_;
    sink.add(d.reader, d.tag_id, d.value, d.time_s);
  }
}

bool TcpConnection::consume_frames(std::string_view bytes, DetectionSink& sink, double wall_s) {
  frames_.append(bytes);
  std::string frame, unknown;
  ingest::ReaderReport report;
  std::vector<RawDetection> detections;
  while (true) {
    const auto status = frames_.next(frame);
    if (status == FrameSplitter::Status::NeedMore) return true;
    if (status == FrameSplitter::Status::Oversized) {
      close(fmt::format("frame larger than {} bytes", policy_.max_frame_bytes));
      return false;
    }
    if (status == FrameSplitter::Status::BadLength) {
      close("invalid frame length prefix");
      return false;
    }
    ++units_;
    last_complete_ = now_;
    if (!report.ParseFromString(frame)) {
      if (!authenticated_) return fail_auth("the first frame is not a ReaderReport");
      reject(Reject::MalformedFrame);
      continue;
    }
    if (!authenticated_) {
      if (!report.has_auth_token()) return fail_auth("the first frame has no auth_token");
      if (!authenticate(report.reader_id(), report.auth_token())) return false;
    }
    detections.clear();
    auto r = decode_report(report, ingest_.site(), wall_s, detections, &unknown);
    if (r == Reject::None && reader_ && report.reader_id() != ingest_.site().readers[*reader_].id)
      r = Reject::WrongReader;
    if (r != Reject::None) {
      reject(r, unknown);
      continue;
    }
    // Each detection of a report on its own: one bad value does not take
    // the good ones with it.
    for (const auto& d : detections) {
      if (const auto c = ingest_.check(d, wall_s); c != Reject::None) {
        reject(c);
        continue;
      }
      sink.add(d.reader, d.tag_id, d.value, d.time_s);
      ++accepted_;
    }
  }
}

}  // namespace landmarc::gateway
