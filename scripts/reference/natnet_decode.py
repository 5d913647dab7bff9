"""Decodes NatNet datagrams with the NatNet SDK's own Python client (PyPI `natnetsdk`, pinned in
sim/requirements.txt), for daemon/tests/input_mocap.rs: the Rust decoder and this one must
agree on every value of the datagrams the Rust tests build.

    python natnet_decode.py IN.json OUT.json

IN.json: a list of {"kind": "frame" | "modeldef" | "serverinfo", "version": [major, minor],
"hex": "<the whole datagram>"}. OUT.json: one object per input with the decoded values (the SDK
prints to stdout, so the result goes to a file).
"""

import json
import sys

from natnetsdk.NatNetClient import NatNetClient


def floats(v):
    return [float(x) for x in v]


def pose(rb):
    return {
        "id": rb.id_num,
        "pos": floats(rb.pos),
        "rot": floats(rb.rot),
        "error": float(rb.error),
        "valid": bool(rb.tracking_valid),
    }


def frame(client, payload, size, major, minor):
    used, m = client._NatNetClient__unpack_mocap_data(payload, size, major, minor)
    s = m.suffix_data
    return {
        "bytes_used": used,
        "frame_number": m.prefix_data.frame_number,
        "marker_sets": [
            [d.model_name.decode(), [floats(p) for p in d.marker_pos_list]]
            for d in m.marker_set_data.marker_data_list
        ],
        "unlabeled": [floats(p) for p in m.legacy_other_markers.marker_pos_list],
        "rigid_bodies": [pose(rb) for rb in m.rigid_body_data.rigid_body_list],
        "skeletons": [
            {"id": sk.id_num, "bones": [pose(b) for b in sk.rigid_body_list]}
            for sk in m.skeleton_data.skeleton_list
        ],
        "labeled": [
            {
                "id": lm.id_num,
                "pos": floats(lm.pos),
                "size": float(lm.size),
                "param": lm.param,
                # The SDK reports the residual in mm.
                "residual_mm": float(lm.residual),
            }
            for lm in m.labeled_marker_data.labeled_marker_list
        ],
        "timecode": s.timecode,
        "timecode_sub": s.timecode_sub,
        "timestamp": float(s.timestamp),
        "mid_exposure": s.stamp_camera_mid_exposure,
        "data_received": s.stamp_data_received,
        "transmit": s.stamp_transmit,
        "precision": [s.prec_timestamp_secs, s.prec_timestamp_frac_secs],
        "param": s.param,
    }


def bone_desc(rb):
    return {
        "name": rb.sz_name.decode(),
        "id": rb.id_num,
        "parent": rb.parent_id,
        "offset": floats(rb.pos),
    }


def modeldef(client, payload, size, major, minor):
    used, d = client._NatNetClient__unpack_data_descriptions(payload, size, major, minor)
    return {
        "bytes_used": used,
        "marker_sets": [ms.marker_set_name.decode() for ms in d.marker_set_list],
        "rigid_bodies": [bone_desc(rb) for rb in d.rigid_body_list],
        "skeletons": [
            {
                "name": sk.name.decode(),
                "id": sk.id_num,
                "bones": [bone_desc(b) for b in sk.rigid_body_description_list],
            }
            for sk in d.skeleton_list
        ],
    }


def serverinfo(client, payload, size, major, minor):
    client._NatNetClient__unpack_server_info(payload, size, major, minor)
    return {
        "app_name": client.get_application_name(),
        "app_version": list(client.get_server_version()),
        "natnet_version": list(client.get_nat_net_version_server()),
    }


def main():
    items = json.load(open(sys.argv[1]))
    out = []
    for item in items:
        data = bytes.fromhex(item["hex"])
        message_id = int.from_bytes(data[0:2], "little")
        size = int.from_bytes(data[2:4], "little")
        major, minor = item["version"]
        client = NatNetClient()
        decode = {"frame": frame, "modeldef": modeldef, "serverinfo": serverinfo}[item["kind"]]
        result = decode(client, data[4:], size, major, minor)
        result["message_id"] = message_id
        out.append(result)
    with open(sys.argv[2], "w") as f:
        json.dump(out, f)


if __name__ == "__main__":
    main()
