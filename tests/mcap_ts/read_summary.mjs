// Independent MCAP reader for drogue's test suite.
// Reads a run file with the TypeScript @mcap/core (not the Python `mcap` package
// drogue writes with) and prints, as JSON: topics with schema names and message
// counts (counted by iterating the messages, not from the summary), the time
// range, metadata names and attachment names, and a sample of every topic's
// messages decoded (the first, the middle and the last, with their log times).
import { open } from "node:fs/promises";
import { McapIndexedReader } from "@mcap/core";
import { FileHandleReadable } from "@mcap/nodejs";
import { loadDecompressHandlers } from "@mcap/support";

const path = process.argv[2];
if (!path) {
  console.error("usage: node read_summary.mjs RUN.mcap");
  process.exit(2);
}
const handle = await open(path, "r");
try {
  const reader = await McapIndexedReader.Initialize({
    readable: new FileHandleReadable(handle),
    decompressHandlers: await loadDecompressHandlers(),
  });
  const topics = {};
  for (const channel of reader.channelsById.values()) {
    const schema = reader.schemasById.get(channel.schemaId);
    topics[channel.topic] = { schema: schema ? schema.name : "", count: 0, encoding: channel.messageEncoding };
  }
  let start = null;
  let end = null;
  const decoder = new TextDecoder();
  let jsonErrors = 0;
  const decoded = {};
  for await (const message of reader.readMessages()) {
    const channel = reader.channelsById.get(message.channelId);
    topics[channel.topic].count += 1;
    if (channel.messageEncoding === "json") {
      try {
        const value = JSON.parse(decoder.decode(message.data));
        (decoded[channel.topic] ??= []).push({ log_time_ns: message.logTime.toString(), value });
      } catch { jsonErrors += 1; }
    }
    if (start === null || message.logTime < start) start = message.logTime;
    if (end === null || message.logTime > end) end = message.logTime;
  }
  const samples = {};
  for (const [topic, list] of Object.entries(decoded)) {
    const picks = [...new Set([0, Math.floor(list.length / 2), list.length - 1])];
    samples[topic] = picks.map((index) => ({ index, ...list[index] }));
  }
  const metadata = [];
  for await (const record of reader.readMetadata()) metadata.push(record.name);
  const attachments = [];
  for await (const record of reader.readAttachments()) attachments.push(record.name);
  console.log(JSON.stringify({
    topics,
    start_ns: start === null ? null : start.toString(),
    end_ns: end === null ? null : end.toString(),
    metadata,
    attachments,
    json_errors: jsonErrors,
    samples,
  }));
} finally {
  await handle.close();
}
