#!/usr/bin/env python3
"""Independent check of FRICTION_ESTIMATE frames in a candump log, with cantools and
dbc/frictiond.dbc: decodes each frame, verifies the CRC-8/SAE-J1850 over the data ID and
bytes 1..7, and that the alive counter steps by one modulo 16. Prints one JSON object.

Usage: check_friction_frames.py LOG [--id 0x3A0] [--data-id 0x3A0] [--dbc dbc/frictiond.dbc]
"""
import argparse
import json
import sys

import cantools


def crc8_j1850(data, crc=0xFF):
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("log")
    ap.add_argument("--id", type=lambda s: int(s, 0), default=0x3A0)
    ap.add_argument("--data-id", type=lambda s: int(s, 0), default=None)
    ap.add_argument("--dbc", default="dbc/frictiond.dbc")
    a = ap.parse_args()
    data_id = a.id if a.data_id is None else a.data_id
    msg = cantools.database.load_file(a.dbc).get_message_by_name("FRICTION_ESTIMATE")
    frames, crc_bad, counter_bad, last_counter = [], 0, 0, None
    for line in open(a.log):
        parts = line.split()
        if len(parts) < 3 or not line.startswith("("):
            continue
        ident, _, payload = parts[2].partition("#")
        if int(ident, 16) != a.id:
            continue
        data = bytes.fromhex(payload)
        d = msg.decode(data, decode_choices=False)
        expected = crc8_j1850(bytes([data_id & 0xFF, data_id >> 8]) + data[1:]) ^ 0xFF
        crc_bad += expected != data[0]
        if last_counter is not None and d["COUNTER"] != (last_counter + 1) % 16:
            counter_bad += 1
        last_counter = d["COUNTER"]
        frames.append({"t": float(parts[0].strip("()")), **{k: float(v) for k, v in d.items()}})
    json.dump({"frames": frames, "crc_bad": crc_bad, "counter_bad": counter_bad}, sys.stdout)


if __name__ == "__main__":
    main()
