// A Foxglove WebSocket client for emslev's tests and benchmarks, built on clients none of us
// wrote: @foxglove/ws-protocol's FoxgloveClient (the protocol), @foxglove/rosmsg (the ros2msg
// schema parser) and @foxglove/rosmsg2-serialization (the CDR decoder), over the `ws` package.
//
//   node client.mjs URL --out FILE [--topics T1,T2] [--timeout-s S]
//        [--stall-after N]      stop reading the socket after N messages (a stuck client)
//        [--play SPEED]         send Play at SPEED once subscribed (replay serve)
//        [--seek-ns T]          after the first Ended, seek to T and play to the end again
//        [--quiet]              write no message lines (count them only; benchmarks)
//
// Writes one JSON line per event to FILE: advertise, message (decoded; 64-bit integers as
// strings), time, state (PlaybackState, binary opcode 5, parsed here: the npm client predates
// it), stalled, close.
// (FoxgloveClient.SUPPORTED_SUBPROTOCOL is not offered: see connect().) Exits 0 when the server closes the connection or after --timeout-s.
import fs from "node:fs";
import WebSocket from "ws";
import wsProtocol from "@foxglove/ws-protocol";
import rosmsg from "@foxglove/rosmsg";
import rosmsg2 from "@foxglove/rosmsg2-serialization";

const { FoxgloveClient } = wsProtocol;
const { parse } = rosmsg;
const { MessageReader } = rosmsg2;

const args = process.argv.slice(2);
const url = args[0];
const opt = (name, dflt) => {
  const i = args.indexOf(name);
  return i < 0 ? dflt : args[i + 1];
};
const out = fs.openSync(opt("--out", "/dev/stdout"), "w");
const topics = opt("--topics", null)?.split(",");
const timeoutS = Number(opt("--timeout-s", "60"));
const stallAfter = Number(opt("--stall-after", "0"));
const play = opt("--play", null);
const seekNs = opt("--seek-ns", null);
const quiet = args.includes("--quiet");

const line = (o) =>
  fs.writeSync(out, JSON.stringify(o, (_k, v) => (typeof v === "bigint" ? v.toString() : v)) + "\n");

const deadline = Date.now() + timeoutS * 1000;
setTimeout(() => {
  line({ kind: "timeout" });
  process.exit(0);
}, timeoutS * 1000).unref();
// Keep the process alive while connected.
const keepalive = setInterval(() => {}, 1000);

// PlaybackControlRequest (client binary opcode 3): command, speed, seek.
function playbackRequest(ws, command, speed, seek, id) {
  const idb = Buffer.from(id, "utf8");
  const b = Buffer.alloc(1 + 1 + 4 + 1 + 8 + 4 + idb.length);
  let o = 0;
  b.writeUInt8(3, o); o += 1;
  b.writeUInt8(command, o); o += 1; // 0 play, 1 pause
  b.writeFloatLE(speed, o); o += 4;
  b.writeUInt8(seek === null ? 0 : 1, o); o += 1;
  b.writeBigUInt64LE(seek === null ? 0n : BigInt(seek), o); o += 8;
  b.writeUInt32LE(idb.length, o); o += 4;
  idb.copy(b, o);
  ws.send(b);
}

function connect() {
  // The SDK's server (foxglove 0.30) names the protocol foxglove.sdk.v1: the same messages
  // as the npm client's foxglove.websocket.v1, which it does not accept by that name.
  const ws = new WebSocket(url, ["foxglove.sdk.v1"]);
  let opened = false;
  ws.on("error", (e) => {
    if (!opened) {
      if (Date.now() > deadline) {
        line({ kind: "error", error: String(e) });
        process.exit(2);
      }
      setTimeout(connect, 100);
    }
  });
  ws.on("open", () => {
    opened = true;
    start(ws);
  });
}

function start(ws) {
  const client = new FoxgloveClient({ ws });
  const subs = new Map();
  let count = 0;
  let stalled = false;
  let seeked = false;
  client.on("error", (e) => {
    // The npm client does not know opcode 5 (PlaybackState): parsed below instead.
    if (!String(e).includes("binary message: 5")) line({ kind: "error", error: String(e) });
  });
  client.on("serverInfo", (i) => line({ kind: "serverInfo", name: i.name, capabilities: i.capabilities }));
  client.on("advertise", (channels) => {
    for (const c of channels) {
      line({ kind: "advertise", topic: c.topic, schemaName: c.schemaName, encoding: c.encoding, schemaEncoding: c.schemaEncoding });
      if (topics && !topics.includes(c.topic)) continue;
      const reader = new MessageReader(parse(c.schema, { ros2: true }));
      subs.set(client.subscribe(c.id), { topic: c.topic, reader });
    }
    if (play !== null) playbackRequest(ws, 0, Number(play), null, "play-1");
  });
  client.on("message", ({ subscriptionId, timestamp, data }) => {
    const s = subs.get(subscriptionId);
    if (!s || stalled) return;
    count += 1;
    if (!quiet) line({ kind: "message", topic: s.topic, t: timestamp, msg: s.reader.readMessage(data) });
    if (stallAfter > 0 && count >= stallAfter) {
      stalled = true;
      ws._socket.pause(); // no more reads: the server's queue for us fills
      line({ kind: "stalled", after: count });
    }
  });
  client.on("time", ({ timestamp }) => {
    if (!quiet) line({ kind: "time", t: timestamp });
  });
  ws.on("message", (data, isBinary) => {
    // FoxgloveClient sets binaryType "arraybuffer": every listener gets an ArrayBuffer.
    const b = Buffer.from(data);
    if (!isBinary || b.length < 19 || b[0] !== 5) return;
    const n = b.readUInt32LE(15);
    const st = {
      kind: "state",
      status: b.readUInt8(1),
      t: b.readBigUInt64LE(2),
      speed: b.readFloatLE(10),
      did_seek: b.readUInt8(14) !== 0,
      request_id: b.subarray(19, 19 + n).toString("utf8"),
    };
    line(st);
    // Ended: seek once if asked, else close.
    if (st.status === 3) {
      if (seekNs !== null && !seeked) {
        seeked = true;
        playbackRequest(ws, 0, Number(play ?? "1"), seekNs, "seek-1");
      } else if (play !== null) {
        client.close();
      }
    }
  });
  client.on("close", () => {
    line({ kind: "close", messages: count });
    clearInterval(keepalive);
    process.exit(0);
  });
}

connect();
