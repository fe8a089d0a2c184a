// Validate MCAP files with @mcap/core, independently of the Python mcap package.
//
// usage: node validate.mjs FILE...
// For each file: open it with the indexed reader (needs a valid summary and
// footer), read every message with CRC checks, read the metadata, then read
// the whole file again with the streaming reader (CRCs checked). Prints one
// JSON document per file on stdout; exits 1 on the first error.
import { open, readFile } from "node:fs/promises";
import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import { FileHandleReadable } from "@mcap/nodejs";
import { loadDecompressHandlers } from "@mcap/support";

const decompressHandlers = await loadDecompressHandlers();

async function indexed(path) {
  const handle = await open(path, "r");
  try {
    const reader = await McapIndexedReader.Initialize({ readable: new FileHandleReadable(handle), decompressHandlers });
    const byTopic = {};
    let messages = 0;
    let jsonErrors = 0;
    let previous = -1n;
    let outOfOrder = 0;
    for await (const msg of reader.readMessages({ validateCrcs: true })) {
      const channel = reader.channelsById.get(msg.channelId);
      byTopic[channel.topic] = (byTopic[channel.topic] ?? 0) + 1;
      messages += 1;
      if (msg.logTime < previous) outOfOrder += 1;
      previous = msg.logTime;
      if (channel.messageEncoding === "json") {
        try {
          JSON.parse(new TextDecoder("utf-8", { fatal: true }).decode(msg.data));
        } catch {
          jsonErrors += 1;
        }
      }
    }
    const metadata = [];
    for await (const m of reader.readMetadata()) metadata.push(m.name);
    const schemas = [...reader.schemasById.values()].map((s) => ({ id: s.id, name: s.name, encoding: s.encoding }));
    const channels = [...reader.channelsById.values()].map((c) => ({
      topic: c.topic,
      messageEncoding: c.messageEncoding,
      schemaName: c.schemaId === 0 ? null : reader.schemasById.get(c.schemaId)?.name,
    }));
    return {
      messages,
      byTopic,
      jsonErrors,
      outOfOrder,
      schemas,
      channels,
      metadata,
      chunks: reader.chunkIndexes.length,
      statisticsMessageCount: reader.statistics ? Number(reader.statistics.messageCount) : null,
    };
  } finally {
    await handle.close();
  }
}

async function streamed(path) {
  const reader = new McapStreamReader({ decompressHandlers, validateCrcs: true });
  reader.append(await readFile(path));
  let messages = 0;
  let records = 0;
  let footer = false;
  for (let rec; (rec = reader.nextRecord()); ) {
    records += 1;
    if (rec.type === "Message") messages += 1;
    if (rec.type === "Footer") footer = true;
  }
  return { messages, records, footer, done: reader.done() };
}

for (const path of process.argv.slice(2)) {
  const result = { file: path, indexed: await indexed(path), stream: await streamed(path) };
  process.stdout.write(JSON.stringify(result) + "\n");
}
