#!/usr/bin/env python3
"""End-to-end test of the real firmware ELF in simavr, through its UART PTY,
against the independent Python ground of ground.py. `make -C firmware simtest`.

Checks, in one emulated fish's life (about 20 s of real time):
  boot in failsafe; Hello when first heard; 10 Hz telemetry; a command acked
  0 and its retry acked 0 and applied once; the telemetry samples are the
  servo pulses the chip put out (Timer1 OCR1A, 1500 us + 1 us per 0.1 deg) and
  equal the host build of gait.c (so, by twin/tests/firmware_gait.rs, gait.rs);
  out of range -> 1, unknown gait kind -> 2, bad turn direction -> 3; a
  replayed frame, a bad MAC and a bad CRC are counted and not acted on; the
  failsafe straightens the tail after 1 s of silence and a frame brings Hello
  back; after a reboot (runner "reset") the boot counter is the next epoch and
  a command recorded before the reboot is refused as a replay.
"""
import os, queue, select, struct, subprocess, sys, threading, time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from ground import Link, DEV_KEY, command  # noqa: E402

ROOT = os.path.dirname(HERE)
RUNNER = os.path.join(ROOT, "build", "shoal-simavr")
ELF = os.path.join(ROOT, "build", "shoal_fish.elf")
HARNESS = os.path.join(ROOT, "build", "host", "gait_harness")

failures = []


def check(cond, what):
    print(("ok   " if cond else "FAIL ") + what)
    if not cond:
        failures.append(what)


