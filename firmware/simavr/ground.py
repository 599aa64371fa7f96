#!/usr/bin/env python3
"""A minimal ground station for hand tests of the emulated (or a real) fish:
an independent implementation of docs/protocol.md's ground side in stock
Python (hmac, hashlib), to check the firmware against something that is not
its own C.

    ground.py PTY [--fish 1] [--key HEX64] [--epoch E] [--seconds 5]
              [--cmd 'swim 100 300 0' | 'turn 0 800 167 541' | 'servo 300' | 'stop'
                     [@SECONDS]] ... [--at 1.0] [--heartbeat-hz 4] [--quiet]

Sends heartbeats at 4 Hz (as the bridge does when it has nothing else to
say), each command at its @SECONDS (default --at; retried every 150 ms until
acked, cmd_id counting up from --cmd-id), and
prints every frame from the fish, decoded. Exit status 0 if every frame from
the fish passed COBS, CRC, MAC and the replay check and (if a command was
sent) it was acked with code 0.
"""
import argparse, hashlib, hmac, os, select, struct, sys, termios, time, tty

DEV_KEY = b"shoal-dev-key-not-secret-fish-01"


def crc16(data):
    crc = 0xFFFF
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def cobs_encode(data):
    out, block = bytearray(), bytearray()
    for b in data:
        if b == 0:
            out += bytes([len(block) + 1]) + block
            block = bytearray()
        else:
            block.append(b)
            if len(block) == 254:
                out += b"\xff" + block
                block = bytearray()
    return bytes(out + bytes([len(block) + 1]) + block)


def cobs_decode(data):
    out, i = bytearray(), 0
    while i < len(data):
        code = data[i]
        if code == 0 or i + code > len(data):
            raise ValueError("cobs")
        out += data[i + 1:i + code]
        i += code
        if code != 0xFF and i < len(data):
            out.append(0)
    return bytes(out)


class Link:
    def __init__(self, fish, key, epoch):
        self.fish, self.key, self.seq = fish, key, epoch << 16
        self.last_rx = None
        self.errors = 0

    def seal(self, mtype, payload=b""):
        raw = bytes([(1 << 6) | (0 << 5) | mtype, self.fish]) + self.seq.to_bytes(6, "little") + payload
        self.seq += 1
        raw += hmac.new(self.key, raw, hashlib.sha256).digest()[:6]
        raw += crc16(raw).to_bytes(2, "little")
        return cobs_encode(raw) + b"\x00"

    def open(self, enc):
        raw = cobs_decode(enc)
        if not 16 <= len(raw) <= 56:
            raise ValueError(f"length {len(raw)}")
        if crc16(raw[:-2]) != int.from_bytes(raw[-2:], "little"):
            raise ValueError("crc")
        body = raw[:-2]
        if body[0] >> 6 != 1 or (body[0] >> 5) & 1 != 1 or body[1] != self.fish:
            raise ValueError("header")
        if not hmac.compare_digest(hmac.new(self.key, body[:-6], hashlib.sha256).digest()[:6], body[-6:]):
            raise ValueError("mac")
        seq = int.from_bytes(body[2:8], "little")
        if self.last_rx is not None and seq <= self.last_rx:
            raise ValueError(f"replay {seq} <= {self.last_rx}")
        self.last_rx = seq
        return body[0] & 0x1F, seq, body[8:-6]


def describe(mtype, seq, p):
    epoch, index = seq >> 16, seq & 0xFFFF
    if mtype == 5:
        v, servo, tele, fs = struct.unpack("<HBBH", p)
        return f"hello seq {epoch}:{index} firmware 0x{v:04x} servo {servo} Hz telemetry {tele} Hz failsafe {fs} ms"
    if mtype == 3:
        return f"ack seq {epoch}:{index} cmd_id {p[0]} code {p[1]}"
    if mtype == 4:
        tick, state, bat, crc, mac, rep = struct.unpack("<HBBBBB", p[:7])
        s = p[7:]
        if state & 0x10:
            samples = [v for (v,) in struct.iter_unpack("<h", s)]
        elif s:
            samples = [struct.unpack("<h", s[:2])[0]]
            for d in s[2:]:
                samples.append(samples[-1] + (d - 256 if d > 127 else d))
        else:
            samples = []
        kind = ["stop", "swim", "turn", "servo"][state & 7] if state & 7 < 4 else "?"
        return (f"telemetry seq {epoch}:{index} tick {tick} {kind}{' failsafe' if state & 8 else ''}"
                f"{' abs' if state & 16 else ''} battery {bat * 0.04:.2f} V errors crc {crc} mac {mac} "
                f"replay {rep} servo_dd {samples}")
    return f"type {mtype} seq {epoch}:{index} payload {p.hex()}"


