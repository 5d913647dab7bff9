"""Example partner publisher: streams an InterHuman processed person file as the daemon's zenoh
skeleton message (the format `daemon/src/input/zenoh.rs` documents).

`python -m symoflow_sim.partner_pub --file P.npy --connect tcp/127.0.0.1:PORT
[--key symoflow/partner/skeleton] [--rate 30] [--loop] [--up z|y] [--count N]`

One message per frame, JSON:
`{"seq": 12, "stamp_s": 1718000000.4, "up": "z", "joints": [[x, y, z], ... 22 in SMPL-22 order]}`.
The file's rows are `(T, 492)` float32; the first 66 numbers of a row are the 22 body joints'
positions in metres, in InterHuman's raw axes (Z up), which `--up z` (the default) sends as they
are; `--up y` turns them Y up first, `(x, y, z) -> (x, z, -y)`, as the Rust reader does.
`seq` counts messages from 0 (and on across loops); `stamp_s` is the wall-clock time at the start
plus `seq / rate`, so stamps increase even across a restart of the publisher. Messages go out
every `1 / rate` seconds of wall time, in order (congestion control BLOCK). Before the first
one the publisher waits (up to `--wait-subscriber-s`) until a subscriber matches the key, so
no frame is sent into the void. Scouting is off: only the given endpoints are used.

Exit status: 0 when done, 2 for a file it cannot stream, 3 when no subscriber matched in time.
The last line on stdout is a JSON summary (`published`, `key`, `frames_in_file`).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import zenoh

from .zenoh_bridge import zenoh_config

DEFAULT_KEY = "symoflow/partner/skeleton"
PROCESSED_COLUMNS = 492
NUM_JOINTS = 22
# Positions are sent rounded to the micrometre: shorter messages, far below any mocap noise.
DECIMALS = 6


class PartnerFileError(ValueError):
    """A file that is not a streamable InterHuman person file (the message names it)."""


def load_positions(path: Path) -> np.ndarray:
    """The `(T, 22, 3)` body joint positions of a processed person file, Z up, metres."""
    try:
        arr = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as e:
        raise PartnerFileError(f"{path}: not a readable .npy file: {e}") from e
    if arr.ndim != 2 or arr.shape[1] != PROCESSED_COLUMNS or arr.shape[0] == 0:
        raise PartnerFileError(
            f"{path}: shape {arr.shape}, expected (T, {PROCESSED_COLUMNS}) with T >= 1 "
            "(an InterHuman processed person file)")
    pos = np.asarray(arr[:, : NUM_JOINTS * 3], dtype=np.float64).reshape(-1, NUM_JOINTS, 3)
    bad = np.argwhere(~np.isfinite(pos))
    if len(bad):
        frame, joint, _ = bad[0]
        raise PartnerFileError(f"{path}: non-finite position at frame {frame}, joint {joint}")
    return pos


def zup_to_yup(pos: np.ndarray) -> np.ndarray:
    """InterHuman's Z-up -> Y-up step, `(x, y, z) -> (x, z, -y)` (motion/src/frames.rs)."""
    return np.stack([pos[..., 0], pos[..., 2], -pos[..., 1]], axis=-1)


def message(seq: int, stamp_s: float, up: str, joints: np.ndarray) -> bytes:
    """One skeleton message as UTF-8 JSON (NaN is refused rather than written as a non-JSON token)."""
    body = {"seq": seq, "stamp_s": stamp_s, "up": up,
            "joints": np.round(joints, DECIMALS).tolist()}
    return json.dumps(body, allow_nan=False, separators=(",", ":")).encode()


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="python -m symoflow_sim.partner_pub",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--file", required=True, type=Path, help="InterHuman person file (T, 492)")
    ap.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                    help="zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)")
    ap.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                    help="zenoh endpoint to listen on (repeatable)")
    ap.add_argument("--key", default=DEFAULT_KEY)
    ap.add_argument("--rate", type=float, default=30.0, help="messages per second (the file is 30 fps)")
    ap.add_argument("--loop", action="store_true", help="start again after the last frame")
    ap.add_argument("--up", choices=["z", "y"], default="z",
                    help="axes to send: z (the file's own) or y (turned Y up)")
    ap.add_argument("--count", type=int, default=None,
                    help="stop after this many messages (default: the file once, or forever with --loop)")
    ap.add_argument("--wait-subscriber-s", type=float, default=30.0,
                    help="how long to wait for a matching subscriber before the first message")
    a = ap.parse_args(argv)
    if not (a.rate > 0 and np.isfinite(a.rate)):
        ap.error(f"--rate {a.rate}: must be a positive number of messages per second")
    if a.count is not None and a.count < 0:
        ap.error(f"--count {a.count}: must be >= 0")
    if not a.connect and not a.listen:
        ap.error("give --connect or --listen (scouting is off)")
    return a


def main(argv: list[str] | None = None) -> int:
    a = parse_args(argv)
    try:
        pos = load_positions(a.file)
    except PartnerFileError as e:
        print(f"partner_pub: {e}", file=sys.stderr)
        return 2
    if a.up == "y":
        pos = zup_to_yup(pos)
    frames = len(pos)
    total = a.count if a.count is not None else (None if a.loop else frames)
    if not a.loop and total is not None:
        total = min(total, frames)

    session = zenoh.open(zenoh_config(a.listen, a.connect))
    published = 0
    try:
        pub = session.declare_publisher(a.key, congestion_control=zenoh.CongestionControl.BLOCK,
                                        express=True)
        deadline = time.monotonic() + a.wait_subscriber_s
        while not pub.matching_status.matching:
            if time.monotonic() > deadline:
                print(f"partner_pub: no subscriber on {a.key!r} within {a.wait_subscriber_s} s",
                      file=sys.stderr)
                return 3
            time.sleep(0.01)
        stamp0 = time.time()
        start = time.monotonic()
        while total is None or published < total:
            due = start + published / a.rate
            wait = due - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            pub.put(message(published, stamp0 + published / a.rate, a.up, pos[published % frames]))
            published += 1
        pub.undeclare()
    except KeyboardInterrupt:
        pass
    finally:
        session.close()
    print(json.dumps({"published": published, "key": a.key, "frames_in_file": frames}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
