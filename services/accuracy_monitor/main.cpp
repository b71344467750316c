// landmarc-monitor: see services/accuracy_monitor and docs/services.md.
#include "landmarc/monitor/monitor.hpp"

int main(int argc, char** argv) { return landmarc::monitor::monitor_main(argc, argv); }
