#!/usr/bin/env python3
"""Differential vectors for frictiond's DBC codec, made with cantools (the reference).

Writes codec.dbc (every feature: Intel and Motorola, signed and unsigned, sizes 1-64 that
cross bytes, factor and offset, IEEE floats, multiplexing, extended IDs, 64-byte CAN FD) and
codec.csv (message, payload hex as cantools encodes it, the signals as cantools decodes them).

Run: python3 tests/vectors/dbc_vectors.py   (needs: pip install cantools)
"""
import os
import random

import cantools
from cantools.database.can import Database, Message, Signal
from cantools.database.conversion import BaseConversion

rng = random.Random(20261212)
here = os.path.dirname(os.path.abspath(__file__))


def sig(name, start, length, order, signed=False, scale=1, offset=0, is_float=False, mux_ids=None, is_mux=False):
    return Signal(
        name=name, start=start, length=length, byte_order=order, is_signed=signed,
        conversion=BaseConversion.factory(scale=scale, offset=offset, is_float=is_float),
        multiplexer_ids=mux_ids, multiplexer_signal="MUX" if mux_ids is not None else None,
        is_multiplexer=is_mux, comment=f"{name} under test",
    )


messages = []
# Many random layouts: each message packs random non-overlapping signals.
for m in range(40):
    length = rng.choice([1, 2, 4, 8, 8, 8])
    fd = False
    if m % 10 == 9:
        length, fd = 64, True
    bits_used = [False] * (8 * length)
    signals = []
    for k in range(rng.randint(1, 6)):
        order = rng.choice(["little_endian", "big_endian"])
        size = rng.choice([1, 3, 4, 7, 8, 9, 12, 13, 16, 20, 24, 31, 32, 33, 48, 63, 64])
        size = min(size, 8 * length)
        for _ in range(50):
            start = rng.randrange(0, 8 * length)
            if order == "little_endian":
                cover = list(range(start, start + size))
            else:
                msb = 8 * (start // 8) + 7 - start % 8
                cover = [8 * (j // 8) + 7 - j % 8 for j in range(msb, msb + size)]
            if all(0 <= b < 8 * length for b in cover) and not any(bits_used[b] for b in cover):
                for b in cover:
                    bits_used[b] = True
                signed = rng.random() < 0.5 and size > 1
                scale = rng.choice([1, 1, 0.5, 0.1, 0.01, 0.03589, 1.5, 2, 100])
                offset = rng.choice([0, 0, -18.375, -67.67, 10, -1.27])
                signals.append(sig(f"S{m}_{k}", start, size, order, signed, scale, offset))
                break
    # Floats in some messages.
    if m % 7 == 3 and length == 8 and not any(bits_used[0:32]):
        signals.append(sig(f"F{m}", 0, 32, "little_endian", is_float=True))
        for b in range(32):
            bits_used[b] = True
    if m % 13 == 5 and length == 8 and not any(bits_used):
        signals = [sig(f"D{m}", 0, 64, "little_endian", is_float=True)]
    frame_id = rng.randrange(0x1_0000, 0x1FFF_FFFF) if m % 4 == 1 else 0x100 + m
    messages.append(Message(frame_id=frame_id, name=f"MSG{m}", length=length, signals=signals,
                            is_extended_frame=frame_id > 0x7FF, is_fd=fd, comment=f"message {m}"))

# Floats of both widths, Intel and Motorola.
messages.append(Message(frame_id=0x3F0, name="FLOATS", length=16, is_fd=True, signals=[
    sig("F32_LE", 0, 32, "little_endian", is_float=True),
    sig("F32_BE", 39, 32, "big_endian", is_float=True),
    sig("F64_LE", 64, 64, "little_endian", is_float=True),
]))

# A multiplexed message: selector in byte 0, two pages.
mux = [
    sig("MUX", 0, 8, "little_endian", is_mux=True),
    sig("PAGE0_A", 8, 16, "little_endian", True, 0.1, 0, mux_ids=[0]),
    sig("PAGE0_B", 31, 12, "big_endian", False, 1.5, -100, mux_ids=[0]),
    sig("PAGE1_A", 8, 32, "little_endian", False, 1, 0, mux_ids=[1]),
    sig("PAGE1_B", 47, 9, "big_endian", True, 0.5, 0, mux_ids=[1]),
    sig("ALWAYS", 56, 8, "little_endian", False, 1, 0),
]
messages.append(Message(frame_id=0x400, name="MUXED", length=8, signals=mux))

db = Database(messages=messages)
cantools.database.dump_file(db, os.path.join(here, "codec.dbc"))
db = cantools.database.load_file(os.path.join(here, "codec.dbc"))  # read back what was written


def random_raw(s):
    if s.is_float:
        return None
    if s.is_signed:
        return rng.randrange(-(1 << (s.length - 1)), 1 << (s.length - 1))
    return rng.randrange(0, 1 << s.length)


rows = []
while len(rows) < 1200:
    msg = rng.choice(db.messages)
    values = {}
    if msg.is_multiplexed():
        page = rng.choice([0, 1])
        values["MUX"] = page
        chosen = [s for s in msg.signals if s.multiplexer_ids is None or page in s.multiplexer_ids]
    else:
        chosen = msg.signals
    for s in chosen:
        if s.name == "MUX":
            continue
        if s.is_float:
            v = rng.uniform(-1e6, 1e6) if s.length == 64 else float(__import__("struct").unpack("f", __import__("struct").pack("f", rng.uniform(-1e4, 1e4)))[0])
            values[s.name] = v
        else:
            raw = random_raw(s)
            values[s.name] = raw * s.scale + s.offset
    data = msg.encode(values, scaling=True, strict=False)
    decoded = msg.decode(data, decode_choices=False, scaling=True)
    fields = ";".join(f"{k}={float(v)!r}" for k, v in decoded.items())
    rows.append(f"{msg.name},{data.hex().upper()},{fields}")

with open(os.path.join(here, "codec.csv"), "w") as f:
    f.write("message,data,signals\n")
    f.write("\n".join(rows) + "\n")
print(f"wrote {len(db.messages)} messages and {len(rows)} vectors")
