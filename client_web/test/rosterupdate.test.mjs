// v3's roster_update (SPEC.md 6): decoded as strictly as a Roster (members as a Roster's,
// `left` ascending slots none of which also joined), sized against the Roster limit,
// encoded with its keys in order; and merged by the room model into the held Roster
// (joined members' URLs in, left ones out, `driven` kept), presence left to the frames.
import assert from "node:assert/strict";
import { test } from "node:test";

import { decodeControl, encodeControl, MAX_CONTROL_SIZE, MAX_ROSTER_SIZE } from "../control.js";
import { CloseCode, LocalProtocolError, RemoteProtocolError } from "../errors.js";
import { DEFAULT_FIELDS, RoomState } from "../app/roomstate.js";

const ASSETS = (id) => ({ texture: `/assets/sha256-${id}-t`, masks: `/assets/sha256-${id}-m` });
const update = (extra = {}) => ({
  type: "roster_update", version: 3, room: "lobby",
  members: [{ slot: 7, avatar_id: "zoe", assets: ASSETS("zoe") }],
  left: [3], expression_library: "sha256-lib2", ...extra,
});
const json = (extra) => JSON.stringify(update(extra));

/** Throws a RemoteProtocolError (close 4400) whose message matches `re`. */
function rejects(text, re) {
  assert.throws(() => decodeControl(text),
    (e) => e instanceof RemoteProtocolError && e.code === CloseCode.PROTOCOL_ERROR && re.test(e.message),
    re.source);
}

test("roster_update round-trips with its keys in SPEC order", () => {
  const msg = update({ members: [
    { slot: 2, avatar_id: "ann", assets: ASSETS("ann") },
    { slot: 7, avatar_id: "zoe", assets: {} },
  ], left: [0, 3, 4095] });
  const text = encodeControl(msg);
  assert.deepStrictEqual(Object.keys(JSON.parse(text)),
    ["type", "version", "room", "members", "left", "expression_library"]);
  assert.deepStrictEqual(decodeControl(text), msg);
  const empty = update({ members: [], left: [] });
  assert.deepStrictEqual(decodeControl(encodeControl(empty)), empty, "nothing changed is valid");
  const extra = JSON.stringify({ ...update(), driven: [9], later: { x: 1 } });
  assert.deepStrictEqual(decodeControl(extra), update(), "unknown keys (even driven) are ignored");
});

test("roster_update decodes to the shape a roster does, less driven, plus left", () => {
  const roster = decodeControl(JSON.stringify({
    type: "roster", version: 3, room: "lobby", driven: [7],
    members: [{ slot: 7, avatar_id: "zoe", assets: ASSETS("zoe") }], expression_library: "sha256-lib2",
  }));
  const { driven: _, ...rest } = roster;
  assert.deepStrictEqual(decodeControl(json()), { ...rest, type: "roster_update", left: [3] });
});

test("bad roster_updates name the field", () => {
  rejects(json({ members: [{ slot: 7, avatar_id: "a", assets: {} }, { slot: 7, avatar_id: "b", assets: {} }] }),
    /^roster_update\.members\[1\]: slot 7 listed twice$/);
  rejects(json({ members: [{ slot: 4096, avatar_id: "a", assets: {} }] }),
    /^roster_update\.members\[0\]: field 'slot' must be an integer in 0\.\.4095$/);
  rejects(json({ members: [{ slot: 1, avatar_id: "a", assets: { t: 5 } }] }),
    /^roster_update\.members\[0\]: field 'assets' must map names to URL strings$/);
  rejects(json({ members: [{ slot: 1, avatar_id: "a b", assets: {} }] }),
    /^roster_update\.members\[0\]: field 'avatar_id' must be printable ASCII$/);
  rejects(json({ members: [{ slot: 1, assets: {} }] }),
    /^roster_update\.members\[0\]: missing field 'avatar_id'$/);
  rejects(json({ members: [3] }), /^roster_update\.members\[0\]: expected a JSON object$/);
  rejects(json({ left: [7] }), /^roster_update: left slot 7 is also in members$/);
  rejects(json({ left: [4, 3] }), /^roster_update: left slots not ascending: 3 after 4$/);
  rejects(json({ left: [3, 3] }), /^roster_update: left slots not ascending: 3 after 3$/);
  for (const bad of [-1, 4096, 1.5, "3", null]) {
    rejects(json({ left: [bad] }), new RegExp(
      `^roster_update: left slot ${JSON.stringify(bad).replace(/[.]/g, "\\.")} is not a slot$`));
  }
  rejects(json({ left: 3 }), /^roster_update: field 'left' must be a list of at most 4096 items$/);
  rejects(json({ members: {} }), /^roster_update: field 'members' must be a list/);
  for (const key of ["version", "room", "members", "left", "expression_library"]) {
    const { [key]: _, ...rest } = update();
    rejects(JSON.stringify(rest), new RegExp(`^roster_update: missing field '${key}'$`));
  }
  rejects(json({ version: 65536 }), /^roster_update: field 'version' must be an integer in 0\.\.65535$/);
  rejects(json({ room: "r".repeat(257) }), /^roster_update: field 'room' must be a string of at most 256/);
  assert.throws(() => encodeControl(update({ left: [7] })),
    (e) => e instanceof LocalProtocolError && /cannot encode roster_update: .*also in members/.test(e.message));
});

