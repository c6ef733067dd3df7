#!/usr/bin/env python3
"""Decoding vectors made by cantools (the reference) for DBC files: for each message of each
file, payloads of seeded random bytes (small ones often) that cantools decodes (a payload whose multiplexor value
no signal is defined for is skipped), with the message name and the signals as cantools shows
them. Prints one JSON list of {file, message, id, extended, data, signals}.

Usage: cantools_decode_vectors.py DBC... [--per-message N]
"""
import argparse
import json
import random

import cantools


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dbc", nargs="+")
    ap.add_argument("--per-message", type=int, default=20)
    a = ap.parse_args()
    rng = random.Random(20261214)
    out = []
    for path in a.dbc:
        db = cantools.database.load_file(path)
        for m in db.messages:
            found = 0
            for _ in range(200 * a.per_message):
                if found == a.per_message:
                    break
                # Small values often, so that multiplexors hit the values they are defined for.
                data = bytes(
                    rng.choice([0, 1, 2, 3, rng.randrange(256)]) for _ in range(m.length)
                )
                try:
                    signals = m.decode(data, decode_choices=False, scaling=True)
                except Exception:
                    continue
                found += 1
                out.append({
                    "file": path,
                    "message": m.name,
                    "id": m.frame_id,
                    "extended": m.is_extended_frame,
                    "data": data.hex(),
                    "signals": {k: float(v) for k, v in signals.items()},
                })
    print(json.dumps(out))


if __name__ == "__main__":
    main()
