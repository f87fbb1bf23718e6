#!/usr/bin/env python3
"""An independent Foxglove WebSocket client (the `websockets` package speaking the
Foxglove protocol, subprotocol foxglove.sdk.v1) for Aerobat's live view, and the check of
what it received against the recording of the same flight.

usage:
  live_view.py collect ws://HOST:PORT OUT.json [TOPIC ...]
      connects (retrying for 30 s while the stack starts), subscribes to the TOPICs
      (default foxglove/tf foxglove/paths), keeps every message until the server closes
      (the flight ended) or 120 s, writes them to OUT.json with the advertised channels
      and the wall-clock receive times.
  live_view.py stall ws://HOST:PORT SECONDS
      a stuck viewer: a socket with a 4 KiB receive buffer, subscribes to every channel,
      then reads nothing for SECONDS (the server's queue for it must fill and drop).
  live_view.py compare OUT.json FLIGHT.mcap
      decodes every live message with the foxglove-sdk package's schema of the channel's
      schema name, checks each equals, byte for byte, the recording's message of that
      topic and log time, checks each world->body transform against the simulator's truth
      (raw topic, decoded with mcap-ros2-support) of its stamp, and prints one JSON object:
      counts, the pose frame rate received (frames per wall second while connected).
"""
import base64
import json
import struct
import sys
import time

sys.path.insert(0, __import__("os").path.dirname(__file__))
from check_recording import check_body_transform, foxglove_class  # noqa: E402

SUBPROTOCOL = "foxglove.sdk.v1"
OP_MESSAGE_DATA = 1


def collect(url, out, topics):
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    deadline = time.monotonic() + 30.0
    while True:
        try:
            ws = connect(url, subprotocols=[SUBPROTOCOL], open_timeout=2, max_size=None)
            break
        except (OSError, TimeoutError) as e:
            if time.monotonic() > deadline:
                raise SystemExit(f"{url}: no Foxglove server: {e}")
            time.sleep(0.1)
    assert ws.subprotocol == SUBPROTOCOL, ws.subprotocol
    channels, subs, messages, server_info = {}, {}, [], None
    end = time.monotonic() + 120.0
    with ws:
        try:
            while time.monotonic() < end:
                frame = ws.recv(timeout=end - time.monotonic())
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    if msg["op"] == "serverInfo":
                        server_info = msg
                    elif msg["op"] == "advertise":
                        new = []
                        for c in msg["channels"]:
                            channels[c["id"]] = c
                            if c["topic"] in topics and c["id"] not in subs.values():
                                sid = len(subs) + 1
                                subs[sid] = c["id"]
                                new.append({"id": sid, "channelId": c["id"]})
                        if new:
                            ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                    continue
                if frame[0] != OP_MESSAGE_DATA:
                    continue
                sid, log_time = struct.unpack_from("<IQ", frame, 1)
                topic = channels[subs[sid]]["topic"]
                messages.append(
                    {
                        "topic": topic,
                        "log_time": log_time,
                        "wall": time.monotonic(),
                        "data": base64.b64encode(frame[13:]).decode(),
                    }
                )
        except (ConnectionClosed, TimeoutError):
            pass
    assert server_info is not None, "no serverInfo"
    with open(out, "w") as f:
        json.dump(
            {"server": server_info, "channels": list(channels.values()), "messages": messages}, f
        )


def stall(url, seconds):
    import socket
    from urllib.parse import urlparse

    from websockets.sync.client import connect

    u = urlparse(url)
    deadline = time.monotonic() + 30.0
    while True:
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        # a small window, fixed before connecting: the server's writes back up at once
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        try:
            sock.connect((u.hostname, u.port))
            break
        except OSError as e:
            sock.close()
            if time.monotonic() > deadline:
                raise SystemExit(f"{url}: no Foxglove server: {e}")
            time.sleep(0.1)
    # max_queue=1: the client's reader thread stops taking frames off the socket
    with connect(url, sock=sock, subprotocols=[SUBPROTOCOL], max_size=None, max_queue=1) as ws:
        subscribed = 0
        while not subscribed:
            frame = ws.recv(timeout=10)
            if isinstance(frame, str) and json.loads(frame)["op"] == "advertise":
                chans = json.loads(frame)["channels"]
                subs = [{"id": i + 1, "channelId": c["id"]} for i, c in enumerate(chans)]
                ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                subscribed = len(chans)
        time.sleep(seconds)
    print(json.dumps({"subscribed": subscribed}))


def compare(live_path, mcap_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory as Ros2Decoders

    with open(live_path) as f:
        live = json.load(f)
    channels = {c["topic"]: c for c in live["channels"]}
    recorded, truth = {}, {}
    with open(mcap_path, "rb") as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[Ros2Decoders()])
        truth_decoder = None
        for schema, channel, message in reader.iter_messages(
            topics=[*channels, "aerobat/sim/truth"]
        ):
            if channel.topic == "aerobat/sim/truth":
                if truth_decoder is None:
                    truth_decoder = Ros2Decoders().decoder_for("cdr", schema)
                decoded = truth_decoder(message.data)
                truth[decoded.header.stamp_ns] = decoded
            else:
                recorded[(channel.topic, message.log_time)] = bytes(message.data)
    assert live["messages"], "no live message received"
    counts, classes, poses, matched_truth = {}, {}, [], 0
    for m in live["messages"]:
        c = channels[m["topic"]]
        assert c["encoding"] == "protobuf", c
        data = base64.b64decode(m["data"])
        name = c["schemaName"]
        if name not in classes:
            classes[name] = foxglove_class(name)
        msg = classes[name].FromString(data)
        assert msg.SerializeToString() == data, f"{m['topic']}: not the SDK's encoding"
        key = (m["topic"], m["log_time"])
        assert key in recorded, f"{key}: served live but not in the recording"
        assert recorded[key] == data, f"{key}: live bytes differ from the recording's"
        counts[m["topic"]] = counts.get(m["topic"], 0) + 1
        if m["topic"] == "foxglove/tf":
            poses.append(m["wall"])
            for t in msg.transforms:
                if t.child_frame_id == "body":
                    matched_truth += check_body_transform(t, truth)
        if m["topic"] == "foxglove/paths":
            ids = {e.id for e in msg.entities}
            assert {"plan", "flown", "waypoints"} <= ids, ids
    assert matched_truth > 0, "no world->body transform matched a truth sample"
    span = poses[-1] - poses[0] if len(poses) > 1 else 0.0
    json.dump(
        {
            "counts": counts,
            "recorded_foxglove": sum(1 for k in recorded if k[0] in counts),
            "matched_truth": matched_truth,
            "pose_rate_hz": (len(poses) - 1) / span if span > 0 else 0.0,
            "pose_wall_span_s": span,
        },
        sys.stdout,
    )


def main():
    if len(sys.argv) >= 4 and sys.argv[1] == "collect":
        collect(sys.argv[2], sys.argv[3], sys.argv[4:] or ["foxglove/tf", "foxglove/paths"])
    elif len(sys.argv) == 4 and sys.argv[1] == "stall":
        stall(sys.argv[2], float(sys.argv[3]))
    elif len(sys.argv) == 4 and sys.argv[1] == "compare":
        compare(sys.argv[2], sys.argv[3])
    else:
        raise SystemExit(__doc__)


if __name__ == "__main__":
    main()
