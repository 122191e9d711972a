#!/usr/bin/env node
// Independent check of an MCAP log with Foxglove's TypeScript reader (@mcap/core).
//
// Usage: node verify.mjs PATH
//
// Reads the file twice — once with the stream reader (every record in order, chunk CRCs checked)
// and once with the indexed reader (summary, chunk and message indexes; chunk CRCs checked) — and
// prints {"channels": {topic: count}, "messages": N, ...} as JSON on stdout. Exit status 0 when both
// readings agree with each other and with the summary statistics, 1 otherwise (reason on stderr).
import { open, readFile } from "node:fs/promises";
import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import { loadDecompressHandlers } from "@mcap/support";

/** A random-access readable over a Node file handle (the IReadable interface of @mcap/core). */
function fileReadable(handle) {
  return {
    async size() {
      return BigInt((await handle.stat()).size);
    },
    async read(offset, length) {
      const buffer = new Uint8Array(Number(length));
      const { bytesRead } = await handle.read(buffer, 0, buffer.length, Number(offset));
      if (bytesRead !== buffer.length) throw new Error(`short read at ${offset}`);
      return buffer;
    },
  };
}

/** Count messages per topic with the stream reader; fails unless the file ends with a valid footer. */
function streamCounts(bytes, decompressHandlers) {
  const reader = new McapStreamReader({ decompressHandlers, validateCrcs: true });
  reader.append(bytes);
  const topics = new Map();
  const counts = {};
  for (let record; (record = reader.nextRecord()); ) {
    if (record.type === "Channel") topics.set(record.id, record.topic);
    if (record.type === "Message") {
      const topic = topics.get(record.channelId);
      if (topic === undefined) throw new Error(`message on unknown channel ${record.channelId}`);
      counts[topic] = (counts[topic] ?? 0) + 1;
    }
  }
  if (!reader.done()) throw new Error("stream reader: file does not end with a complete footer");
  return counts;
}

/** Count messages per topic with the indexed reader (summary and indexes). */
async function indexedCounts(path, decompressHandlers) {
  const handle = await open(path, "r");
  try {
    const reader = await McapIndexedReader.Initialize({ readable: fileReadable(handle), decompressHandlers });
    const counts = {};
    for await (const message of reader.readMessages({ validateCrcs: true })) {
      const topic = reader.channelsById.get(message.channelId).topic;
      counts[topic] = (counts[topic] ?? 0) + 1;
    }
    const statistics = reader.statistics;
    const schemas = {};
    for (const channel of reader.channelsById.values()) {
      const schema = reader.schemasById.get(channel.schemaId);
      schemas[channel.topic] = {
        messageEncoding: channel.messageEncoding,
        schemaName: schema?.name ?? "",
        schemaEncoding: schema?.encoding ?? "",
      };
    }
    const metadata = [];
    for await (const record of reader.readMetadata()) metadata.push(record.name);
    return { counts, statistics, schemas, metadata };
  } finally {
    await handle.close();
  }
}

function sameCounts(a, b) {
  const keys = new Set([...Object.keys(a), ...Object.keys(b)]);
  return [...keys].every((k) => a[k] === b[k]);
}

async function main(path) {
  const decompressHandlers = await loadDecompressHandlers();
  const fromStream = streamCounts(await readFile(path), decompressHandlers);
  const indexed = await indexedCounts(path, decompressHandlers);
  if (!sameCounts(fromStream, indexed.counts)) {
    throw new Error(`stream and indexed readers disagree: ${JSON.stringify({ fromStream, indexed: indexed.counts })}`);
  }
  const messages = Object.values(indexed.counts).reduce((n, c) => n + c, 0);
  if (indexed.statistics && Number(indexed.statistics.messageCount) !== messages) {
    throw new Error(`statistics say ${indexed.statistics.messageCount} messages, read ${messages}`);
  }
  process.stdout.write(
    JSON.stringify({ channels: indexed.counts, messages, schemas: indexed.schemas, metadata: indexed.metadata }) + "\n",
  );
}

const path = process.argv[2];
if (!path) {
  process.stderr.write("usage: node verify.mjs PATH\n");
  process.exit(2);
}
main(path).catch((error) => {
  process.stderr.write(`mcap-verify: ${path}: ${error.message}\n`);
  process.exit(1);
});
