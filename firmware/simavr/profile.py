#!/usr/bin/env python3
"""Sum `shoal-simavr --profile` lines by function: profile.py ELF < runner-stdout"""
import bisect, subprocess, sys

syms = []
for line in subprocess.run(["avr-nm", "-n", sys.argv[1]], capture_output=True, text=True).stdout.splitlines():
    f = line.split()
    if len(f) == 3 and f[1] in "tTwW":
        syms.append((int(f[0], 16), f[2]))
addrs = [a for a, _ in syms]
tot, allc = {}, 0
for line in sys.stdin:
    if line.startswith("profile "):
        _, a, n = line.split()
        i = max(bisect.bisect_right(addrs, int(a, 16)) - 1, 0)
        tot[syms[i][1]] = tot.get(syms[i][1], 0) + int(n)
        allc += int(n)
for name, n in sorted(tot.items(), key=lambda x: -x[1])[: int(sys.argv[2]) if len(sys.argv) > 2 else 15]:
    print(f"{n:12d} {100 * n / allc:5.1f}% {name}")
