#pragma once
// How the TCP ingest reads one accepted connection: straight from the
// socket, or through TLS. Every call is non-blocking; the caller waits on
// epoll for whatever a WantRead/WantWrite status asks for. A Transport never
// owns its socket, and no state is shared between connections, so a failure
// on one cannot touch another.

#include <cstddef>
#include <memory>
#include <string>

struct ssl_ctx_st;

namespace landmarc::gateway {

class Transport {
 public:
  enum class Status { Ok, WantRead, WantWrite, Closed, Failed };
  virtual ~Transport() = default;

  // Advances the handshake; Ok once application data can flow.
  virtual Status handshake() = 0;
  // Reads up to `size` bytes; `got` is set when Ok.
  virtual Status read(char* buf, std::size_t size, std::size_t& got) = 0;
  // Bytes already received and decrypted that epoll cannot see.
  virtual bool pending() const { return false; }
  // Bytes received that do not make a whole unit yet (a TLS record cut
  // short): a peer that stops there has stalled.
  virtual bool partial_input() const { return false; }
  // Why the last call returned Failed.
  virtual const std::string& error() const = 0;
  // What was negotiated, for the log ("TLSv1.3 TLS_AES_256_GCM_SHA384").
  virtual std::string describe() const = 0;
  // Best-effort orderly close; the caller closes the socket afterwards.
  virtual void shutdown() {}
};

std::unique_ptr<Transport> plain_transport(int fd);

// The server side of TLS for every ingest listener: certificate, key, and
// optionally the CA that client certificates must chain to (mutual TLS).
class TlsContext {
 public:
  // Loads and checks the files; throws dds::ConfigError naming the flag and
  // the file (missing, unreadable, not PEM, key not matching the cert).
  TlsContext(const std::string& cert, const std::string& key, const std::string& client_ca);
  ~TlsContext();
  TlsContext(const TlsContext&) = delete;
  TlsContext& operator=(const TlsContext&) = delete;

  std::unique_ptr<Transport> accept(int fd) const;
  bool verifies_clients() const { return verify_clients_; }

 private:
  ssl_ctx_st* ctx_ = nullptr;
  bool verify_clients_ = false;
};

}  // namespace landmarc::gateway
