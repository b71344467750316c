#include "landmarc/gateway/transport.hpp"

#include <fmt/format.h>
#include <openssl/err.h>
#include <openssl/pem.h>
#include <openssl/ssl.h>
#include <openssl/x509.h>
#include <sys/socket.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <fstream>

#include "landmarc/dds/node.hpp"

namespace landmarc::gateway {

namespace {

class PlainTransport final : public Transport {
 public:
  explicit PlainTransport(int fd) : fd_(fd) {}
  Status handshake() override { return Status::Ok; }
  Status read(char* buf, std::size_t size, std::size_t& got) override {
    while (true) {
      const ssize_t n = ::recv(fd_, buf, size, 0);
      if (n > 0) {
        got = static_cast<std::size_t>(n);
        return Status::Ok;
      }
      if (n == 0) return Status::Closed;
      if (errno == EINTR) continue;
      if (errno == EAGAIN || errno == EWOULDBLOCK) return Status::WantRead;
      error_ = std::strerror(errno);
      return Status::Failed;
    }
  }
  const std::string& error() const override { return error_; }
  std::string describe() const override { return "plain TCP"; }

 private:
  int fd_;
  std::string error_;
};

// The reasons on OpenSSL's (per-thread) error queue, which is left empty so
// nothing carries over to the next connection's calls.
std::string take_errors() {
  std::string out;
  while (const unsigned long e = ERR_get_error()) {
    const char* reason = ERR_reason_error_string(e);
    if (!out.empty()) out += "; ";
    out += reason ? reason : fmt::format("OpenSSL error {:#x}", e);
  }
  return out;
}

class TlsTransport final : public Transport {
 public:
  TlsTransport(SSL_CTX* ctx, int fd) : ssl_(SSL_new(ctx)) {
    if (!ssl_ || SSL_set_fd(ssl_, fd) != 1) {
      error_ = "cannot set up TLS: " + take_errors();
      failed_ = true;
      return;
    }
    SSL_set_accept_state(ssl_);
  }
  ~TlsTransport() override { SSL_free(ssl_); }

  Status handshake() override {
    if (failed_) return Status::Failed;
    ERR_clear_error();
    const int r = SSL_do_handshake(ssl_);
    const int saved_errno = errno;
    if (r == 1) {
      established_ = true;
      return Status::Ok;
    }
    const auto s = classify(r, saved_errno);
    // A peer that goes away mid-handshake is a failed handshake, not a close.
    if (s == Status::Closed) {
      failed_ = true;
      if (error_.empty()) error_ = "closed by peer during the handshake";
      return Status::Failed;
    }
    return s;
  }

  Status read(char* buf, std::size_t size, std::size_t& got) override {
    if (failed_) return Status::Failed;
    ERR_clear_error();
    const int r = SSL_read_ex(ssl_, buf, size, &got);
    const int saved_errno = errno;
    return r == 1 ? Status::Ok : classify(r, saved_errno);
  }

  bool pending() const override { return !failed_ && SSL_pending(ssl_) > 0; }
  // SSL_has_pending also counts record bytes not yet decrypted.
  bool partial_input() const override { return !failed_ && SSL_has_pending(ssl_) == 1; }
  const std::string& error() const override { return error_; }

  std::string describe() const override {
    std::string out = fmt::format("{} {}", SSL_get_version(ssl_), SSL_get_cipher_name(ssl_));
    if (X509* peer = SSL_get0_peer_certificate(ssl_)) {
      char subject[256] = "";
      X509_NAME_oneline(X509_get_subject_name(peer), subject, sizeof subject);
      out += fmt::format(", client certificate {}", subject);
    }
    return out;
  }

  void shutdown() override {
    // close_notify only on a healthy session: OpenSSL forbids it after a
    // fatal error. Non-blocking, so it is sent if it fits and never waited for.
    if (!established_ || failed_) return;
    ERR_clear_error();
    SSL_shutdown(ssl_);
    ERR_clear_error();
  }

 private:
  Status classify(int ret, int saved_errno) {
    switch (SSL_get_error(ssl_, ret)) {
      case SSL_ERROR_WANT_READ:
        return Status::WantRead;
      case SSL_ERROR_WANT_WRITE:
        return Status::WantWrite;
      case SSL_ERROR_ZERO_RETURN:
        return Status::Closed;
      case SSL_ERROR_SYSCALL: {
        failed_ = true;
        error_ = take_errors();
        if (error_.empty())
          error_ = saved_errno ? std::strerror(saved_errno) : "connection closed without TLS close";
        return Status::Failed;
      }
      default: {
        failed_ = true;
        error_ = take_errors();
        if (const long v = SSL_get_verify_result(ssl_); v != X509_V_OK)
          error_ += fmt::format(" ({})", X509_verify_cert_error_string(v));
        if (error_.empty()) error_ = "TLS error";
        return Status::Failed;
      }
    }
  }

