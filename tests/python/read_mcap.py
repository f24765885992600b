"""Reads a session.mcap with the `mcap` package (independent of the Rust writer) and prints, as
JSON, the message count per topic, the schemas (name and encoding) and the messages of the
topics asked for (log time in ns; a JSON payload parsed, a protobuf one decoded by its schema's
own descriptors, as Foxglove's app decodes it)."""
import json
import math
import sys

from google.protobuf.json_format import MessageToDict
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


def number(text):
    # A number too large for a double (1e999 from a malformed payload) stays text: the output
    # must be JSON, which has no Infinity.
    x = float(text)
    return x if math.isfinite(x) else text


def main(path, topics):
    with open(path, "rb") as f:
        reader = make_reader(f)
        protobuf = DecoderFactory()
        summary = reader.get_summary()
        counts = {c.topic: summary.statistics.channel_message_counts.get(i, 0) for i, c in summary.channels.items()}
        schemas = sorted({s.name for s in summary.schemas.values()})
        encodings = {s.name: s.encoding for s in summary.schemas.values()}
        messages = []
        for schema, channel, message in reader.iter_messages(topics=topics or None):
            if channel.message_encoding == "json":
                data = json.loads(message.data, parse_float=number)
            elif channel.message_encoding == "protobuf":
                decoded = protobuf.decoder_for("protobuf", schema)(message.data)
                data = MessageToDict(decoded, preserving_proto_field_name=True)
            else:
                data = None
            messages.append({"topic": channel.topic, "log_time": message.log_time, "data": data})
    json.dump({"counts": counts, "schemas": schemas, "encodings": encodings, "messages": messages}, sys.stdout)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2:])
