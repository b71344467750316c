// landmarc-aggregator: see services/calibration_aggregator and docs/services.md.
#include "landmarc/aggregator/aggregator.hpp"

int main(int argc, char** argv) { return landmarc::aggregator::aggregator_main(argc, argv); }