test("a roster_update may be as big as a Roster, and no bigger", () => {
  // Many joins with long asset URLs: well past the 64 KiB of other control messages.
  const members = [];
  for (let slot = 0; slot < 300; slot++) {
    members.push({ slot, avatar_id: `a${slot}`, assets: { texture: `/assets/${"x".repeat(400)}` } });
  }
  const big = encodeControl(update({ members, left: [] }));
  assert.ok(big.length > MAX_CONTROL_SIZE);
  assert.equal(decodeControl(big).members.length, 300);
  const tooBig = json({ pad: "x".repeat(MAX_ROSTER_SIZE) });
  assert.throws(() => decodeControl(tooBig),
    (e) => e instanceof RemoteProtocolError && e.code === CloseCode.MESSAGE_TOO_BIG &&
      e.message === `control message of ${tooBig.length} bytes exceeds ${MAX_ROSTER_SIZE}`);
  assert.throws(() => decodeControl(big, MAX_CONTROL_SIZE),
    (e) => e.code === CloseCode.MESSAGE_TOO_BIG, "the caller's limit still holds");
});

// A room model that holds a full Roster (alice at 0, us as bob at 2, carol at 3) and the
// Snapshot with their presence.
function held() {
  const r = new RoomState();
  r.reset();
  r.onRoster({
    type: "roster", version: 3, room: "lobby", driven: [2], expression_library: "sha256-lib1",
    members: [
      { slot: 0, avatar_id: "alice", assets: ASSETS("alice") },
      { slot: 2, avatar_id: "bob", assets: ASSETS("bob") },
      { slot: 3, avatar_id: "carol", assets: ASSETS("carol") },
    ],
  });
  r.onMessage({
    type: "snapshot", epoch: 1, seq: 5, entries: [],
    members: [{ slot: 0, avatar_id: "alice" }, { slot: 2, avatar_id: "bob" }, { slot: 3, avatar_id: "carol" }],
  });
  return r;
}

test("a roster_update merges into the held roster: joins' URLs in, left ones out, driven kept", () => {
  const r = held();
  const res = r.onRosterUpdate(decodeControl(json()));
  assert.deepStrictEqual(res, { joined: [7], left: [3] });
  assert.deepStrictEqual(r.assets.get("zoe"), ASSETS("zoe"), "as if it came in a full roster");
  assert.ok(!r.assets.has("carol"), "the left slot's URLs are dropped");
  assert.deepStrictEqual(r.assets.get("alice"), ASSETS("alice"), "the others are untouched");
  assert.deepStrictEqual([...r.roster], [[0, "alice"], [2, "bob"], [7, "zoe"]]);
  assert.deepStrictEqual([...r.driven], [2], "driven stays as the first roster said");
  assert.equal(r.library, "sha256-lib2");
  // Presence is the frames' business: carol is still seated, zoe not yet.
  assert.deepStrictEqual([...r.members.keys()], [0, 2, 3]);
  const out = r.onMessage({
    type: "room_frame", epoch: 1, seq: 6, leaves: [3], joins: [{ slot: 7, avatar_id: "zoe" }], updates: [],
  });
  assert.deepStrictEqual([out.left, out.joined], [[3], [7]]);
  assert.deepStrictEqual(r.members.get(7).fields, DEFAULT_FIELDS);
});

test("an avatar that moves slots or still holds another keeps its URLs; a taken-over slot drops its old one", () => {
  const r = held();
  // alice leaves 0 and comes back at 9 in the same update.
  r.onRosterUpdate(update({ members: [{ slot: 9, avatar_id: "alice", assets: ASSETS("alice2") }], left: [0] }));
  assert.deepStrictEqual(r.assets.get("alice"), ASSETS("alice2"), "replaced, not dropped");
  // dave takes over carol's slot 3 (a rejoined slot comes only in members).
  r.onRosterUpdate(update({ members: [{ slot: 3, avatar_id: "dave", assets: ASSETS("dave") }], left: [] }));
  assert.ok(!r.assets.has("carol"));
  assert.deepStrictEqual(r.roster.get(3), "dave");
  // A slot the roster never held may leave (nothing to drop).
  r.onRosterUpdate(update({ members: [], left: [100] }));
  assert.deepStrictEqual([...r.roster.keys()].sort((a, b) => a - b), [2, 3, 9]);
});

test("a full roster after updates replaces the held roster and its driven", () => {
  const r = held();
  r.onRosterUpdate(decodeControl(json()));
  r.onRoster({
    type: "roster", version: 3, room: "lobby", driven: [7], expression_library: "sha256-lib3",
    members: [{ slot: 7, avatar_id: "zoe", assets: ASSETS("zoe") }],
  });
  assert.deepStrictEqual([...r.roster], [[7, "zoe"]]);
  assert.deepStrictEqual([...r.driven], [7]);
  r.reset();
  assert.equal(r.roster.size, 0, "a new connection holds no roster until its own");
  assert.deepStrictEqual(r.assets.get("zoe"), ASSETS("zoe"), "URLs stay cached across connections");
});
