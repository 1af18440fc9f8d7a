#!/usr/bin/env node
// An independent Foxglove WebSocket client for uwarm's live bridge (tests/test_live.py, bench):
// the published @foxglove/ws-protocol client, schemas parsed by @foxglove/rosmsg and CDR decoded by
// @foxglove/rosmsg2-serialization; protobuf channels (the SDK's own schemas, FrameTransforms) decoded
// by protobufjs from the FileDescriptorSet the server advertises; no uwarm code. Driven by JSON lines on stdin, it reports JSON
// lines on stdout, so the Python test judges what a Foxglove client sees:
//
//   node client.js ws://127.0.0.1:8765
//   LIVE_CA=cert.pem node client.js wss://127.0.0.1:8765   (TLS: the server's certificate checked against LIVE_CA)
//   stdin:  {"op":"subscribe","topics":["/joint_states"]}   or {"op":"subscribe","all":true,"print":false}
//           {"op":"getParameters","names":["/adrc_node.rho"],"id":"g1"}
//           {"op":"setParameters","parameters":[{"name":"/adrc_node.rho","value":1.1}],"id":"s1"}
//           {"op":"call","service":"/plant/arm","request":{},"callId":1}
//           {"op":"counts"}    {"op":"close"}
//   stdout: {"event":"serverInfo"|"advertise"|"services"|"message"|"time"|"parameterValues"|"status"|
//            "serviceCallResponse"|"serviceCallFailure"|"counts"|"error"|"close", ...}
"use strict";

const fs = require("node:fs");
const readline = require("node:readline");
const WebSocket = require("ws");
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const { parse } = require("@foxglove/rosmsg");
const { MessageReader } = require("@foxglove/rosmsg2-serialization");
const protobuf = require("protobufjs");
const { FileDescriptorSet } = require("protobufjs/ext/descriptor");

const url = process.argv[2];
if (!url) {
  process.stderr.write("usage: node client.js ws://HOST:PORT\n");
  process.exit(2);
}

// BigInt (int64, the server's timestamps) and typed arrays (float64[]) as JSON numbers and lists.
function plain(_key, value) {
  if (typeof value === "bigint") return Number(value);
  if (ArrayBuffer.isView(value) && !(value instanceof DataView)) return Array.from(value);
  return value;
}
function emit(event, body) {
  process.stdout.write(JSON.stringify({ event, ...body }, plain) + "\n");
}

// The Foxglove SDK's servers speak "foxglove.sdk.v1", the same protocol as ws-protocol's
// "foxglove.websocket.v1" under a new name (ros-foxglove-bridge 3.x did the same); the client checks
// neither, the handshake picks the one the server knows.
const SUBPROTOCOLS = ["foxglove.sdk.v1", FoxgloveClient.SUPPORTED_SUBPROTOCOL];
const tls = process.env.LIVE_CA ? { ca: fs.readFileSync(process.env.LIVE_CA) } : {};
const client = new FoxgloveClient({ ws: new WebSocket(url, SUBPROTOCOLS, tls) });
const channels = new Map(); // channel id -> {topic, reader}
const byTopic = new Map(); // topic -> channel id
const subs = new Map(); // subscription id -> channel id
const services = new Map(); // name -> service
const wanted = new Set();
let wantAll = false;
let printMessages = true;
const counts = {};
const textDecoder = new TextDecoder();

// foxglove-sdk 0.30.3 can drop a subscribe that arrives within moments of the channel's
// advertisement ("attempted to subscribe to unknown channel" in the server's log, and no data): a
// channel is subscribed once it has been advertised for SETTLE_MS.
const SETTLE_MS = 250;
function subscribeWanted() {
  const now = Date.now();
  let later = false;
  for (const [id, ch] of channels) {
    if (ch.subscribed || !(wantAll || wanted.has(ch.topic))) continue;
    if (now - ch.advertisedAt < SETTLE_MS) {
      later = true;
      continue;
    }
    ch.subscribed = true;
    subs.set(client.subscribe(id), id);
  }
  if (later) setTimeout(subscribeWanted, SETTLE_MS);
}

client.on("open", () => emit("open", {}));
client.on("error", (err) => emit("error", { message: String(err && err.message ? err.message : err) }));
client.on("close", () => {
  emit("counts", { counts });
  emit("close", {});
  process.exit(0);
});
client.on("serverInfo", (info) => emit("serverInfo", { name: info.name, capabilities: info.capabilities,
  supportedEncodings: info.supportedEncodings }));
