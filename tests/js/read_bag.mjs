// Decode a rosbag2 MCAP file with Foxglove's own readers, independently of footprobe's Python: @mcap/core reads
// the file (its index, chunks, schemas), @foxglove/rosmsg parses each channel's ros2msg schema and
// @foxglove/rosmsg2-serialization decodes the CDR. Prints JSON: the message count per topic and the first message
// of each topic (byte arrays as their length), so the test compares them with what the exporter wrote.
import { open } from "node:fs/promises";
import { McapIndexedReader } from "@mcap/core";
import { parse } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";
import { decompress } from "fzstd";

const path = process.argv[2];
const handle = await open(path, "r");
const readable = {
  size: async () => BigInt((await handle.stat()).size),
  read: async (offset, length) => {
    const buf = new Uint8Array(Number(length));
    await handle.read(buf, 0, Number(length), Number(offset));
    return buf;
  },
};
const reader = await McapIndexedReader.Initialize({
  readable,
  decompressHandlers: { zstd: (data, size) => decompress(data, new Uint8Array(Number(size))) },
});
const readers = new Map();
for (const [id, channel] of reader.channelsById) {
  const schema = reader.schemasById.get(channel.schemaId);
  if (schema.encoding !== "ros2msg" || channel.messageEncoding !== "cdr") {
    throw new Error(`${channel.topic}: ${schema.encoding}/${channel.messageEncoding} is not ros2msg/cdr`);
  }
  const text = new TextDecoder().decode(schema.data);
  readers.set(id, new MessageReader(parse(text, { ros2: true })));
}
const counts = {};
const first = {};
const compact = (_, v) => (ArrayBuffer.isView(v) && v.length > 16 ? { bytes: v.length } :
  ArrayBuffer.isView(v) ? Array.from(v) : typeof v === "bigint" ? Number(v) : v);
for await (const message of reader.readMessages()) {
  const channel = reader.channelsById.get(message.channelId);
  const decoded = readers.get(message.channelId).readMessage(message.data);
  counts[channel.topic] = (counts[channel.topic] ?? 0) + 1;
  if (!(channel.topic in first)) first[channel.topic] = JSON.parse(JSON.stringify(decoded, compact));
}
await handle.close();
console.log(JSON.stringify({ counts, first }));
