// The sender: only changed fields, compared after quantisation; at most one message per
// interval with the latest values; a reconnect resends the whole target.
import assert from "node:assert/strict";
import { test } from "node:test";

import { Sender } from "../app/sender.js";

function rig() {
  let t = 0;
  const timers = [];
  const sent = [];
  const s = new Sender((m) => (sent.push(m), true), {
    intervalMs: 33, now: () => t, later: (fn, ms) => timers.push([t + ms, fn]),
  });
  const advance = (ms) => {
    t += ms;
    for (const [at, fn] of timers.splice(0)) {
      if (at <= t) fn();
      else timers.push([at, fn]);
    }
  };
  return { s, sent, advance };
}

test("only changed fields are sent, after quantisation", () => {
  const { s, sent, advance } = rig();
  s.set(0, { expressions: [[4, 1]], gaze: [0, 0] });
  assert.deepStrictEqual(sent.at(-1).fields, { expressions: [[4, 1]], gaze: [0, 0] });
  advance(40);
  s.set(0, { gaze: [0.001, 0] });
  advance(40);
  assert.equal(sent.length, 1, "a change within one quantum sends nothing");
  s.set(0, { gaze: [0.5, 0] });
  advance(40);
  assert.deepStrictEqual(Object.keys(sent.at(-1).fields), ["gaze"]);
});

test("a burst sends at most once per interval and ends with the latest values", () => {
  const { s, sent, advance } = rig();
  for (let i = 0; i <= 10; i++) {
    s.set(1, { head: [i * 3, 0, 0] });
    advance(5);
  }
  advance(100);
  assert.ok(sent.length <= 3, `${sent.length} messages for 55 ms`);
  assert.deepStrictEqual(sent.at(-1).fields.head, [30, 0, 0]);
});

test("resend after a reconnect sends the whole target", () => {
  const { s, sent, advance } = rig();
  s.set(2, { expressions: [[2, 0.5]], eyes: [0, 0] });
  advance(50);
  s.resend();
  advance(50);
  assert.deepStrictEqual(Object.keys(sent.at(-1).fields).sort(), ["expressions", "eyes"]);
});

test("rebase moves the target to a new slot after a reconnect", () => {
  const { s, sent, advance } = rig();
  s.set(5, { expressions: [[4, 1]] });
  advance(50);
  s.rebase(2);
  advance(50);
  assert.equal(sent.at(-1).slot, 2);
  assert.deepStrictEqual(sent.at(-1).fields, { expressions: [[4, 1]] });
  assert.deepStrictEqual([...s.desired.keys()], [2]);
});
