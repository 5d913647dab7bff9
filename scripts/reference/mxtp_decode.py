"""Decodes Xsens MVN network-streamer (MXTP) datagrams independently of the Rust decoder, for
daemon/tests/input_mocap.rs.

    python mxtp_decode.py IN.json OUT.json

IN.json: a list of samples, each a list of datagrams as hex. OUT.json: per sample
{"hermes": ... or null, "spec": ...}:

- "hermes": the header and type-02 pose parsed by PyPI's `pysio-hermes-mvn` (its
  MvnAnalyzeProducer's `_process_header` / `_process_pose`; installed --no-deps by
  scripts/setup-python.sh, the HERMES framework modules it imports stubbed here, since only the
  byte parsing is used). It reads single-datagram samples only (it refuses split ones), so it
  is null for those.
- "spec": a decoder written here straight from the published layout, which also reassembles
  a sample split over several datagrams by its sample counter and datagram index.
"""

import json
import struct
import sys
import types


def stub_hermes():
    """The modules hermes.mvn.producer imports, as stand-ins (no zmq, no I/O)."""

    def module(name, **attrs):
        m = types.ModuleType(name)
        m.__dict__.update(attrs)
        sys.modules[name] = m
        return m

    class Producer:
        pass

    class Stream:
        def __init__(self, *a, **k):
            pass

    module("hermes.utils")
    module("hermes.utils.time_utils", get_time=lambda: 0.0,
           get_time_s_from_utc_time_no_date_str=lambda *a, **k: 0.0)
    module("hermes.utils.types", LoggingSpec=dict, NewDataDict=dict)
    module("hermes.utils.zmq_utils", IP_LOOPBACK="127.0.0.1", PORT_MVN="9763",
           PORT_BACKEND="0", PORT_SYNC_HOST="0", PORT_KILL="0")
    module("hermes.base")
    module("hermes.base.nodes")
    module("hermes.base.nodes.producer", Producer=Producer)
    module("hermes.base.stream", Stream=Stream)


def hermes_decode(datagram):
    from hermes.mvn.producer import MvnAnalyzeProducer

    p = MvnAnalyzeProducer.__new__(MvnAnalyzeProducer)
    p._xsens_sample_index = None
    p._xsens_message_start_time_s = None
    p._xsens_timestep_receive_time_s = None
    p._num_segments = 23
    p._segment_id_mapping = {i: i - 1 for i in range(1, 24)}
    meta, index = p._process_header(datagram, 0)
    if meta["payload_size"] is None:
        return None
    data, end = p._process_pose(datagram, index, meta, {})
    return {
        "message_type": meta["message_type"],
        "counter": meta["counter"],
        "datagram_counter": meta["datagram_counter"],
        "num_items": meta["num_items"],
        "time_code_ms": meta["time_since_start_s"] // 1000,
        "char_id": meta["char_id"],
        "num_segments": meta["num_segments"],
        "payload_size": meta["payload_size"],
        "bytes_used": end,
        "position": [[float(x) for x in row] for row in data["position"][0]],
        "quaternion": [[float(x) for x in row] for row in data["quaternion"][0]],
    }


def spec_decode(datagrams):
    parts = {}
    last = None
    header = None
    for d in datagrams:
        assert d[:4] == b"MXTP", "magic"
        (msg_type, counter, dgram, items, time_ms, char_id, segments, props, fingers,
         _reserved, payload) = struct.unpack(">2sIBBIBBBBHH", d[4:24])
        assert len(d) - 24 == payload, "payload size"
        assert items * 32 == payload, "item count"
        index = dgram & 0x7F
        if dgram & 0x80:
            last = index
        header = (int(msg_type), counter, time_ms, char_id, segments, props, fingers)
        parts[index] = [struct.unpack(">i3f4f", d[24 + 32 * i: 56 + 32 * i]) for i in range(items)]
    assert last is not None and sorted(parts) == list(range(last + 1)), "incomplete sample"
    items = [it for i in range(last + 1) for it in parts[i]]
    msg_type, counter, time_ms, char_id, segments, props, fingers = header
    return {
        "message_type": msg_type,
        "counter": counter,
        "time_code_ms": time_ms,
        "char_id": char_id,
        "num_segments": segments,
        "datagrams": last + 1,
        "items": [{"id": it[0], "pos": list(it[1:4]), "wxyz": list(it[4:8])} for it in items],
    }


def main():
    stub_hermes()
    samples = json.load(open(sys.argv[1]))
    out = []
    for sample in samples:
        datagrams = [bytes.fromhex(h) for h in sample]
        out.append({
            "hermes": hermes_decode(datagrams[0]) if len(datagrams) == 1 else None,
            "spec": spec_decode(datagrams),
        })
    with open(sys.argv[2], "w") as f:
        json.dump(out, f)


if __name__ == "__main__":
    main()
