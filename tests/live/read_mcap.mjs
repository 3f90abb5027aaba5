// Reads an MCAP file with Foxglove's own reader (@mcap/core; the lz4 and zstd decompressors of
// @mcap/support, the ones the Foxglove app loads), twice: indexed (footer, summary, chunk,
// metadata and attachment indexes: how the app opens a file) and streamed (every record front
// to back, CRCs validated). Prints one JSON line: per topic the message count, first and last
// log time and a SHA-256 of the payloads in order, for each way; chunk compressions; metadata
// and attachment names.
//
// usage: node read_mcap.mjs FILE
import { open, readFile } from "node:fs/promises";
import { createHash } from "node:crypto";
import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import { loadDecompressHandlers } from "@mcap/support";

const path = process.argv[2];
const decompressHandlers = await loadDecompressHandlers();

function tally(acc, topic, logTime, data) {
  const t = (acc[topic] ??= { count: 0, first_ns: null, last_ns: null, hash: createHash("sha256") });
  t.count += 1;
  if (t.first_ns === null) t.first_ns = logTime.toString();
  t.last_ns = logTime.toString();
  t.hash.update(data);
}
function done(acc) {
  for (const t of Object.values(acc)) t.hash = t.hash.digest("hex");
  return acc;
}

const fh = await open(path, "r");
const size = BigInt((await fh.stat()).size);
const readable = {
  size: async () => size,
  read: async (offset, length) => {
    const n = Number(length);
    const buf = Buffer.alloc(n);
    const { bytesRead } = await fh.read(buf, 0, n, Number(offset));
    if (bytesRead !== n) throw new Error(`short read at ${offset}: ${bytesRead} of ${n}`);
    return new Uint8Array(buf.buffer, buf.byteOffset, n);
  },
};
const reader = await McapIndexedReader.Initialize({ readable, decompressHandlers });
const indexed = {};
for await (const m of reader.readMessages()) {
  tally(indexed, reader.channelsById.get(m.channelId).topic, m.logTime, m.data);
}
const chunks = reader.chunkIndexes.map((c) => c.compression);
const metadata = [];
for await (const m of reader.readMetadata()) metadata.push(m.name);
const attachments = [];
for await (const a of reader.readAttachments()) attachments.push(a.name);
await fh.close();

const stream = new McapStreamReader({ decompressHandlers, validateCrcs: true });
stream.append(await readFile(path));
const topics = new Map();
const streamed = {};
let footer = false;
for (let r = stream.nextRecord(); r !== undefined; r = stream.nextRecord()) {
  if (r.type === "Channel") topics.set(r.id, r.topic);
  else if (r.type === "Message") tally(streamed, topics.get(r.channelId), r.logTime, r.data);
  else if (r.type === "Footer") footer = true;
}

console.log(
  JSON.stringify({
    indexed: done(indexed),
    streamed: done(streamed),
    chunks,
    metadata,
    attachments,
    footer,
    stream_done: stream.done(),
  }),
);