  SSL* ssl_;
  std::string error_;
  bool established_ = false;
  bool failed_ = false;
};

// An encrypted key would make OpenSSL prompt on the terminal; refuse it.
int no_password(char*, int, int, void*) { return 0; }

void require_readable(const char* flag, const std::string& path) {
  std::ifstream f(path);
  if (!f)
    throw dds::ConfigError(
        fmt::format("{}: cannot read '{}': {}", flag, path, std::strerror(errno)));
}

}  // namespace

std::unique_ptr<Transport> plain_transport(int fd) { return std::make_unique<PlainTransport>(fd); }

TlsContext::TlsContext(const std::string& cert, const std::string& key,
                       const std::string& client_ca) {
  require_readable("--tls-cert", cert);
  require_readable("--tls-key", key);
  if (!client_ca.empty()) require_readable("--tls-client-ca", client_ca);
  ERR_clear_error();
  std::unique_ptr<SSL_CTX, decltype(&SSL_CTX_free)> ctx(SSL_CTX_new(TLS_server_method()),
                                                        &SSL_CTX_free);
  if (!ctx) throw dds::DdsError("cannot create a TLS context: " + take_errors());
  SSL_CTX_set_min_proto_version(ctx.get(), TLS1_2_VERSION);
  // Readers only send: no renegotiation, and no session tickets, which the
  // server would otherwise write after the handshake.
  SSL_CTX_set_options(ctx.get(), SSL_OP_NO_RENEGOTIATION | SSL_OP_CIPHER_SERVER_PREFERENCE |
                                     SSL_OP_NO_TICKET | SSL_OP_IGNORE_UNEXPECTED_EOF);
  SSL_CTX_set_num_tickets(ctx.get(), 0);
  SSL_CTX_set_session_cache_mode(ctx.get(), SSL_SESS_CACHE_OFF);

  if (SSL_CTX_use_certificate_chain_file(ctx.get(), cert.c_str()) != 1)
    throw dds::ConfigError(
        fmt::format("--tls-cert: '{}' is not a usable PEM certificate: {}", cert, take_errors()));
  // Read here rather than by SSL_CTX_use_PrivateKey_file, so that a key of
  // another certificate is reported as such and not as an unreadable key.
  std::unique_ptr<EVP_PKEY, decltype(&EVP_PKEY_free)> pkey(nullptr, &EVP_PKEY_free);
  if (std::unique_ptr<FILE, decltype(&std::fclose)> f(std::fopen(key.c_str(), "r"), &std::fclose);
      f)
    pkey.reset(PEM_read_PrivateKey(f.get(), nullptr, no_password, nullptr));
  if (!pkey)
    throw dds::ConfigError(fmt::format(
        "--tls-key: '{}' is not a usable unencrypted PEM private key: {}", key, take_errors()));
  if (X509_check_private_key(SSL_CTX_get0_certificate(ctx.get()), pkey.get()) != 1 ||
      SSL_CTX_use_PrivateKey(ctx.get(), pkey.get()) != 1)
    throw dds::ConfigError(
        fmt::format("--tls-key: '{}' does not match the certificate in '{}'", key, cert));
  if (!client_ca.empty()) {
    if (SSL_CTX_load_verify_locations(ctx.get(), client_ca.c_str(), nullptr) != 1)
      throw dds::ConfigError(fmt::format("--tls-client-ca: '{}' is not a usable PEM CA file: {}",
                                         client_ca, take_errors()));
    // Tells clients which CAs are accepted, so they pick the right certificate.
    if (STACK_OF(X509_NAME)* names = SSL_load_client_CA_file(client_ca.c_str()))
      SSL_CTX_set_client_CA_list(ctx.get(), names);
    SSL_CTX_set_verify(ctx.get(), SSL_VERIFY_PEER | SSL_VERIFY_FAIL_IF_NO_PEER_CERT, nullptr);
    verify_clients_ = true;
  }
  ERR_clear_error();
  ctx_ = ctx.release();
}

TlsContext::~TlsContext() { SSL_CTX_free(ctx_); }

std::unique_ptr<Transport> TlsContext::accept(int fd) const {
  return std::make_unique<TlsTransport>(ctx_, fd);
}

}  // namespace landmarc::gateway
