#!/usr/bin/env python3
"""Independent reader of recorder parts: opens each MCAP file given with the Python
`mcap` reader (CRCs validated, summary required) and prints one JSON object per file:
its size, its metadata, attachment names, channel topics, and per topic the messages as
[sequence, log_time, data hex].

usage: read_parts.py PART.mcap [PART.mcap ...]
"""
import json
import os
import sys

from mcap.reader import make_reader


def read(path):
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None, f"{path}: no summary"
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        atts = [a.name for a in reader.iter_attachments()]
        channels = sorted(c.topic for c in summary.channels.values())
        messages = {}
        for _schema, channel, m in reader.iter_messages(log_time_order=False):
            messages.setdefault(channel.topic, []).append([m.sequence, m.log_time, m.data.hex()])
    return {
        "path": path,
        "size": os.path.getsize(path),
        "metadata": meta,
        "attachments": atts,
        "channels": channels,
        "messages": messages,
    }


print(json.dumps([read(p) for p in sys.argv[1:]]))
