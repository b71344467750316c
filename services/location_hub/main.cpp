// landmarc-hub: see services/location_hub and docs/hub.md.
#include "landmarc/hub_service/hub_service.hpp"

int main(int argc, char** argv) { return landmarc::hub::hub_main(argc, argv); }
