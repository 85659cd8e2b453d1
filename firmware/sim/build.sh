#!/usr/bin/env bash
# Build the simavr harness (Debian: libsimavr-dev simavr; pkg-config does not know simavr).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
out="${FINTWIN_FIRMWARE_BUILD:-$here/../build}"
inc=/usr/include/simavr
[ -f "$inc/sim_avr.h" ] || { echo "sim/build.sh: $inc not found (apt-get install libsimavr-dev simavr)" >&2; exit 2; }
mkdir -p "$out"
gcc -O2 -Wall -o "$out/harness" "$here/harness.c" -I"$inc" -I"$inc/parts" -I"$inc/avr" \
    -lsimavr -lsimavrparts -lpthread -lutil
echo "  $out/harness"
