// The sans-I/O codec: encode(msg) -> Uint8Array and decode(bytes) -> msg for the binary
// messages of protocol/SPEC.md (mirrors protocol/mien_protocol/codec.py). Messages are
// plain objects in the shape of protocol/vectors/codec_valid.json:
//   {type: "state_update", slot, fields}, {type: "snapshot_request"}, {type: "ping", nonce},
//   {type: "pong", nonce}, {type: "room_frame", epoch, seq, updates, joins, leaves},
//   {type: "snapshot", epoch, seq, members, entries}.
// Every message has exactly one valid encoding; decode rejects every other byte string
// with a RemoteProtocolError (its .code is the close code to use). `version` is the one
// the connection's Hello fixed (default PROTOCOL_VERSION): v2 widens slots and counts;
// v3 lets RoomFrame entries be deltas, {slot, delta} (wire.js, SPEC.md 4.4) — only there:
// decode rejects a delta in a v1/v2 frame, a Snapshot or a StateUpdate.
import { LocalProtocolError, RemoteProtocolError } from "./errors.js";
import { SEQ_MODULUS } from "./sequence.js";
import {
  checkSlot, checkU32, DELTA_VERSION, encodeFields, maxSlots, readEntries, readFields,
  readJoins, Reader, writeCount, writeEntries, writeJoin, writeMask, Writer,
} from "./wire.js";

export { decodeControl, encodeControl } from "./control.js";

/** v5: Roster members name their asset manifest (control.js); binary messages are v4's. */
export const PROTOCOL_VERSION = 5;
/** Versions this client can speak (the Hello picks one for the connection). */
export const SUPPORTED_VERSIONS = [1, 2, 3, 4, 5];

export const Kind = Object.freeze({
  SNAPSHOT: 0x01,
  STATE_UPDATE: 0x02,
  SNAPSHOT_REQUEST: 0x03,
  PING: 0x04,
  PONG: 0x05,
  ROOM_FRAME: 0x80,
});

const FRAME_PRESENCE = 0x40;
const FRAME_COUNT = 0x3f;
const COUNT_ESCAPE = 63;

function checkSeq(epoch, seq) {
  checkU32(epoch, "epoch");
  if (!Number.isInteger(seq) || seq < 0 || seq >= SEQ_MODULUS) {
    throw new LocalProtocolError(`seq ${seq} is not in 0..${SEQ_MODULUS - 1}`);
  }
}

function writeJoins(w, joins, what, version) {
  const ordered = [...joins].sort((a, b) => a.slot - b.slot);
  writeCount(w, ordered.length, version);
  for (let i = 1; i < ordered.length; i++) {
    if (ordered[i - 1].slot === ordered[i].slot) {
      throw new LocalProtocolError(`slot ${ordered[i].slot} appears twice in ${what}`);
    }
  }
  for (const j of ordered) writeJoin(w, j, version);
}

/** One RoomFrame's bytes (what the server writes to every member once per tick). */
export function encodeRoomFrame(epoch, seq, updates, joins = [], leaves = [],
  version = PROTOCOL_VERSION) {
  checkSeq(epoch, seq);
  const n = updates.length;
  const limit = maxSlots(version);
  if (n > limit) throw new LocalProtocolError(`${n} updates in one frame (at most ${limit})`);
  const presence = joins.length > 0 || leaves.length > 0;
  const first = Kind.ROOM_FRAME | (presence ? FRAME_PRESENCE : 0);
  const w = new Writer();
  if (n < COUNT_ESCAPE) {
    w.u8(first | n);
  } else {
    w.u8(first | COUNT_ESCAPE);
    writeCount(w, n - COUNT_ESCAPE, version);
  }
  w.varint(epoch);
  w.u16(seq);
  if (presence) {
    const left = [...leaves].sort((a, b) => a - b);
    writeCount(w, left.length, version);
    let prev = -1;
    for (const s of left) {
      checkSlot(s, version);
      if (s === prev) throw new LocalProtocolError(`slot ${s} leaves twice in one frame`);
      writeCount(w, s, version);
      prev = s;
    }
    writeJoins(w, joins, "joins", version);
    const rejoined = new Set(joins.map((j) => j.slot));
    for (const e of updates) {
      if (left.includes(e.slot) && !rejoined.has(e.slot)) {
        throw new LocalProtocolError(`update for slot ${e.slot}, which leaves in this frame`);
      }
    }
  }
  writeEntries(w, updates, version, version >= DELTA_VERSION);
  return w.result();
}

