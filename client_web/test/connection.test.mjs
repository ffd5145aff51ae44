// The websocket shell with a fake WebSocket: Hello first with the newest version (3), a
// step down on each 4426 (to 2, then 1), backoff retries on a drop, and no retry after a
// fatal close; a 1012 (draining node) retries at once.
import assert from "node:assert/strict";
import { test } from "node:test";

import { TEXT } from "../app/messages.js";

class FakeSocket {
  static all = [];
  constructor(url, protocols) {
    this.url = url;
    this.protocols = protocols;
    this.sent = [];
    this.readyState = 0;
    FakeSocket.all.push(this);
    queueMicrotask(() => {
      this.readyState = 1;
      this.onopen?.();
    });
  }
  send(x) {
    this.sent.push(x);
  }
  close(code, reason) {
    this.closed = { code, reason };
    this.readyState = 3;
  }
  drop(code, reason = "") {
    this.readyState = 3;
    this.onclose?.({ code, reason });
  }
}
globalThis.WebSocket = FakeSocket;
FakeSocket.OPEN = 1;
const { Connection, RESTART_SPREAD_S } = await import("../app/connection.js");

const tick = () => new Promise((ok) => setTimeout(ok, 0));

function make() {
  const statuses = [];
  const binary = [];
  const conn = new Connection({
    wsUrl: "ws://h/ws", getToken: async () => "tok", claims: () => [],
    onStatus: (s) => statuses.push(s), onBinary: (msg) => binary.push(msg),
  });
  return { conn, statuses, binary };
}

// SPEC.md 4.4's example: a RoomFrame of four delta entries (mask bit 7).
const DELTA_FRAME = Uint8Array.from(
  "84012d0000ac04ffff0f8104ffff0f8204ffff0f8304ffff0f".match(/../g), (h) => parseInt(h, 16));

test("hello first with v5, then a step down to v4, v3, v2 and v1 on each 4426", async () => {
  FakeSocket.all = [];
  const { conn } = make();
  conn.start();
  await tick();
  const first = JSON.parse(FakeSocket.all[0].sent[0]);
  assert.equal(first.type, "hello");
  assert.equal(first.version, 5);
  assert.equal(FakeSocket.all[0].url, "ws://h/ws", "no token in the URL (access logs)");
  assert.deepEqual(FakeSocket.all[0].protocols, ["mien", "mien.token.tok"]);
  for (const [i, older] of [[0, 4], [1, 3], [2, 2], [3, 1]]) {
    FakeSocket.all[i].drop(4426, `version ${older + 1} not spoken`);
    await tick();
    await tick();
    assert.equal(JSON.parse(FakeSocket.all[i + 1].sent[0]).version, older);
    assert.equal(conn.version, older, "binary messages use the version the Hello said");
  }
  conn.stop();
});

test("a fatal close stops with its message; a drop retries", async () => {
  FakeSocket.all = [];
  const { conn, statuses } = make();
  conn.start();
  await tick();
  FakeSocket.all[0].drop(4003, "room full");
  await tick();
  assert.deepStrictEqual(statuses.at(-1), { state: "failed", text: TEXT.roomFull, fatal: true });
  assert.equal(FakeSocket.all.length, 1);

  const b = make();
  b.conn.start();
  await tick();
  FakeSocket.all[1].drop(1006);
  assert.equal(b.statuses.at(-1).state, "waiting");
  assert.ok(b.conn.timer, "a retry is scheduled");
  b.conn.stop();
});

