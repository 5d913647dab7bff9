"""An independent zenoh JointState peer for the end-to-end tests: subscribes with the venv's
eclipse-zenoh, decodes with this package's own CDR / compact codecs (`jointstate.py`, written
from the specs), and prints each decoded message as one JSON line.

`python -m symoflow_sim.zenoh_peer --connect tcp/127.0.0.1:PORT --key joint_states --count 3`
"""

from __future__ import annotations

import argparse
import json
import queue
import struct
import sys
import time

import zenoh

from . import jointstate as js
from .zenoh_bridge import zenoh_config


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m symoflow_sim.zenoh_peer")
    ap.add_argument("--connect", action="append", default=[], metavar="ENDPOINT")
    ap.add_argument("--listen", action="append", default=[], metavar="ENDPOINT")
    ap.add_argument("--key", required=True)
    ap.add_argument("--count", type=int, default=1, help="messages to decode, then exit 0")
    ap.add_argument("--timeout-s", type=float, default=20.0, help="exit 3 if not done by then")
    a = ap.parse_args(argv)
    session = zenoh.open(zenoh_config(a.listen, a.connect))
    inbox: queue.Queue[bytes] = queue.Queue()
    sub = session.declare_subscriber(a.key, lambda s: inbox.put(s.payload.to_bytes()))
    # Tells the test the subscription exists (it still needs to reach the publisher).
    print(json.dumps({"ready": True}), flush=True)
    compact = js.CompactDecoder()
    deadline = time.monotonic() + a.timeout_s
    done = 0
    try:
        while done < a.count:
            left = deadline - time.monotonic()
            if left <= 0:
                print(f"zenoh_peer: {done} of {a.count} messages in {a.timeout_s} s",
                      file=sys.stderr)
                return 3
            try:
                payload = inbox.get(timeout=left)
            except queue.Empty:
                continue
            try:
                enc, m = js.decode_any(payload, compact)
            except js.CodecError as e:
                if "not seen yet" in str(e):
                    continue  # a compact stream joined between two names-carrying messages
                print(f"zenoh_peer: {e}", file=sys.stderr)
                return 4
            print(json.dumps({"encoding": enc, "sec": m.sec, "nanosec": m.nanosec,
                              "frame_id": m.frame_id, "name": m.name, "position": m.position,
                              "velocity": m.velocity, "effort": m.effort,
                              # Exact IEEE bits: JSON floats may lose an ulp in a parser.
                              **{f"{k}_bits": [struct.unpack("<Q", struct.pack("<d", x))[0]
                                               for x in getattr(m, k)]
                                 for k in ("position", "velocity", "effort")},
                              "bytes": len(payload)}), flush=True)
            done += 1
    finally:
        sub.undeclare()
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
