"""Reads a batchrl run log with the official Python `mcap` package and prints
what it found as one JSON object (the end-to-end tests compare it).

    mcap_check.py finished FILE   the indexed reader (`make_reader` on a file);
                                  fails unless the summary, chunk indexes and
                                  statistics are present and agree with the data
    mcap_check.py cut FILE        a killed run's log: what `make_reader` raises,
                                  and what the non-seeking reader reads before
                                  the cut (docs/ARCHITECTURE.md "Run logs")

Per channel it prints the message count, the sequence numbers and a SHA-256
over the payloads in order: equal hashes mean equal payloads.
"""

import hashlib
import json
import sys

from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import NonSeekingReader, make_reader
from mcap.records import Chunk, DataEnd, Footer, Message, MessageIndex
from mcap.stream_reader import StreamReader, breakup_chunk


def fail(message):
    print(f"mcap_check: {message}", file=sys.stderr)
    sys.exit(1)


class Channels:
    """Per-topic counts, sequences and payload hashes, in the order given."""

    def __init__(self):
        self.topics = {}

    def add(self, topic, message):
        entry = self.topics.setdefault(
            topic, {"count": 0, "sequences": [], "sha256": hashlib.sha256()}
        )
        entry["count"] += 1
        entry["sequences"].append(message.sequence)
        entry["sha256"].update(len(message.data).to_bytes(8, "little"))
        entry["sha256"].update(message.data)

    def json(self):
        return {
            topic: {
                "count": e["count"],
                "sequences": e["sequences"],
                "sha256": e["sha256"].hexdigest(),
            }
            for topic, e in sorted(self.topics.items())
        }


def check_message_indexes(path, summary):
    """Every chunk index points at its chunk, and each of its message indexes
    lists exactly that chunk's messages of one channel, at their offsets."""
    problems = []
    with open(path, "rb") as f:
        for index in summary.chunk_indexes:
            where = f"chunk at {index.chunk_start_offset}"
            f.seek(index.chunk_start_offset)
            chunk = next(StreamReader(f, skip_magic=True, emit_chunks=True).records)
            if not isinstance(chunk, Chunk):
                problems.append(f"{where}: the chunk index points at a {type(chunk).__name__}")
                continue
            # Message offsets within the chunk's records (uncompressed: batchrl
            # writes no compression); breakup_chunk checks the chunk's CRC.
            breakup_chunk(chunk, validate_crc=True)
            if chunk.compression:
                problems.append(f"{where}: compressed ({chunk.compression})")
                continue
            data = chunk.data
            at = {}
            offset = 0
            while offset < len(data):
                opcode = data[offset]
                length = int.from_bytes(data[offset + 1 : offset + 9], "little")
                if opcode == Opcode.MESSAGE:
                    body = data[offset + 9 :]
                    channel_id = int.from_bytes(body[0:2], "little")
                    log_time = int.from_bytes(body[6:14], "little")
                    at.setdefault(channel_id, []).append((log_time, offset))
                offset += 9 + length
            for channel_id, start in index.message_index_offsets.items():
                f.seek(start)
                mi = next(StreamReader(f, skip_magic=True).records)
                if not isinstance(mi, MessageIndex) or mi.channel_id != channel_id:
                    problems.append(f"{where}: message index of channel {channel_id} is not there")
                    continue
                if sorted(mi.records) != sorted(at.get(channel_id, [])):
                    problems.append(f"{where}: message index of channel {channel_id} is wrong")
            if set(index.message_index_offsets) != set(at):
                problems.append(f"{where}: message indexes cover channels {sorted(index.message_index_offsets)}, messages {sorted(at)}")
    return problems


def finished(path):
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        if summary is None:
            fail(f"{path}: no summary section")
        stats = summary.statistics
        if stats is None:
            fail(f"{path}: no statistics record")
        if not summary.chunk_indexes:
            fail(f"{path}: no chunk indexes")
        channels = Channels()
        times = []
        for _schema, channel, message in reader.iter_messages():
            channels.add(channel.topic, message)
            times.append(message.log_time)
        metadata = [m.name for m in reader.iter_metadata()]
    topic_of = {c.id: c.topic for c in summary.channels.values()}
    counted = {t: e["count"] for t, e in channels.json().items()}
    stated = {
        topic_of[cid]: n for cid, n in stats.channel_message_counts.items() if n
    }
    problems = []
    if stated != counted:
        problems.append(f"statistics count {stated}, the chunks hold {counted}")
    if stats.message_count != sum(counted.values()):
        problems.append(
            f"statistics message_count {stats.message_count}, read {sum(counted.values())}"
        )
    if stats.chunk_count != len(summary.chunk_indexes):
        problems.append(
            f"statistics chunk_count {stats.chunk_count}, {len(summary.chunk_indexes)} chunk indexes"
        )
    if times and (stats.message_start_time, stats.message_end_time) != (
        min(times),
        max(times),
    ):
        problems.append("statistics message times disagree with the messages")
    if (stats.channel_count, stats.schema_count) != (
        len(summary.channels),
        len(summary.schemas),
    ):
        problems.append("statistics channel or schema count disagrees with the summary")
    if stats.metadata_count != len(metadata) or len(summary.metadata_indexes) != len(
        metadata
    ):
        problems.append("metadata count or index disagrees with the metadata records")
    problems += check_message_indexes(path, summary)
    for topic, e in channels.json().items():
        if e["sequences"] != list(range(e["count"])):
            problems.append(f"{topic}: sequences are not 0..{e['count'] - 1}")
    # The linear reader checks the data section's CRC and sees every record.
    with open(path, "rb") as f:
        linear = Channels()
        records = list(StreamReader(f, validate_crcs=True).records)
    ends = [r for r in records if isinstance(r, (DataEnd, Footer))]
    if len(ends) != 2:
        problems.append("no data end and footer records")
    topic_by_id = topic_of
    for r in records:
        if isinstance(r, Message):
            linear.add(topic_by_id[r.channel_id], r)
    if linear.json() != channels.json():
        problems.append("the linear and the indexed reader disagree")
    if problems:
        fail(f"{path}: " + "; ".join(problems))
    return {
        "channels": channels.json(),
        "message_count": stats.message_count,
        "chunk_count": stats.chunk_count,
        "metadata": metadata,
    }


def cut(path):
    result = {}
    with open(path, "rb") as f:
        try:
            n = sum(1 for _ in make_reader(f).iter_messages())
            result["make_reader"] = f"read {n} messages"
        except McapError as e:
            result["make_reader"] = type(e).__name__
    channels = Channels()
    with open(path, "rb") as f:
        try:
            for _schema, channel, message in NonSeekingReader(f).iter_messages(
                log_time_order=False
            ):
                channels.add(channel.topic, message)
            result["stopped_by"] = None
        except McapError as e:
            result["stopped_by"] = type(e).__name__
    result["channels"] = channels.json()
    return result


def main():
    if len(sys.argv) != 3 or sys.argv[1] not in ("finished", "cut"):
        fail("usage: mcap_check.py finished|cut FILE")
    mode, path = sys.argv[1:]
    print(json.dumps(finished(path) if mode == "finished" else cut(path), indent=1))


if __name__ == "__main__":
    main()