test("a v5 connection takes delta frames; a v2 one closes with 4400 on them", async () => {
  FakeSocket.all = [];
  const { conn, binary } = make();
  conn.start();
  await tick();
  FakeSocket.all[0].onmessage({ data: DELTA_FRAME.buffer.slice(0) });
  assert.deepStrictEqual(binary[0].updates[0], { slot: 0, delta: { eyes: [4, 0], gaze: [-1, -1], head: [-1, -1, -1] } });
  assert.equal(FakeSocket.all[0].closed, undefined);
  for (const i of [0, 1, 2]) {
    FakeSocket.all[i].drop(4426); // now speak v4, v3, then v2
    await tick();
    await tick();
  }
  const v2 = FakeSocket.all[3];
  assert.equal(JSON.parse(v2.sent[0]).version, 2);
  const quiet = console.error;
  console.error = () => {};
  try {
    v2.onmessage({ data: DELTA_FRAME.buffer.slice(0) });
  } finally {
    console.error = quiet;
  }
  assert.equal(v2.closed?.code, 4400, "delta entry outside a v3 RoomFrame");
  assert.equal(binary.length, 1);
  conn.stop();
});

test("only the first full roster opens a connection; a roster_update never does", async () => {
  FakeSocket.all = [];
  const controls = [];
  const statuses = [];
  const conn = new Connection({
    wsUrl: "ws://h/ws", getToken: async () => "tok", claims: () => [],
    onStatus: (s) => statuses.push(s), onControl: (msg) => controls.push(msg),
  });
  conn.start();
  await tick();
  const ws = FakeSocket.all[0];
  const upd = (left) => JSON.stringify({
    type: "roster_update", version: 3, room: "r", left,
    members: [{ slot: 5, avatar_id: "zoe", assets: {} }], expression_library: "e",
  });
  const opened = () => statuses.filter((s) => s.state === "open").length;
  ws.onmessage({ data: upd([]) }); // out of order (a server bug): handed on, opens nothing
  assert.equal(opened(), 0);
  ws.onmessage({ data: JSON.stringify({
    type: "roster", version: 3, room: "r", driven: [], expression_library: "e",
    members: [{ slot: 1, avatar_id: "amy", assets: {} }],
  }) });
  assert.deepStrictEqual(statuses.at(-1), { state: "open", text: TEXT.connected, fatal: false });
  ws.onmessage({ data: upd([1]) });
  assert.equal(opened(), 1, "an update after the first roster is no second join");
  assert.deepStrictEqual(controls.map((m) => m.type), ["roster_update", "roster", "roster_update"]);
  assert.deepStrictEqual(controls[2].left, [1]);
  assert.deepStrictEqual(controls[2].members, [{ slot: 5, avatar_id: "zoe", assets: {} }]);
  conn.stop();
});

test("a 1012 (a draining node) reconnects at once, not after the backoff, and is not fatal", async () => {
  FakeSocket.all = [];
  const { conn, statuses } = make();
  conn.start();
  await tick();
  FakeSocket.all[0].onmessage({ data: JSON.stringify({
    type: "roster", version: 4, room: "r", driven: [], expression_library: "e", members: [],
  }) });
  assert.equal(statuses.at(-1).state, "open");
  conn.attempt = 4; // as after several failed tries: the backoff would now wait 8 s
  const delays = [];
  const realSetTimeout = globalThis.setTimeout;
  globalThis.setTimeout = (fn, ms) => {
    delays.push(ms);
    return realSetTimeout(fn, 0);
  };
  try {
    FakeSocket.all[0].drop(1012, "server draining for a restart; reconnect");
  } finally {
    globalThis.setTimeout = realSetTimeout;
  }
  assert.deepStrictEqual(statuses.at(-1), { state: "waiting", text: TEXT.lost, fatal: false });
  assert.equal(delays.length, 1);
  assert.ok(delays[0] >= RESTART_SPREAD_S[0] * 1000 && delays[0] <= RESTART_SPREAD_S[1] * 1000, `${delays[0]} ms`);
  await tick();
  await tick();
  assert.equal(FakeSocket.all.length, 2, "it connected again");
  assert.equal(JSON.parse(FakeSocket.all[1].sent[0]).type, "hello");
  // and a plain drop still backs off from where it was (0.5 s doubling)
  FakeSocket.all[1].drop(1006);
  assert.ok(conn.attempt === 2);
  conn.stop();
});
