#!/usr/bin/env python3
"""Independent decoder for the recorder's tests: the `mcap` and `mcap-ros2-support` packages.

Usage: decode_mcap.py FILE.mcap [--stream]

Decodes every message of FILE with CRC validation (chunk, data section and summary CRCs) and
the ROS 2 (ros2msg schema, cdr) decoder, and prints one JSON document on stdout:

  {"messages": [{"topic", "schema", "sequence", "log_time", "publish_time", "fields"}...],
   "schemas": {name: {"encoding", "text"}}, "error": null or "what stopped the reader"}

Floats are printed as {"f64": <IEEE-754 bits of the double>} so that the Rust side compares
them bit for bit (a float32 field arrives as the double of the same value). --stream reads
with the non-seeking (streaming) reader in file order, which is what a file without a summary
needs; an exception while reading (a truncated file) is reported in "error" after the
messages read.
Exit status 0 when the JSON was printed, 2 for bad usage, 3 when the packages are missing.
"""

import json
import struct
import sys

try:
    from mcap.reader import NonSeekingReader, SeekingReader
    from mcap_ros2.decoder import DecoderFactory
except ImportError as exc:  # pragma: no cover - reported to the Rust test
    print(f"missing Python package ({exc})", file=sys.stderr)
    sys.exit(3)


def plain(value):
    """A decoded ROS 2 value as JSON-able data."""
    if isinstance(value, bool):
        return value
    if isinstance(value, int):
        return value
    if isinstance(value, float):
        return {"f64": struct.unpack("<Q", struct.pack("<d", value))[0]}
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, str):
        return value
    if hasattr(value, "__slots__"):
        return {name: plain(getattr(value, name)) for name in value.__slots__}
    raise TypeError(f"cannot convert {type(value)!r}")


def main(argv):
    if len(argv) not in (2, 3) or (len(argv) == 3 and argv[2] != "--stream"):
        print(__doc__, file=sys.stderr)
        return 2
    path, stream = argv[1], len(argv) == 3
    out = {"messages": [], "schemas": {}, "error": None}
    with open(path, "rb") as f:
        factories = [DecoderFactory()]
        if stream:
            reader = NonSeekingReader(f, validate_crcs=True, decoder_factories=factories)
        else:
            reader = SeekingReader(f, validate_crcs=True, decoder_factories=factories)
        try:
            # A streaming reader sorting by log time would read the whole file before
            # yielding anything; file order is log-time order in the recorder's files.
            messages = reader.iter_decoded_messages(log_time_order=not stream)
            for schema, channel, message, decoded in messages:
                out["schemas"][schema.name] = {
                    "encoding": schema.encoding,
                    "text": schema.data.decode(),
                }
                out["messages"].append(
                    {
                        "topic": channel.topic,
                        "schema": schema.name,
                        "message_encoding": channel.message_encoding,
                        "sequence": message.sequence,
                        "log_time": message.log_time,
                        "publish_time": message.publish_time,
                        "fields": plain(decoded),
                    }
                )
        except Exception as exc:  # the Rust test decides whether an error is expected
            out["error"] = f"{type(exc).__name__}: {exc}"
    json.dump(out, sys.stdout)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
