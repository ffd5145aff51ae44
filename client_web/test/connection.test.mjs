// The websocket shell with a fake WebSocket: Hello first with the newest version, a step
// down on 4426, backoff retries on a drop, and no retry after a fatal close.
import assert from "node:assert/strict";
import { test } from "node:test";

import { TEXT } from "../app/messages.js";

class FakeSocket {
  static all = [];
  constructor(url) {
    this.url = url;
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
  close() {
    this.readyState = 3;
  }
  drop(code, reason = "") {
    this.readyState = 3;
    this.onclose?.({ code, reason });
  }
}
globalThis.WebSocket = FakeSocket;
FakeSocket.OPEN = 1;
const { Connection } = await import("../app/connection.js");

const tick = () => new Promise((ok) => setTimeout(ok, 0));

function make() {
  const statuses = [];
  const conn = new Connection({
    wsUrl: "ws://h/ws", getToken: async () => "tok", claims: () => [],
    onStatus: (s) => statuses.push(s),
  });
  return { conn, statuses };
}

test("hello first, then a step down to v1 when the server answers 4426", async () => {
  FakeSocket.all = [];
  const { conn } = make();
  conn.start();
  await tick();
  const first = JSON.parse(FakeSocket.all[0].sent[0]);
  assert.equal(first.type, "hello");
  assert.equal(first.version, 2);
  assert.equal(FakeSocket.all[0].url, "ws://h/ws?token=tok");
  FakeSocket.all[0].drop(4426, "version 2 not spoken");
  await tick();
  await tick();
  assert.equal(JSON.parse(FakeSocket.all[1].sent[0]).version, 1);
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
