#!/usr/bin/env python3
"""Decode every message of an MCAP bag with Foxglove's Python reader (mcap + mcap-ros2-support),
which parses the bag's own ros2msg schemas and CDR independently of ros2-bag, and print them as
JSON lines: {"topic", "type", "log_time", "msg"}.

    python decode.py BAG.mcap > decoded.jsonl
"""
import json
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def plain(v):
    """A decoded ROS message (dynamic class) as JSON-able data."""
    if isinstance(v, (bytes, bytearray, memoryview)):
        return list(bytes(v))
    if isinstance(v, (list, tuple)):
        return [plain(x) for x in v]
    if hasattr(v, "__slots__"):
        return {k: plain(getattr(v, k)) for k in v.__slots__}
    if hasattr(v, "tolist"):
        return v.tolist()
    return v


def main():
    with open(sys.argv[1], "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            print(json.dumps({
                "topic": channel.topic,
                "type": schema.name,
                "log_time": message.log_time,
                "msg": plain(decoded),
            }))


if __name__ == "__main__":
    main()