def command(cmd_id, words):
    k = words[0]
    a = [int(x) for x in words[1:]]
    if k == "swim":
        return 1, struct.pack("<BBHHh", cmd_id, 1, *a)
    if k == "turn":
        return 1, struct.pack("<BBBHHH", cmd_id, 2, *a)
    if k == "stop":
        return 1, struct.pack("<BB", cmd_id, 0)
    if k == "servo":
        return 2, struct.pack("<Bh", cmd_id, *a)
    raise SystemExit(f"unknown command {k}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("pty")
    ap.add_argument("--fish", type=int, default=1)
    ap.add_argument("--key", default=DEV_KEY.hex())
    ap.add_argument("--epoch", type=int, default=int(time.time()))
    ap.add_argument("--seconds", type=float, default=5)
    ap.add_argument("--cmd", action="append", default=[])
    ap.add_argument("--cmd-id", type=int, default=1)
    ap.add_argument("--at", type=float, default=1.0)
    ap.add_argument("--heartbeat-hz", type=float, default=4)
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args()

    fd = os.open(args.pty, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    tty.setraw(fd)
    # 9600 8N1 (a PTY ignores the speed; a USB serial adapter needs it)
    attrs = termios.tcgetattr(fd)
    attrs[4] = attrs[5] = termios.B9600
    termios.tcsetattr(fd, termios.TCSANOW, attrs)
    link = Link(args.fish, bytes.fromhex(args.key), args.epoch)
    start = time.monotonic()
    last_sent = -1.0
    buf = bytearray()
    todo = []
    for i, c in enumerate(args.cmd):
        words, _, at = c.partition("@")
        todo.append([float(at) if at else args.at, args.cmd_id + i, words.split(), False])
    last_cmd = -1.0
    counts = {}
    while time.monotonic() - start < args.seconds:
        now = time.monotonic() - start
        due = [c for c in todo if not c[3] and now >= c[0]]
        if due and now - last_cmd >= 0.15:
            at, cmd_id, words, _ = due[0]
            mtype, payload = command(cmd_id, words)
            os.write(fd, link.seal(mtype, payload))
            last_cmd = last_sent = now
        elif args.heartbeat_hz > 0 and now - last_sent >= 1.0 / args.heartbeat_hz:
            os.write(fd, link.seal(0))
            last_sent = now
        r, _, _ = select.select([fd], [], [], 0.01)
        if r:
            try:
                buf += os.read(fd, 256)
            except BlockingIOError:
                pass
        while b"\x00" in buf:
            i = buf.index(0)
            chunk, buf = bytes(buf[:i]), buf[i + 1:]
            if not chunk:
                continue
            try:
                mtype, seq, p = link.open(chunk)
            except ValueError as e:
                if not counts and not link.errors and len(chunk) < 57 and link.last_rx is None and now < 0.5:
                    # opened the line in the middle of a frame: resync, as the protocol says
                    print(f"{now:7.3f} (joined mid-frame, {len(chunk)} bytes skipped)")
                    continue
                link.errors += 1
                print(f"{now:7.3f} REJECTED {e}: {chunk.hex()}")
                continue
            counts[mtype] = counts.get(mtype, 0) + 1
            if mtype == 3:
                for c in todo:
                    if c[1] == p[0] and p[1] == 0:
                        c[3] = True
            if not args.quiet or mtype != 4:
                print(f"{now:7.3f} {describe(mtype, seq, p)}")
    names = {3: "ack", 4: "telemetry", 5: "hello"}
    acked = all(c[3] for c in todo)
    print("received", ", ".join(f"{n} {names.get(t, t)}" for t, n in sorted(counts.items())),
          f"rejected {link.errors}", "all acked" if acked else "NOT ALL ACKED")
    sys.exit(0 if link.errors == 0 and acked else 1)


if __name__ == "__main__":
    main()