class Fish:
    def __init__(self):
        self.proc = subprocess.Popen([RUNNER, ELF], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.DEVNULL, text=True, bufsize=1)
        first = self.proc.stdout.readline().split()
        assert first[0] == "pty", first
        self.servo = []  # (cycle, us)
        self.lines = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()
        self.fd = os.open(first[1], os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        import tty
        tty.setraw(self.fd)
        self.link = Link(1, DEV_KEY, int(time.time()))
        self.buf = bytearray()
        self.frames = []  # (time, type, seq, payload)
        self.rejected = 0
        self.sent = []   # wire frames sent, for replays

    def _read(self):
        for line in self.proc.stdout:
            f = line.split()
            if f and f[0] == "servo_us":
                self.servo.append((int(f[1]), float(f[2])))
            self.lines.put(line)

    def send(self, mtype, payload=b""):
        w = self.link.seal(mtype, payload)
        self.sent.append(w)
        os.write(self.fd, w)
        return w

    def raw(self, w):
        os.write(self.fd, w)

    def pump(self, seconds, heartbeat=True):
        end = time.monotonic() + seconds
        last_hb = 0
        while time.monotonic() < end:
            if heartbeat and time.monotonic() - last_hb >= 0.25:
                self.send(0)
                last_hb = time.monotonic()
            r, _, _ = select.select([self.fd], [], [], 0.01)
            if r:
                try:
                    self.buf += os.read(self.fd, 512)
                except BlockingIOError:
                    pass
            while 0 in self.buf:
                i = self.buf.index(0)
                chunk, self.buf = bytes(self.buf[:i]), self.buf[i + 1:]
                if not chunk:
                    continue
                try:
                    t, seq, p = self.link.open(chunk)
                    self.frames.append((time.monotonic(), t, seq, p))
                except ValueError:
                    self.rejected += 1

    def take(self, mtype=None):
        got = [f for f in self.frames if mtype is None or f[1] == mtype]
        self.frames = [f for f in self.frames if not (mtype is None or f[1] == mtype)]
        return got

    def control(self, line):
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def stop(self):
        self.control("quit")
        try:
            self.proc.wait(5)
        except subprocess.TimeoutExpired:
            self.proc.kill()


def telemetry(p):
    tick, state, bat, crc, mac, rep = struct.unpack("<HBBBBB", p[:7])
    s = p[7:]
    if state & 0x10:
        samples = [v for (v,) in struct.iter_unpack("<h", s)]
    else:
        samples = [struct.unpack("<h", s[:2])[0]]
        for d in s[2:]:
            samples.append(samples[-1] + (d - 256 if d > 127 else d))
    return dict(tick=tick, kind=state & 7, failsafe=bool(state & 8), battery=bat, crc=crc, mac=mac,
                replay=rep, samples=samples)


def samples_by_tick(frames):
    out = {}
    for _, _, _, p in frames:
        t = telemetry(p)
        for i, s in enumerate(t["samples"]):
            out[(t["tick"] + i) & 0xFFFF] = s
    return out


def acks(frames):
    return [(p[0], p[1]) for _, t, _, p in frames if t == 3]


def main():
    fish = Fish()
    try:
        fish.pump(0.6, heartbeat=False)
        fish.take(5)  # the boot Hello, if the PTY was open in time
        tel = [telemetry(f[3]) for f in fish.take(4)]
        check(len(tel) >= 4 and all(t["failsafe"] for t in tel), f"boots in failsafe, telemetry flowing ({len(tel)} reports)")
        check(all(abs(t["battery"] * 0.04 - 8.2) < 0.1 for t in tel), "battery reads 8.2 V through the divider")

        fish.pump(1.0)
        hello = fish.take(5)
        check(len(hello) == 1 and struct.unpack("<HBBH", hello[0][3]) == (0x0101, 50, 10, 1000),
              "Hello when first heard: version 0x0101, 50 Hz servo, 10 Hz telemetry, 1000 ms failsafe")
        epoch0 = hello[0][2] >> 16 if hello else 0
        tel = fish.take(4)
        check(len(tel) >= 8 and not telemetry(tel[-1][3])["failsafe"], "out of failsafe while heard")

        # A swim, and its retry
        mtype, payload = command(7, ["swim", "137", "420", "-35"])
        fish.send(mtype, payload)
        recorded = fish.sent[-1]
        fish.pump(0.2)
        fish.send(mtype, payload)
        fish.pump(5.0)
        a = acks(fish.take(3))
        check(a == [(7, 0), (7, 0)], f"command acked 0, its retry acked 0 again: {a}")
        tel = fish.take(4)
        by_tick = samples_by_tick(tel)
        ticks = sorted(by_tick)
        check(len(ticks) >= 250 and ticks[-1] - ticks[0] + 1 == len(ticks),
              f"telemetry carries every sample: {len(ticks)} consecutive ticks, no gap")
        check(all(telemetry(f[3])["kind"] == 1 for f in tel[-20:]), "telemetry says swim")
        # the chip's servo pulses are the samples: 1500 us + 1 us per 0.1 deg
        pulses = [us for _, us in fish.servo]
        seq = [1500 + by_tick[t] for t in ticks]
        # OCR1A writes are reported on change only: compare the run-length-reduced series
        def dedup(xs):
            out = []
            for x in xs:
                if not out or out[-1] != x:
                    out.append(x)
            return out
        ds, dp = dedup(seq), dedup(pulses)
        found = any(dp[i:i + len(ds)] == ds for i in range(0, max(1, len(dp) - len(ds) + 1)))
        check(found, "servo pulses (Timer1 OCR1A) are exactly the reported samples")
        # equal to the host build of gait.c, for the tick the command landed on
        first_moving = next(t for t in ticks if by_tick[t] != 0)
        matched = None
        for start in range(first_moving - 3, first_moving + 1):
            script = f"at {start} swim 137 420 -35\nrun {ticks[-1] + 1}\n"
            out = subprocess.run([HARNESS], input=script, capture_output=True, text=True).stdout.split("\n")
            host = {int(l.split()[0]): int(l.split()[1]) for l in out if l}
            if all(host.get(t) == by_tick[t] for t in ticks if t >= start):
                matched = start
                break
        check(matched is not None, f"the chip's samples equal the host gait.c (command at tick {matched})")

        # Refusals
        for cmd_id, mt, p, want in [
            (8, 1, struct.pack("<BBHHh", 8, 1, 100, 1200, 0), 1),
            (9, 1, struct.pack("<BB", 9, 7), 2),
            (10, 1, struct.pack("<BBBHHH", 10, 2, 2, 800, 167, 541), 3),
            (11, 2, struct.pack("<Bh", 11, 400), 1),
        ]:
            fish.send(mt, p)
            fish.pump(0.3)
            a = acks(fish.take(3))
            check(a == [(cmd_id, want)], f"cmd {cmd_id} acked {want}: {a}")

        # Replay, bad MAC, bad CRC
        fish.raw(recorded)
        bad = Link(1, b"\x01" * 32, int(time.time()) + 10)
        fish.raw(bad.seal(0))
        w = bytearray(fish.link.seal(0))
        w[4] ^= 0x01
        fish.raw(bytes(w))
        fish.pump(0.6)
        t = telemetry(fish.take(4)[-1][3])
        check(t["replay"] == 1 and t["mac"] == 1 and t["crc"] == 1,
              f"replay, bad MAC, bad CRC counted: replay {t['replay']} mac {t['mac']} crc {t['crc']}")
        check(acks(fish.take(3)) == [], "the replayed command is not acked")

        # Failsafe
        fish.take()
        fish.pump(2.0, heartbeat=False)
        tel = [telemetry(f[3]) for f in fish.take(4)]
        check(any(t["failsafe"] for t in tel) and tel[-1]["samples"] == [0] * 5 and tel[-1]["kind"] == 0,
              "failsafe after 1 s of silence: tail straight, gait stop")
        s = [x for t in tel for x in t["samples"]]
        check(max(abs(b - a) for a, b in zip(s, s[1:])) <= 40, "the failsafe blend does not jump")
        fish.pump(0.5)
        check(len(fish.take(5)) == 1, "Hello again when heard after the failsafe")

        # Reboot: the boot counter moves on, and the old command stays refused
        fish.control("reset")
        fish.pump(1.0)
        hello = fish.take(5)
        check(len(hello) >= 1 and all(h[2] >> 16 == epoch0 + 1 for h in hello),
              f"after a reboot the fish numbers its frames in the next epoch ({epoch0} -> {[h[2] >> 16 for h in hello]})")
        fish.link.last_rx = None  # a fresh fish epoch is above anyway
        fish.take()
        fish.raw(recorded)
        fish.pump(0.6)
        t = telemetry(fish.take(4)[-1][3])
        check(acks(fish.take(3)) == [] and t["replay"] == 1,
              "a command recorded before the reboot is refused as a replay (window kept in EEPROM)")
        check(fish.rejected <= 1, f"every frame from the fish verified ({fish.rejected} rejected, 1 allowed for joining mid-frame)")
    finally:
        fish.stop()
    print(f"{len(failures)} failure(s)")
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
