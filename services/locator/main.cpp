// landmarc-locator: see services/locator and docs/services.md.
#include "landmarc/locator_service/locator_service.hpp"

int main(int argc, char** argv) { return landmarc::locator_service::locator_main(argc, argv); }