client.on("status", (s) => emit("status", { level: s.level, message: s.message, id: s.id }));
client.on("time", (t) => emit("time", { timestamp: t.timestamp }));
// A channel's decoder: ros2msg schemas read CDR; protobuf ones (base64 FileDescriptorSet, as the protocol
// sends binary schemas) read protobuf, int64 as numbers and every field present.
function readerOf(ch) {
  if (ch.encoding === "cdr" && ch.schemaEncoding === "ros2msg") return new MessageReader(parse(ch.schema, { ros2: true }));
  if (ch.encoding === "protobuf" && ch.schemaEncoding === "protobuf") {
    const root = protobuf.Root.fromDescriptor(FileDescriptorSet.decode(Buffer.from(ch.schema, "base64")));
    const type = root.lookupType(ch.schemaName);
    return { readMessage: (bytes) => type.toObject(type.decode(bytes), { longs: Number, defaults: true }) };
  }
  throw new Error(`not cdr/ros2msg nor protobuf: ${ch.encoding}/${ch.schemaEncoding}`);
}

client.on("advertise", (list) => {
  const out = [];
  for (const ch of list) {
    let reader = null;
    let error = null;
    try {
      reader = readerOf(ch);
    } catch (err) {
      error = String(err.message || err);
    }
    channels.set(ch.id, { topic: ch.topic, reader, subscribed: false, advertisedAt: Date.now() });
    byTopic.set(ch.topic, ch.id);
    out.push({ id: ch.id, topic: ch.topic, encoding: ch.encoding, schemaName: ch.schemaName,
      schemaEncoding: ch.schemaEncoding, schema: ch.schema, error });
  }
  emit("advertise", { channels: out });
  subscribeWanted();
});
client.on("unadvertise", (ids) => {
  for (const id of ids) channels.delete(id);
  emit("unadvertise", { ids });
});
client.on("advertiseServices", (list) => {
  for (const s of list) services.set(s.name, s);
  emit("services", { services: list.map((s) => ({ name: s.name, type: s.type, id: s.id,
    request: s.request, response: s.response })) });
});
client.on("message", ({ subscriptionId, timestamp, data }) => {
  const ch = channels.get(subs.get(subscriptionId));
  if (!ch) return;
  counts[ch.topic] = (counts[ch.topic] || 0) + 1;
  if (!printMessages) return;
  let msg = null;
  let error = null;
  try {
    msg = ch.reader.readMessage(new Uint8Array(data.buffer, data.byteOffset, data.byteLength));
  } catch (err) {
    error = String(err.message || err);
  }
  emit("message", { topic: ch.topic, logTime: timestamp, msg, error });
});
client.on("parameterValues", (p) => emit("parameterValues", { id: p.id, parameters: p.parameters }));
client.on("serviceCallResponse", (r) => {
  const text = textDecoder.decode(new Uint8Array(r.data.buffer, r.data.byteOffset, r.data.byteLength));
  let response = null;
  try {
    response = JSON.parse(text);
  } catch {
    response = { raw: text };
  }
  emit("serviceCallResponse", { serviceId: r.serviceId, callId: r.callId, encoding: r.encoding, response });
});
client.on("serviceCallFailure", (f) => emit("serviceCallFailure", { serviceId: f.serviceId, callId: f.callId,
  message: f.message }));

const commands = readline.createInterface({ input: process.stdin });
commands.on("line", (line) => {
  if (!line.trim()) return;
  const cmd = JSON.parse(line);
  switch (cmd.op) {
    case "subscribe":
      for (const t of cmd.topics || []) wanted.add(t);
      wantAll = wantAll || Boolean(cmd.all);
      if (cmd.print === false) printMessages = false;
      subscribeWanted();
      break;
    case "getParameters":
      client.getParameters(cmd.names, cmd.id);
      break;
    case "setParameters":
      client.setParameters(cmd.parameters, cmd.id);
      break;
    case "call": {
      const service = services.get(cmd.service);
      if (!service) {
        emit("serviceCallFailure", { callId: cmd.callId, message: `no service ${cmd.service} advertised` });
        break;
      }
      const data = new TextEncoder().encode(JSON.stringify(cmd.request || {}));
      client.sendServiceCallRequest({ serviceId: service.id, callId: cmd.callId, encoding: "json", data });
      break;
    }
    case "counts":
      emit("counts", { counts });
      break;
    case "close":
      client.close();
      break;
    default:
      emit("error", { message: `unknown op ${cmd.op}` });
  }
});
commands.on("close", () => client.close());
