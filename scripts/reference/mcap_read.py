"""Reads a `symoflow run --record` MCAP file with independent implementations, for
tests/tests/record_cli.rs: PyPI's `mcap` (Foxglove's Python reader) for the container and
`rosbags` (its own ROS 2 type system and CDR deserializer, Humble's message definitions) for
the JointState messages, so a layout mistake in the daemon's CDR encoder (which the sidecar's
decoder shares the spec reading of) cannot hide.

    python mcap_read.py RECORDING.mcap OUT.json

OUT.json:
- "profile", "library": the header's;
- "schemas": {name: encoding}; "channels": {topic: {"encoding", "schema"}};
- "counts": messages per topic; "truncated": true when the file ended mid-record (a recording
  cut short) and "error" the reader's message then;
- "joint_states": per CDR topic, the decoded messages: [{"t_ns", "sec", "nanosec", "name",
  "position", "velocity", "effort"}] (at most the first 50 and the last 50);
- "json_topics": per JSON topic, the first message decoded (and whether every one parsed).
"""

import json
import sys

from mcap.reader import NonSeekingReader
from rosbags.typesys import Stores, get_typestore


def main() -> int:
    path, out = sys.argv[1], sys.argv[2]
    store = get_typestore(Stores.ROS2_HUMBLE)
    result = {"schemas": {}, "channels": {}, "counts": {}, "joint_states": {}, "json_topics": {},
              "truncated": False, "error": None}
    kept = {}
    # Sequential, record by record (a non-seeking reader answers one query per open): a file
    # cut short yields everything before the cut.
    with open(path, "rb") as f:
        try:
            header = NonSeekingReader(f).get_header()
            result["profile"], result["library"] = header.profile, header.library
        except Exception as e:  # noqa: BLE001 - a file that does not even start
            result["error"] = f"header: {e}"
            with open(out, "w") as o:
                json.dump(result, o)
            return 1
    with open(path, "rb") as f:
        reader = NonSeekingReader(f)
        try:
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                topic = channel.topic
                result["counts"][topic] = result["counts"].get(topic, 0) + 1
                if schema is not None:
                    result["schemas"][schema.name] = schema.encoding
                result["channels"][topic] = {"encoding": channel.message_encoding,
                                             "schema": schema.name if schema else None}
                if channel.message_encoding == "cdr":
                    m = store.deserialize_cdr(message.data, schema.name)
                    entry = {"t_ns": message.log_time, "sec": m.header.stamp.sec,
                             "nanosec": m.header.stamp.nanosec, "name": list(m.name),
                             "position": [float(x) for x in m.position],
                             "velocity": [float(x) for x in m.velocity],
                             "effort": [float(x) for x in m.effort]}
                    kept.setdefault(topic, []).append(entry)
                elif channel.message_encoding == "json":
                    j = result["json_topics"].setdefault(topic, {"first": None, "all_parsed": True})
                    try:
                        v = json.loads(message.data)
                        if j["first"] is None:
                            j["first"] = v
                    except ValueError:
                        j["all_parsed"] = False
        except Exception as e:  # noqa: BLE001 - a truncated file ends in the reader's error
            result["truncated"] = True
            result["error"] = f"{type(e).__name__}: {e}"
    for topic, msgs in kept.items():
        result["joint_states"][topic] = msgs[:50] + (msgs[-50:] if len(msgs) > 100 else msgs[50:])
    with open(out, "w") as f:
        json.dump(result, f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
