#pragma once
// Throwaway TLS material for the ingest tests, made with the openssl program.

#include <fmt/format.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "pipeline_support.hpp"

namespace landmarc::test {

namespace pki_detail {
inline std::string read_all(const std::filesystem::path& p) {
  std::ifstream in(p);
  return {std::istreambuf_iterator<char>(in), {}};
}
}  // namespace pki_detail

struct Pki {
  std::filesystem::path ca, server_cert, server_key, client_cert, client_key, rogue_cert, rogue_key;
};

// A throwaway CA, a server certificate for localhost / 127.0.0.1, a client
// certificate from that CA, and a self-signed client certificate.
inline ::testing::AssertionResult make_pki(const std::filesystem::path& dir, Pki& pki) {
  const auto cnf = dir / "pki.cnf";
  std::ofstream(cnf) << std::string(
      "[req]\ndistinguished_name = dn\n[dn]\n"
      "[ca_ext]\nbasicConstraints = critical,CA:TRUE\n"
      "keyUsage = critical,keyCertSign,cRLSign\nsubjectKeyIdentifier = hash\n"
      "[server_ext]\nbasicConstraints = CA:FALSE\n"
      "subjectAltName = DNS:localhost,IP:127.0.0.1\nextendedKeyUsage = serverAuth\n"
      "[client_ext]\nbasicConstraints = CA:FALSE\nextendedKeyUsage = clientAuth\n");
  int step = 0;
  auto openssl = [&](std::vector<std::string> args) {
    const auto log = dir / fmt::format("openssl-{}.log", ++step);
    if (run(LANDMARC_OPENSSL, args, log) == 0) return true;
    ADD_FAILURE() << "openssl step " << step << " failed:\n" << pki_detail::read_all(log);
    return false;
  };
  auto p = [&](const char* name) { return (dir / name).string(); };
  const std::vector<std::string> ec{"-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1",
                                    "-nodes"};
  auto with = [](std::vector<std::string> a, const std::vector<std::string>& b) {
    a.insert(a.end(), b.begin(), b.end());
    return a;
  };
  auto self_signed = [&](const char* key, const char* cert, const char* ext, const char* cn) {
    return openssl(with({"req", "-config", cnf.string(), "-x509", "-extensions", ext, "-days", "2",
                         "-subj", cn, "-keyout", p(key), "-out", p(cert)},
                        ec));
  };
  auto signed_by_ca = [&](const char* key, const char* cert, const char* ext, const char* cn,
                          const char* serial) {
    const auto csr = p("request.csr");
    return openssl(with({"req", "-config", cnf.string(), "-new", "-subj", cn, "-keyout", p(key),
                         "-out", csr},
                        ec)) &&
           openssl({"x509", "-req", "-in", csr, "-CA", p("ca.pem"), "-CAkey", p("ca.key"),
                    "-set_serial", serial, "-days", "2", "-extfile", cnf.string(), "-extensions",
                    ext, "-out", p(cert)});
  };
  if (!self_signed("ca.key", "ca.pem", "ca_ext", "/CN=landmarc-test-ca") ||
      !signed_by_ca("server.key", "server.pem", "server_ext", "/CN=localhost", "2") ||
      !signed_by_ca("client.key", "client.pem", "client_ext", "/CN=R1", "3") ||
      !self_signed("rogue.key", "rogue.pem", "client_ext", "/CN=R1"))
    return ::testing::AssertionFailure() << "could not make the test PKI in " << dir;
  pki = {dir / "ca.pem",     dir / "server.pem", dir / "server.key", dir / "client.pem",
         dir / "client.key", dir / "rogue.pem",  dir / "rogue.key"};
  return ::testing::AssertionSuccess();
}

}  // namespace landmarc::test
