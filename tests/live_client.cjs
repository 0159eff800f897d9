// A viewer of `hemob simulate --live` made of Foxglove's own client library (the npm package
// @foxglove/ws-protocol over the `ws` package), for tests/test_live_clients.py, which installs
// both outside the repository and runs: node live_client.cjs URL N TOGETHER WAIT_MS TOTAL_MS
//
// It connects N times: TOGETHER connections at a time, each as soon as the port accepts
// (retrying while it refuses, up to TOTAL_MS in all), the next when one ends. Each connection subscribes at once to every channel advertised to it and
// waits for a message on /vehicle, at most WAIT_MS after subscribing to it (or TOTAL_MS if
// /vehicle is never advertised). It prints one JSON line a connection: whether /vehicle came,
// how long after the subscription (ms), the topics advertised (all, and in the connection's
// first advertisement), the messages received on each topic, the server's status messages (errors such as "Unknown
// channel ID") and the largest message's size (bytes).
"use strict";
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const { WebSocket } = require("ws");

const [url, nArg, togetherArg, waitArg, totalArg] = process.argv.slice(2);
const N = Number(nArg), TOGETHER = Number(togetherArg), WAIT_MS = Number(waitArg),
  TOTAL_MS = Number(totalArg);
const SUBPROTOCOL = "foxglove.sdk.v1";   // the Foxglove SDK's server's

function once() {
  return new Promise((resolve) => {
    const t0 = Date.now();
    const ws = new WebSocket(url, [SUBPROTOCOL]);
    const client = new FoxgloveClient({ ws });
    const topics = new Map();     // channel id -> topic
    const subs = new Map();       // subscription id -> topic
    const got = {};               // topic -> messages received
    const status = [];
    let first = null;
    let largest = 0, tSub = null, done = false, timer = null;
    const finish = (rec) => {
      if (done) return;
      done = true;
      clearTimeout(timer);
      clearTimeout(overall);
      try { client.close(); } catch (e) { /* closed already */ }
      resolve({ advertised: [...topics.values()].sort(), first, received: got, status,
                largest, ...rec });
    };
    const overall = setTimeout(() => finish({ ok: false, why: "no /vehicle advertised" }),
                               Math.max(1, TOTAL_MS - (t0 - START)));
    client.on("error", (e) => finish({ ok: false, why: `error: ${e && e.message}`, refused: !topics.size }));
    client.on("close", () => finish({ ok: false, why: "closed", refused: !topics.size }));
    client.on("status", (s) => status.push(s.message));
    client.on("advertise", (channels) => {
      if (first === null) first = channels.map((c) => c.topic).sort();
      for (const c of channels) {           // subscribe at once to everything advertised
        topics.set(c.id, c.topic);
        subs.set(client.subscribe(c.id), c.topic);
        if (c.topic === "/vehicle") {
          tSub = Date.now();
          timer = setTimeout(() => finish({ ok: false, why: `no /vehicle within ${WAIT_MS} ms` }), WAIT_MS);
        }
      }
    });
    client.on("message", ({ subscriptionId, data }) => {
      const topic = subs.get(subscriptionId);
      got[topic] = (got[topic] || 0) + 1;
      largest = Math.max(largest, data.byteLength);
      if (topic === "/vehicle") finish({ ok: true, ms: Date.now() - tSub });
    });
  });
}

const START = Date.now();

let next = 0;
async function worker() {
  while (next < N) {
    const i = next++;
    let rec;
    for (;;) {       // the port may not be open yet: retry a refused connection
      rec = await once();
      if (!rec.refused || Date.now() - START > TOTAL_MS) break;
      await new Promise((r) => setTimeout(r, 20));
    }
    delete rec.refused;
    process.stdout.write(JSON.stringify({ i, ...rec }) + "\n");
  }
}
for (let k = 0; k < Math.min(TOGETHER, N); k++) worker();
