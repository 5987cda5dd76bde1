#!/usr/bin/env node
// The reference Foxglove client against the view bridge (run by
// tests/graph/test_view_foxglove_js.py): @foxglove/ws-protocol's FoxgloveClient over the `ws`
// package's WebSocket, offering exactly the subprotocols given. It subscribes to every channel
// as it is advertised, decodes every message with @foxglove/rosmsg2-serialization from the
// advertised schema (parsed by @foxglove/rosmsg, ros2), waits --settle-s after the first
// subscription, counts for --window-s, prints one JSON object per line and exits.
//
//   node foxglove_check.js --url ws://127.0.0.1:8765 --subprotocol foxglove.websocket.v1 \
//     [--settle-s 3] [--window-s 10] [--timeout-s 90] [--stamp-topic T]... [--need-topic T]...
//
// After the window it goes on reading (until --timeout-s) while a --need-topic has had no
// message yet (a slow stream, the camera on a loaded machine), so that each is decoded once.
//
// Lines: {"event":"open","protocol"}, {"event":"serverInfo",...}, {"event":"channel",...} per
// advertised channel, {"event":"window","start_ms"}, then {"event":"summary","topics":{...}};
// {"event":"error","message"} and exit code 2 on a failure (no summary).
"use strict";

const { FoxgloveClient } = require("@foxglove/ws-protocol");
const { parse } = require("@foxglove/rosmsg");
const { MessageReader } = require("@foxglove/rosmsg2-serialization");
const WebSocket = require("ws");

function options(argv) {
  const out = { subprotocol: [], settleS: 3, windowS: 10, timeoutS: 90, stampTopic: [],
    needTopic: [] };
  for (let i = 2; i < argv.length; i += 2) {
    const [key, value] = [argv[i], argv[i + 1]];
    if (value === undefined) throw new Error(`${key} needs a value`);
    if (key === "--url") out.url = value;
    else if (key === "--subprotocol") out.subprotocol.push(value);
    else if (key === "--settle-s") out.settleS = Number(value);
    else if (key === "--window-s") out.windowS = Number(value);
    else if (key === "--timeout-s") out.timeoutS = Number(value);
    else if (key === "--stamp-topic") out.stampTopic.push(value);
    else if (key === "--need-topic") out.needTopic.push(value);
    else throw new Error(`unknown option ${key}`);
  }
  if (!out.url || out.subprotocol.length === 0) throw new Error("--url and --subprotocol needed");
  return out;
}

function emit(line) {
  process.stdout.write(JSON.stringify(line) + "\n");
}

// Counts the numbers in a decoded message that are not finite (typed arrays are raw bytes or
// samples: their elements are checked too, they are cheap to walk).
function nonFinite(value) {
  if (typeof value === "number") return Number.isFinite(value) ? 0 : 1;
  if (value === null || typeof value !== "object") return 0;
  if (ArrayBuffer.isView(value)) {
    if (value instanceof Float32Array || value instanceof Float64Array) {
      let n = 0;
      for (const x of value) if (!Number.isFinite(x)) n += 1;
      return n;
    }
    return 0;
  }
  let n = 0;
  for (const key of Object.keys(value)) n += nonFinite(value[key]);
  return n;
}

