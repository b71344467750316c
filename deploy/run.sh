#!/usr/bin/env bash
# The README's first command: install what is missing, build, then run the
# whole system (`landmarc up`) on the built-in simulated paper testbed.
# Extra arguments go to `landmarc up` (e.g. --run-for 60, --site FILE).
set -euo pipefail
cd "$(dirname "$0")/.."
./deploy/install-deps.sh
./deploy/build.sh
exec "${BUILD_DIR:-build}/tools/landmarc" up "$@"
