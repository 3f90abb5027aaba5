"""Reads an emslev MCAP with the standard Python tools (mcap + mcap-ros2-support), a client
none of us wrote, and decodes every message of every channel.

usage: python3 .ci/check_mcap.py FILE EXPECTED_TICKS
"""
import sys
from collections import Counter

from mcap.reader import NonSeekingReader, make_reader
from mcap_ros2.decoder import DecoderFactory

path, ticks = sys.argv[1], int(sys.argv[2])
counts = Counter()
first = {}
with open(path, "rb") as f:
    reader = make_reader(f, decoder_factories=[DecoderFactory()])
    for schema, channel, message, decoded in reader.iter_decoded_messages():
        assert channel.message_encoding == "cdr", channel.message_encoding
        assert schema.encoding == "ros2msg", schema.encoding
        assert decoded.time_ns == message.log_time, (channel.topic, decoded.time_ns, message.log_time)
        counts[channel.topic] += 1
        first.setdefault(channel.topic, decoded)
    meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    attachments = [a.name for a in reader.iter_attachments()]
    # A run's record is lz4 (emslev run's default): these readers decompress it themselves.
    chunks = {c.compression for c in reader.get_summary().chunk_indexes}
    assert chunks == {"lz4"}, chunks

# Front to back with every CRC checked (chunks, data section): the same messages again.
with open(path, "rb") as f:
    streamed = Counter(c.topic for _, c, _ in NonSeekingReader(f, validate_crcs=True).iter_messages())
assert streamed == counts, (streamed, counts)

per_tick = ["/plant/sensor", "/plant/state", "/controller/voltage", "/plant/force", "/track/deflection"]
for topic in per_tick:
    assert counts[topic] == ticks, (topic, counts[topic], ticks)
assert counts["/events"] == 2, counts
assert abs(first["/plant/state"].gap_m - 0.0151) < 1e-12, first["/plant/state"]
assert first["/track/deflection"].deflection_m > 0
assert "toml" in meta["scenario"] and meta["result"]["complete"] == "true", meta
assert "scenario.toml" in attachments, attachments
print(f"python mcap check: {sum(counts.values())} messages on {len(counts)} channels decoded: {dict(counts)}")