function main() {
  const opts = options(process.argv);
  const ws = new WebSocket(opts.url, opts.subprotocol, { handshakeTimeout: 20000 });
  const client = new FoxgloveClient({ ws });
  const subscriptions = new Map(); // subscription id -> {topic, reader}
  const stats = {}; // topic -> counters
  const stampTopics = new Set(opts.stampTopic);
  let windowStart = null;
  let windowEnd = null;
  let settled = null;
  let finished = false;

  const fail = (message) => {
    if (finished) return;
    finished = true;
    clearTimeout(timer);
    emit({ event: "error", message: String(message) });
    ws.terminate();
    process.exitCode = 2;
  };
  const timer = setTimeout(() => {
    const missing = opts.needTopic.filter((t) => !stats[t] || stats[t].decoded === 0);
    fail(`no summary within ${opts.timeoutS} s (no message yet on: ${missing.join(", ")})`);
  }, opts.timeoutS * 1000);

  const waitForNeeded = () => {
    if (finished) return;
    const missing = opts.needTopic.filter((t) => !stats[t] || stats[t].decoded === 0);
    if (missing.length > 0) {
      setTimeout(waitForNeeded, 100); // bounded by the --timeout-s timer
      return;
    }
    finish();
  };
  const finish = () => {
    finished = true;
    clearTimeout(timer);
    for (const s of Object.values(stats)) {
      s.window_rate_hz = s.window_count / opts.windowS;
      if (s.window_stamps.length > 1) {
        const first = s.window_stamps[0];
        const last = s.window_stamps[s.window_stamps.length - 1];
        s.window_stamp_first_s = first;
        s.window_stamp_last_s = last;
        s.window_stamp_rate_hz = (s.window_stamps.length - 1) / (last - first);
      }
      delete s.window_stamps;
      if (s.window_force_x.length > 0) {
        const sorted = Float64Array.from(s.window_force_x).sort();
        const at = (q) => sorted[Math.min(sorted.length - 1, Math.floor(q * sorted.length))];
        s.window_force_x_quantiles = { p01: at(0.01), p50: at(0.5), p99: at(0.99) };
      }
      delete s.window_force_x;
    }
    emit({ event: "summary", window_s: opts.windowS,
      waited_after_window_s: (Date.now() - windowEnd) / 1000, topics: stats });
    client.close();
  };

  client.on("open", () => emit({ event: "open", protocol: ws.protocol }));
  client.on("error", (error) => fail(error && error.message ? error.message : error));
  client.on("close", (event) => {
    if (!finished) fail(`connection closed before the summary (code ${event.code})`);
  });
  client.on("serverInfo", (info) => emit({ event: "serverInfo", name: info.name,
    capabilities: info.capabilities, supportedEncodings: info.supportedEncodings }));
  client.on("advertise", (advertised) => {
    for (const channel of advertised) {
      const line = { event: "channel", topic: channel.topic, encoding: channel.encoding,
        schemaName: channel.schemaName, schemaEncoding: channel.schemaEncoding };
      stats[channel.topic] = stats[channel.topic] || { count: 0, window_count: 0,
        decoded: 0, decode_errors: 0, first_error: null, non_finite: 0, window_stamps: [],
        force_x_min: null, force_x_max: null, window_force_x: [], bytes: 0 };
      try {
        const reader = new MessageReader(parse(channel.schema, { ros2: true }));
        subscriptions.set(client.subscribe(channel.id), { topic: channel.topic, reader });
        line.subscribed = true;
      } catch (error) {
        line.subscribed = false;
        line.schema_error = String(error && error.message ? error.message : error);
      }
      emit(line);
      if (settled === null && line.subscribed) {
        settled = setTimeout(() => {
          windowStart = Date.now();
          windowEnd = windowStart + opts.windowS * 1000;
          emit({ event: "window", start_ms: windowStart });
          setTimeout(waitForNeeded, opts.windowS * 1000);
        }, opts.settleS * 1000);
      }
    }
  });
  client.on("message", ({ subscriptionId, data }) => {
    if (finished) return;
    const subscription = subscriptions.get(subscriptionId);
    if (subscription === undefined) return;
    const { topic, reader } = subscription;
    const s = stats[topic];
    s.count += 1;
    s.bytes += data.byteLength;
    const now = Date.now();
    const inWindow = windowStart !== null && now >= windowStart && now < windowEnd;
    if (inWindow) s.window_count += 1;
    let message;
    try {
      message = reader.readMessage(data);
      s.decoded += 1;
    } catch (error) {
      s.decode_errors += 1;
      if (s.first_error === null) s.first_error = String(error && error.message ? error.message
        : error);
      return;
    }
    s.non_finite += nonFinite(message);
    if (message.wrench && message.wrench.force) {
      const fx = message.wrench.force.x;
      s.force_x_min = s.force_x_min === null ? fx : Math.min(s.force_x_min, fx);
      s.force_x_max = s.force_x_max === null ? fx : Math.max(s.force_x_max, fx);
      if (inWindow) s.window_force_x.push(fx);
    }
    if (inWindow && stampTopics.has(topic) && message.header && message.header.stamp) {
      s.window_stamps.push(message.header.stamp.sec + message.header.stamp.nanosec * 1e-9);
    }
  });
}

try {
  main();
} catch (error) {
  emit({ event: "error", message: String(error && error.message ? error.message : error) });
  process.exitCode = 2;
}
