#!/usr/bin/env python3
"""Encodes a `frictiond simulate --csv` drive as the CAN traffic of a real car, with cantools
and the car's opendbc DBC, for examples/vw-mqb.toml and examples/hyundai.toml. Checksums and
alive counters are computed here, from opendbc's definitions, independently of frictiond:

- vw-mqb: AUTOSAR E2E profile 2 as opendbc's `volkswagen_mqb_meb_checksum` computes it:
  CRC-8 (poly 0x2F, init 0xFF, final XOR 0xFF), bit by bit, over bytes 1..7 and then the data
  ID byte of the message for the counter value; magnitudes with sign bits, QBit 0 = valid.
- hyundai: WHL_SPD11's checksum as opendbc's safety code (`hyundai_compute_checksum`) counts
  it, checksum and counter split in two 2-bit signals each; ESP12 and SAS11 carry counters.

Faults for the rejection tests: `--bad-checksum MESSAGE:EVERY` flips a checksum bit in every
EVERYth frame of MESSAGE; `--disqualify MESSAGE:SIGNAL:EVERY` sets a qualifier signal to 1 (the
checksum stays right, so only the qualifier rejects). Prints one JSON object with the frame
counts per message and how many frames were spoiled.

Usage: encode_car_drive.py --car vw-mqb|hyundai DRIVE_CSV LOG [--steering-ratio R] [...]
"""
import argparse
import csv
import json
import math
import re

import cantools

G = 9.80665

# opendbc's volkswagen_mqb_meb_crc_constants, for the messages encoded here.
MQB_DATA_IDS = {
    0x86: [0x86] * 16,  # LWI_01
    0xFD: [0xB4, 0xEF, 0xF8, 0x49, 0x1E, 0xE5, 0xC2, 0xC0,
           0x97, 0x19, 0x3C, 0xC9, 0xF1, 0x98, 0xD6, 0x61],  # ESP_21
    0x101: [0xAA] * 16,  # ESP_02
}


def crc8_autosar(data):
    crc = 0xFF
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x2F) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def mqb_checksum(frame_id, data):
    counter = data[1] & 0x0F
    return crc8_autosar(bytes(data[1:]) + bytes([MQB_DATA_IDS[frame_id][counter]]))


def hyundai_wheel_speed_checksum(data):
    chksum = 0
    for i in range(8):
        for j in range(8):
            if i in (1, 3, 5, 7) and j >= 6:
                continue  # the checksum's and the counter's bits
            chksum += (data[i] >> j) & 1
    return (chksum ^ 9) & 15


def load(path):
    text = open(path, encoding="utf-8", errors="replace").read()
    # opendbc's Hyundai file has comments on bare IDs (`CM_ 145 "…";`) that cantools rejects.
    text = re.sub(r'^CM_ \d+ "[^"]*";\s*$', "", text, flags=re.M)
    return cantools.database.load_string(text, strict=False)


def frames_vw(db, s, k, ratio):
    """(message, values) of one sample; the checksum comes later."""
    counter = k % 16
    wheel_deg = math.degrees(s["steer"]) * ratio
    r = math.degrees(s["yaw_rate"])
    yield "ESP_21", {"COUNTER": counter, "ESP_v_Signal": s["speed"] * 3.6}
    yield "LWI_01", {
        "COUNTER": counter,
        "LWI_Lenkradwinkel": abs(wheel_deg),
        "LWI_VZ_Lenkradwinkel": int(wheel_deg < 0),
    }
    yield "ESP_02", {
        "COUNTER": counter,
        "ESP_Gierrate": abs(r),
        "ESP_VZ_Gierrate": int(r < 0),
        "ESP_Querbeschleunigung": s["ay"] / G,
        "ESP_Laengsbeschl": s["ax"],
    }


def frames_hyundai(db, s, k, ratio):
    counter = k % 16
    kmh = s["speed"] * 3.6
    yield "WHL_SPD11", {
        "WHL_SPD_FL": kmh,
        "WHL_SPD_FR": kmh,
        "WHL_SPD_RL": kmh,
        "WHL_SPD_RR": kmh,
        "WHL_SPD_AliveCounter_MSB": counter >> 2,
        "WHL_SPD_AliveCounter_LSB": counter & 3,
    }
    yield "SAS11", {"SAS_Angle": math.degrees(s["steer"]) * ratio, "MsgCount": counter}
    yield "ESP12", {
        "LAT_ACCEL": s["ay"],
        "LONG_ACCEL": s["ax"],
        "YAW_RATE": math.degrees(s["yaw_rate"]),
        "ESP12_AliveCounter": counter,
    }


def encode(db, name, values):
    m = db.get_message_by_name(name)
    full = {sig.name: 0 for sig in m.signals}
    full.update(values)
    # Offsets make 0 out of range for some signals: the raw 0 then (cantools clamps nothing).
    for sig in m.signals:
        if sig.name not in values and sig.minimum is not None and sig.minimum > 0:
            full[sig.name] = sig.minimum
    return m, bytearray(m.encode(full, strict=False, scaling=True, padding=False))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--car", choices=["vw-mqb", "hyundai"], required=True)
    ap.add_argument("drive")
    ap.add_argument("log")
    ap.add_argument("--steering-ratio", type=float, required=True)
    ap.add_argument("--bad-checksum", default=None)
    ap.add_argument("--disqualify", default=None)
    a = ap.parse_args()
    dbc = {"vw-mqb": "dbc/vw_mqb.dbc", "hyundai": "dbc/hyundai_can_generated.dbc"}[a.car]
    db = load(dbc)
    make = frames_vw if a.car == "vw-mqb" else frames_hyundai
    bad = a.bad_checksum.split(":") if a.bad_checksum else None
    disq = a.disqualify.split(":") if a.disqualify else None
    counts, spoiled, seen = {}, 0, {}
    with open(a.drive) as f, open(a.log, "w") as out:
        for k, row in enumerate(csv.DictReader(f)):
            s = {key: float(v) for key, v in row.items() if v != ""}
            for name, values in make(db, s, k, a.steering_ratio):
                n = seen.get(name, 0)
                seen[name] = n + 1
                if disq and name == disq[0] and n % int(disq[2]) == int(disq[2]) - 1:
                    values[disq[1]] = 1
                    spoiled += 1
                m, data = encode(db, name, values)
                if a.car == "vw-mqb":
                    data[0] = mqb_checksum(m.frame_id, data)
                elif name == "WHL_SPD11":
                    c = hyundai_wheel_speed_checksum(data)
                    data[7] = (data[7] & 0x3F) | ((c >> 2) << 6)
                    data[5] = (data[5] & 0x3F) | ((c & 3) << 6)
                if bad and name == bad[0] and n % int(bad[1]) == int(bad[1]) - 1:
                    checksum_byte = 0 if a.car == "vw-mqb" else 7
                    data[checksum_byte] ^= 0x40
                    spoiled += 1
                counts[name] = counts.get(name, 0) + 1
                out.write(f"({s['t']:.6f}) can0 {m.frame_id:03X}#{data.hex().upper()}\n")
    print(json.dumps({"frames": counts, "spoiled": spoiled}))


if __name__ == "__main__":
    main()
