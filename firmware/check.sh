#!/bin/sh
# Every firmware check, for CI: installs what it needs on a fresh Debian
# machine (as root), then builds with the budget check, runs the host tests,
# the AVR-vs-host gait self-test, the end-to-end simavr test and the Arduino
# sketch build. About a minute. (The gait.rs equality proof is a cargo test:
# cargo test -p shoal-twin --test firmware_gait.)
set -e
cd "$(dirname "$0")"
need=""
for p in gcc-avr avr-libc simavr libsimavr-dev arduino-core-avr; do
  dpkg -s "$p" >/dev/null 2>&1 || need="$need $p"
done
if [ -n "$need" ]; then
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $need >/dev/null
fi
make
make test
make simtest
make sketch-check