/** The wire bytes of a binary message (values quantised; see quant.quantiseFields). */
export function encode(msg, version = PROTOCOL_VERSION) {
  const w = new Writer();
  switch (msg.type) {
    case "room_frame":
      return encodeRoomFrame(msg.epoch, msg.seq, msg.updates ?? [], msg.joins ?? [],
        msg.leaves ?? [], version);
    case "state_update": {
      checkSlot(msg.slot, version);
      const [mask, payload] = encodeFields(msg.fields, version);
      if (mask === 0) throw new LocalProtocolError(`StateUpdate has no fields (in protocol v${version})`);
      w.u8(Kind.STATE_UPDATE);
      writeCount(w, msg.slot, version);
      writeMask(w, mask);
      w.raw(payload);
      return w.result();
    }
    case "snapshot": {
      checkSeq(msg.epoch, msg.seq);
      const members = msg.members ?? [];
      const entries = msg.entries ?? [];
      w.u8(Kind.SNAPSHOT);
      w.varint(msg.epoch);
      w.u16(msg.seq);
      writeJoins(w, members, "members", version);
      const slots = new Set(members.map((j) => j.slot));
      for (const e of entries) {
        if (!slots.has(e.slot)) {
          throw new LocalProtocolError(`snapshot entry for slot ${e.slot}, not a member`);
        }
      }
      writeCount(w, entries.length, version);
      writeEntries(w, entries, version);
      return w.result();
    }
    case "snapshot_request":
      return Uint8Array.of(Kind.SNAPSHOT_REQUEST);
    case "ping":
    case "pong":
      checkU32(msg.nonce, "nonce");
      w.u8(msg.type === "ping" ? Kind.PING : Kind.PONG);
      w.u32(msg.nonce);
      return w.result();
    default:
      throw new LocalProtocolError(`not a binary message: ${msg?.type}`);
  }
}

/** The message in one whole websocket binary message (Uint8Array or ArrayBuffer). */
export function decode(data, version = PROTOCOL_VERSION) {
  const r = new Reader(data, version);
  const first = r.u8("message kind");
  let msg;
  if (first & Kind.ROOM_FRAME) {
    msg = decodeRoomFrame(r, first);
  } else if (first === Kind.STATE_UPDATE) {
    const slot = r.slot("slot");
    msg = { type: "state_update", slot, fields: readFields(r, r.mask()) };
  } else if (first === Kind.SNAPSHOT) {
    msg = decodeSnapshot(r);
  } else if (first === Kind.SNAPSHOT_REQUEST) {
    msg = { type: "snapshot_request" };
  } else if (first === Kind.PING) {
    msg = { type: "ping", nonce: r.u32("ping nonce") };
  } else if (first === Kind.PONG) {
    msg = { type: "pong", nonce: r.u32("pong nonce") };
  } else {
    throw new RemoteProtocolError(`unknown message kind 0x${first.toString(16).padStart(2, "0")}`);
  }
  r.end();
  return msg;
}

function decodeRoomFrame(r, first) {
  let n = first & FRAME_COUNT;
  if (n === COUNT_ESCAPE) {
    n += r.count("update count", 2 ** 32);
    if (n > r.maxSlots) {
      throw new RemoteProtocolError(`update count ${n} beyond the limit of ${r.maxSlots}`);
    }
  }
  const epoch = r.varint("epoch");
  const seq = r.u16("seq");
  let joins = [];
  let leaves = [];
  if (first & FRAME_PRESENCE) {
    const count = r.count("leave count", r.maxSlots);
    let prev = -1;
    for (let i = 0; i < count; i++) {
      prev = r.slot("leave slot", prev);
      leaves.push(prev);
    }
    joins = readJoins(r, "join");
    if (!joins.length && !leaves.length) {
      throw new RemoteProtocolError("empty presence section: clear the presence flag");
    }
  }
  const updates = readEntries(r, n, r.deltas);
  if (leaves.length) {
    const rejoined = new Set(joins.map((j) => j.slot));
    for (const e of updates) {
      if (leaves.includes(e.slot) && !rejoined.has(e.slot)) {
        throw new RemoteProtocolError(`update for slot ${e.slot}, which leaves in this frame`);
      }
    }
  }
  return { type: "room_frame", epoch, seq, updates, joins, leaves };
}

function decodeSnapshot(r) {
  const epoch = r.varint("epoch");
  const seq = r.u16("seq");
  const members = readJoins(r, "member");
  const n = r.count("entry count", members.length);
  const entries = readEntries(r, n);
  const slots = new Set(members.map((j) => j.slot));
  for (const e of entries) {
    if (!slots.has(e.slot)) {
      throw new RemoteProtocolError(`snapshot entry for slot ${e.slot}, not a member`);
    }
  }
  return { type: "snapshot", epoch, seq, members, entries };
}
