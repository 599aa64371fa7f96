#!/bin/sh
# Cycle counts of the firmware on simavr's ATmega328P, at the default rates
# (10 Hz telemetry, 4 Hz heartbeats) with a gait change every few seconds.
# Usage: firmware/simavr/bench.sh [seconds]   (after make -C firmware sim)
set -e
cd "$(dirname "$0")/.."
secs=${1:-30}
out=$(mktemp)
./build/shoal-simavr --seconds $((secs + 2)) build/shoal_fish.elf > "$out" 2>/dev/null &
runner=$!
sleep 0.5
pty=$(head -1 "$out" | cut -d' ' -f2)
python3 simavr/ground.py "$pty" --seconds "$secs" --quiet \
  --cmd "swim 350 800 0@2" --cmd "turn 1 800 167 541@6.1" --cmd "servo 300@12" \
  --cmd "swim 250 400 300@12.1" --cmd "turn 0 800 40 40@16" --cmd "swim 349 500 -300@20.05" \
  --cmd "stop@25" | tail -1
wait $runner
grep -E '^(stack|stat|exit)' "$out"
grep '^load' "$out" | tail -1
awk '$1 == "load" && $2 > 32000000 { n++; s += $3; if ($3 > m) m = $3 } END { printf "busy per second (after boot): mean %.1f%%, max %.1f%%\n", s / n, m }' "$out"
rm -f "$out"
