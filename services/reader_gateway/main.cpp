// landmarc-gateway: see services/reader_gateway and docs/services.md.
#include "landmarc/gateway/gateway.hpp"

int main(int argc, char** argv) { return landmarc::gateway::gateway_main(argc, argv); }
