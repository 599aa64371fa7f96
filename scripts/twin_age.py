#!/usr/bin/env python3
"""How old each state on `shoal/fish/*/twin` is when it arrives: now minus
the moment it says it is for (`moment.at_s`), on one machine's clock, and
how far past the last servo sample it was carried. Against `shoal up`
(which listens on tcp/127.0.0.1:7447). Needs `pip install eclipse-zenoh==1.10.2`.

    shoal up --sim 3 &
    python3 scripts/twin_age.py 20      # seconds to listen
"""
import json, sys, time
import zenoh

listen_s = float(sys.argv[1]) if len(sys.argv) > 1 else 20.0
conf = zenoh.Config()
conf.insert_json5("connect/endpoints", '["tcp/127.0.0.1:7447"]')
conf.insert_json5("scouting/multicast/enabled", "false")
ages, aheads, untimed = [], [], 0

def on_twin(sample):
    global untimed
    now = time.time()
    s = json.loads(sample.payload.to_string())
    m = s.get("moment")
    if m is None:
        untimed += 1
        return
    ages.append(now - m["at_s"])
    aheads.append(m["ahead_of_servo_s"])

with zenoh.open(conf) as session:
    sub = session.declare_subscriber("shoal/fish/*/twin", on_twin)
    time.sleep(listen_s)

def q(v, f):
    v = sorted(v)
    return v[int(f * (len(v) - 1))] if v else float("nan")

print(f"{len(ages)} states in {listen_s:.0f} s ({untimed} without a moment)")
print(f"age on arrival: p50 {q(ages, .5) * 1e3:.1f} ms, p95 {q(ages, .95) * 1e3:.1f} ms, max {q(ages, 1) * 1e3:.1f} ms")
print(f"carried past the last servo sample: p50 {q(aheads, .5) * 1e3:.0f} ms, p95 {q(aheads, .95) * 1e3:.0f} ms")
