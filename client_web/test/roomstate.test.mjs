// The client's room model: snapshot then frames in sequence; a gap asks for exactly one
// snapshot and applies nothing until it comes; leaves, joins, updates in that order;
// expressions replace the whole vector while other fields persist. And the link parser,
// the close-code texts and the bandwidth meter.
import assert from "node:assert/strict";
import { test } from "node:test";

import { decode, encode } from "../codec.js";
import { parseLink, formatLink, usable } from "../app/link.js";
import { closeMeaning, TEXT, tokenErrorText } from "../app/messages.js";
import { DEFAULT_FIELDS, RoomState } from "../app/roomstate.js";
import { Meter, wsOverhead } from "../app/stats.js";

const snap = {
  type: "snapshot", epoch: 3, seq: 10,
  members: [{ slot: 0, avatar_id: "alice" }, { slot: 2, avatar_id: "bob" }],
  entries: [{ slot: 2, fields: { ...DEFAULT_FIELDS, expressions: [[4, 1]], eyes: [1, 1] } }],
};
const frame = (seq, extra = {}) => ({ type: "room_frame", epoch: 3, seq, updates: [], joins: [], leaves: [], ...extra });

test("frames before the snapshot are ignored; the snapshot sets every member", () => {
  const r = new RoomState();
  assert.deepStrictEqual(r.onMessage(frame(5)).updated, []);
  const out = r.onMessage(snap);
  assert.ok(out.reset);
  assert.deepStrictEqual(out.joined, [0, 2]);
  assert.deepStrictEqual(r.members.get(0).fields, DEFAULT_FIELDS);
  assert.deepStrictEqual(r.members.get(2).fields.expressions, [[4, 1]]);
});

test("in-sequence frames apply leaves, joins, then updates; fields persist", () => {
  const r = new RoomState();
  r.onMessage(snap);
  let out = r.onMessage(frame(11, { updates: [{ slot: 2, fields: { gaze: [0.5, 0] } }] }));
  assert.deepStrictEqual(out.updated, [2]);
  const f = r.members.get(2).fields;
  assert.deepStrictEqual(f.gaze, [0.5, 0]);
  assert.deepStrictEqual(f.expressions, [[4, 1]], "untouched fields persist");
  out = r.onMessage(frame(12, { updates: [{ slot: 2, fields: { expressions: [] } }] }));
  assert.deepStrictEqual(r.members.get(2).fields.expressions, [], "expressions replace the vector");
  out = r.onMessage(frame(13, {
    leaves: [0], joins: [{ slot: 0, avatar_id: "carol" }],
    updates: [{ slot: 0, fields: { head: [10, 0, 0] } }],
  }));
  assert.deepStrictEqual([out.left, out.joined, out.updated], [[0], [0], [0]]);
  assert.equal(r.members.get(0).avatarId, "carol");
  assert.deepStrictEqual(r.members.get(0).fields.head, [10, 0, 0]);
});

test("a gap or an epoch change asks for one snapshot and applies nothing until it", () => {
  const r = new RoomState();
  r.onMessage(snap);
  assert.ok(r.onMessage(frame(12)).requestSnapshot, "seq 12 after 10 is a gap");
  const later = r.onMessage(frame(13, { updates: [{ slot: 2, fields: { gaze: [1, 1] } }] }));
  assert.ok(!later.requestSnapshot, "only one request");
  assert.deepStrictEqual(r.members.get(2).fields.gaze, [0, 0]);
  r.onMessage({ ...snap, seq: 20 });
  assert.ok(!r.onMessage(frame(21)).requestSnapshot);
  assert.ok(r.onMessage({ ...frame(22), epoch: 4 }).requestSnapshot, "epoch change");
});

test("seq wraps from 65535 to 0", () => {
  const r = new RoomState();
  r.onMessage({ ...snap, seq: 65535 });
  assert.ok(!r.onMessage(frame(0)).requestSnapshot);
});

test("links parse both forms and survive junk", () => {
  assert.deepStrictEqual(parseLink("http://h/#room=r1&invite=a.b"), { room: "r1", invite: "a.b", token: null });
  assert.deepStrictEqual(parseLink("#room=r2&token=x"), { room: "r2", invite: null, token: "x" });
  assert.ok(!usable(parseLink("#nothing")));
  assert.ok(!usable(parseLink("#room=r3")));
  assert.deepStrictEqual(parseLink(formatLink({ room: "r 4", invite: "t=" })), { room: "r 4", invite: "t=", token: null });
});

test("close codes map to the texts people see", () => {
  assert.deepStrictEqual(closeMeaning(4001), { fatal: true, text: TEXT.badLink });
  assert.deepStrictEqual(closeMeaning(4002), { fatal: true, text: TEXT.expired });
  assert.deepStrictEqual(closeMeaning(4003), { fatal: true, text: TEXT.roomFull });
  assert.deepStrictEqual(closeMeaning(1006), { fatal: false, text: TEXT.lost });
  assert.deepStrictEqual(closeMeaning(1012), { fatal: false, text: TEXT.lost });
  assert.equal(tokenErrorText(403, "invite_expired"), TEXT.expired);
  assert.equal(tokenErrorText(403, "invite_bad_token"), TEXT.badLink);
  assert.equal(tokenErrorText(404, "not_found"), TEXT.unknownRoom);
});

test("the meter splits a frame's bytes by entry and they add up to the total", () => {
  const m = new Meter(1);
  const msg = frame(1, { updates: [
    { slot: 0, fields: { gaze: [0.5, 0.5] } },
    { slot: 1, fields: { gaze: [0.1, 0.2] } },
    { slot: 3, fields: { expressions: [[4, 1]], eyes: [1, 1] } },
  ] });
  const bytes = encode(msg);
  m.addMessage(1000, decode(bytes), bytes.length);
  const { total, bySlot } = m.rates(1000);
  assert.equal(total, bytes.length + wsOverhead(bytes.length));
  const sum = [...bySlot.values()].reduce((a, b) => a + b, 0);
  assert.ok(Math.abs(sum - total) < 1e-9);
  assert.ok(bySlot.get(3) > bySlot.get(1), "the bigger entry costs more");
  assert.equal(m.rates(2500).total, 0, "the window slides");
});
