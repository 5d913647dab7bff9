"""Reads an Xsens MVNX recording with PyPI's `mvnx` 0.2 (Alex Harston's reader; installed
--no-deps by scripts/setup-python.sh), for motion/tests/mvnx.rs: the Rust reader
(motion/src/mvnx.rs) and this one must agree on the segment positions of every frame.

    python mvnx_read.py RECORDING.mvnx OUT.json

OUT.json: what the package reports, converted to JSON:

- "version", "build": the <mvn> element's attributes; "label", "frame_rate", "segment_count",
  "configuration": the <subject>'s (as the package keeps them, strings);
  "security_code": the <securityCode> code.
- "segments": the segment labels in id order (the package's id -> label dict).
- "skipped_types": the `type` of the frames the package skips (it drops the first three frames
  of <frames>, the calibration poses, by position, not by type).
- "time", "index", "ms": per kept frame, the attributes as the package reads them (strings).
- "position": per kept frame, the 3 x segment-count numbers of its <position> (MVN's Z-up world
  frame, metres, segment after segment), as the package parses them (float64).

The package finds everything by position in the XML tree (root[0] <mvn>, root[1] <comment>,
root[2] <subject>, root[3] <securityCode>; the subject's [1] <segments>, [2] <sensors>,
[3] <joints>, [6] <frames>; a frame's [0] <orientation>, [1] <position>), so a file laid out
otherwise fails here (an exception, exit status 1).
"""

import json
import sys

from mvnx.models import MVNX


def main():
    if len(sys.argv) != 3:
        sys.exit("usage: mvnx_read.py RECORDING.mvnx OUT.json")
    path, out = sys.argv[1], sys.argv[2]
    m = MVNX(path)
    segments = [label for _, label in sorted(m.segments.items(), key=lambda kv: int(kv[0]))]
    frames = m.root[2][6]
    position = m.position
    n = len(frames) - 3
    if position.size == 0:
        position = position.reshape(n, 0)
    result = {
        "version": m.version,
        "build": m.build,
        "label": m.label,
        "frame_rate": m.frameRate,
        "segment_count": m.segmentCount,
        "configuration": m.configuration,
        "security_code": m.securityCode,
        "segments": segments,
        "skipped_types": [f.attrib.get("type") for f in frames[:3]],
        "time": list(m.time),
        "index": m.parse_index(),
        "ms": list(m.ms),
        "position": [[float(v) for v in row] for row in position],
    }
    with open(out, "w", encoding="utf-8") as f:
        json.dump(result, f)


if __name__ == "__main__":
    main()
