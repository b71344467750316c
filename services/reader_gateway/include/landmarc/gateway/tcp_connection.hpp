#pragma once
// One accepted TCP ingest connection, over a Transport (plain or TLS, or an
// in-memory one in tests): TLS handshake, authentication, framing (text
// lines or Protobuf frames), and its timeouts. No sockets and no epoll here;
// the listener (tcp_source.cpp) owns those and acts on what service() and
// check_timeouts() return. Time is passed in, so every rule has a
// deterministic test.

#include <chrono>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>

#include "landmarc/gateway/access.hpp"
#include "landmarc/gateway/counters.hpp"
#include "landmarc/gateway/ingest.hpp"
#include "landmarc/gateway/live_ingest.hpp"
#include "landmarc/gateway/transport.hpp"

namespace landmarc::gateway {

using Clock = std::chrono::steady_clock;

struct ConnectionPolicy {
  const TokenTable* tokens = nullptr;  // null: no authentication
  bool tls = false;                    // the transport starts with a handshake
  std::size_t max_frame_bytes = 65536;
  std::size_t max_line_bytes = 1024;
  // A half-sent line or frame, the TLS handshake and the authentication must
  // each be complete within this long of their start.
  Clock::duration stall_timeout = std::chrono::seconds(5);
  // A connection that delivers nothing complete for this long is closed.
  Clock::duration idle_timeout = std::chrono::seconds(120);
};

class TcpConnection {
 public:
  // What the connection needs next.
  enum class Next {
    Read,   // wait until the socket is readable
    Write,  // wait until the socket is writable (TLS)
    Again,  // call service() again: the transport holds bytes epoll cannot see
    Closed  // done; see refusal() and why()
  };

  TcpConnection(std::unique_ptr<Transport> transport, bool proto, std::string peer,
                const ConnectionPolicy& policy, LiveIngest& ingest, Clock::time_point now);

  // Reads what the transport has (a bounded amount per call, so one busy
  // client cannot starve the others) and hands accepted detections to `sink`.
  // `wall_s` is the receive time (Unix seconds) for detections without one
  // and for the clock-skew bound.
  Next service(DetectionSink& sink, Clock::time_point now, double wall_s);
  // Closes the connection when a timeout has passed; true when it did.
  bool check_timeouts(Clock::time_point now);

  bool closed() const { return closed_; }
  // Set when the connection was closed before it could deliver detections
  // (handshake, authentication) or for being idle.
  std::optional<Refusal> refusal() const { return refusal_; }
  const std::string& why() const { return why_; }
  // "connection P closed (why): N detections accepted, rejected: ..."
  std::string summary() const;
  const std::string& peer() const { return peer_; }
  bool proto() const { return proto_; }
  std::uint64_t accepted() const { return accepted_; }
  const RejectTally& rejects() const { return rejects_; }
  Clock::time_point last_activity() const { return last_complete_; }
  std::optional<std::uint32_t> reader() const { return reader_; }
  Transport& transport() { return *transport_; }

 private:
  bool consume_lines(std::string_view bytes, DetectionSink& sink, double wall_s);
  bool consume_frames(std::string_view bytes, DetectionSink& sink, double wall_s);
  bool authenticate(std::string_view reader_id, std::string_view token);
  bool fail_auth(const std::string& why);
  void close(const std::string& why, std::optional<Refusal> refusal = std::nullopt);
  void reject(Reject r, const std::string& unknown = {});
  std::size_t buffered() const { return proto_ ? frames_.buffered() : lines_.buffered(); }

  std::unique_ptr<Transport> transport_;
  bool proto_;
  std::string peer_;  // address:port, for the log
  const ConnectionPolicy& policy_;
  LiveIngest& ingest_;
  bool handshake_done_;
  bool authenticated_;
  std::optional<std::uint32_t> reader_;  // the reader it authenticated as
  FrameSplitter frames_;
  LineSplitter lines_;
  Clock::time_point ready_since_;    // accept, or the end of the TLS handshake
  Clock::time_point partial_since_;  // when the unit now buffered began
  Clock::time_point last_complete_;  // the last complete line or frame
  Clock::time_point last_read_;      // the last bytes the transport gave
  std::uint64_t units_ = 0;          // complete lines or frames so far
  Clock::time_point now_;
  std::uint64_t accepted_ = 0;
  RejectTally rejects_;
  bool closed_ = false;
  std::optional<Refusal> refusal_;
  std::string why_;
};

}  // namespace landmarc::gateway
