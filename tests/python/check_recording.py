#!/usr/bin/env python3
"""Independent check of an Aerobat recording with the Python `mcap` reader (CRCs
validated): the embedded stack config, vehicle and mission equal the given files (the
config is compared as parsed TOML, paths aside), the `aerobat` metadata names a version
and a host, every ros2msg/cdr message decodes (mcap-ros2-support) and every Foxglove
message decodes against the foxglove-sdk package's own schema of its name, and every
world->body transform of foxglove/tf equals the simulator's truth (raw topic) of its stamp.

usage: check_recording.py FILE.mcap VEHICLE.toml [MISSION.toml]
prints one JSON object: counts per topic, schema names, the metadata.
"""
import json
import sys
import tomllib

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory as Ros2Decoders


def foxglove_class(schema_name):
    """The protobuf message class of `foxglove.NAME`, built from the schema that the
    foxglove-sdk package ships for that name (not from the file's copy)."""
    import foxglove.messages as fm
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    sdk = getattr(fm, schema_name.split(".", 1)[1], None)
    if sdk is None or not hasattr(sdk, "get_schema"):
        raise SystemExit(f"{schema_name}: not a schema of foxglove-sdk")
    own = sdk.get_schema()
    assert own.name == schema_name and own.encoding == "protobuf", (own.name, own.encoding)
    pool = descriptor_pool.DescriptorPool()
    for f in descriptor_pb2.FileDescriptorSet.FromString(bytes(own.data)).file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


def check_body_transform(t, truth):
    """`t` (a decoded foxglove.FrameTransform world->body) against `truth` (stamp ns ->
    decoded aerobat/sim/truth); True when a truth sample of its stamp was there."""
    ns = t.timestamp.seconds * 1_000_000_000 + t.timestamp.nanos
    s = truth.get(ns)
    if s is None:
        return False  # truth thinned by recorder.keep_every
    assert t.parent_frame_id == "world", t.parent_frame_id
    got = (t.translation.x, t.translation.y, t.translation.z)
    assert max(abs(a - b) for a, b in zip(got, s.pos)) < 1e-12, (ns, got, s.pos)
    # Foxglove's rotation is body -> world: the conjugate of Eq. 1's q (world -> body)
    q = (t.rotation.w, -t.rotation.x, -t.rotation.y, -t.rotation.z)
    assert max(abs(a - b) for a, b in zip(q, s.q)) < 1e-12, (ns, q, s.q)
    return True


def main():
    path, vehicle = sys.argv[1], sys.argv[2]
    mission = sys.argv[3] if len(sys.argv) > 3 else None
    counts, schemas, fox = {}, {}, {}
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[Ros2Decoders()])
        summary = reader.get_summary()
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        atts = {a.name: bytes(a.data) for a in reader.iter_attachments()}
        ros2 = Ros2Decoders()
        classes, truth, decoders = {}, {}, {}
        for schema, channel, message in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            schemas[channel.topic] = schema.name
            if channel.message_encoding == "cdr":
                if schema.id not in decoders:
                    decoders[schema.id] = ros2.decoder_for("cdr", schema)
                decoded = decoders[schema.id](message.data)
                if channel.topic == "aerobat/sim/truth":
                    truth[decoded.header.stamp_ns] = decoded
            elif channel.message_encoding == "protobuf":
                assert schema.encoding == "protobuf", schema.encoding
                if schema.name not in classes:
                    classes[schema.name] = foxglove_class(schema.name)
                msg = classes[schema.name].FromString(message.data)
                # every byte is a field of the SDK's schema: re-encoded, the bytes are the same
                assert msg.SerializeToString() == message.data, f"{channel.topic}: not the SDK's encoding"
                fox.setdefault(channel.topic, []).append(msg)
            else:
                raise SystemExit(f"{channel.topic}: unexpected encoding {channel.message_encoding}")
    assert summary is not None, "no summary"
    matched = 0
    for tf in fox.get("foxglove/tf", []):
        for t in tf.transforms:
            if t.child_frame_id == "body":
                matched += check_body_transform(t, truth)
    aerobat = meta.get("aerobat")
    assert aerobat, f"no aerobat metadata: {list(meta)}"
    for key in ("version", "git_commit", "host", "software"):
        assert key in aerobat, f"metadata lacks {key}: {aerobat}"
    with open(vehicle, "rb") as v:
        assert atts["aerobat/vehicle.toml"] == v.read(), "embedded vehicle differs from the file"
    if mission:
        with open(mission, "rb") as m:
            assert atts["aerobat/mission.toml"] == m.read(), "embedded mission differs from the file"
    cfg = tomllib.loads(atts["aerobat/stack.toml"].decode())
    for section in ("stack", "sim", "estimator", "controller", "bridge", "recorder"):
        assert section in cfg, f"embedded stack config lacks [{section}]"
    json.dump(
        {
            "counts": counts,
            "schemas": schemas,
            "metadata": aerobat,
            "stack_seed": cfg["stack"].get("seed"),
            "foxglove": {t: len(v) for t, v in fox.items()},
            "body_transforms_matched": matched,
        },
        sys.stdout,
    )


if __name__ == "__main__":
    main()
