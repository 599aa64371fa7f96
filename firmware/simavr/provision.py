#!/usr/bin/env python3
"""Write the EEPROM provisioning block (fish id + key) for a real fish, as a raw
image for avrdude, so one flashed firmware can be given any fish's identity:

    provision.py --fish 3 --key-file fish3.key > fish3.eep
    avrdude -p m328p -c arduino -P /dev/ttyUSB0 -b 115200 -U eeprom:w:fish3.eep:r

Layout (firmware/src/persist.h): "SHK1", fish id u8, key [32], CRC-16/IBM-3740
LE of the 37 bytes before. Only these 39 bytes are written (the counter ring
after them is left alone, so the boot counter keeps counting up).
Note: the Nano's Optiboot bootloader cannot write EEPROM; use an ISP
programmer (-c usbasp ...), or the compiled-in key header instead.
"""
import argparse, sys


def crc16(data):
    crc = 0xFFFF
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


ap = argparse.ArgumentParser()
ap.add_argument("--fish", type=int, required=True)
g = ap.add_mutually_exclusive_group(required=True)
g.add_argument("--key", help="64 hex digits")
g.add_argument("--key-file", help="a file holding the key as 64 hex digits")
a = ap.parse_args()
key = bytes.fromhex(a.key if a.key else open(a.key_file).read().strip())
if len(key) != 32 or not 1 <= a.fish <= 250:
    sys.exit("need a 32-byte key and a fish id in 1..=250")
block = b"SHK1" + bytes([a.fish]) + key
block += crc16(block).to_bytes(2, "little")
sys.stdout.buffer.write(block)
