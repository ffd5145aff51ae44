// Bandwidth readout: bytes received per avatar and in total over a sliding window. A
// RoomFrame's bytes are split by what each entry costs on the wire (slot byte, mask byte
// unless repeated, payload), with the frame's header and websocket framing shared
// equally by the avatars it carries, so the per-avatar figures add up to the total.
import { encodeDelta, encodeFields, SLOT_ESCAPE } from "../wire.js";

/** Websocket framing of a server -> client message of n payload bytes (unmasked). */
export const wsOverhead = (n) => (n < 126 ? 2 : n < 65536 ? 4 : 10);

const varintLength = (n) => (n < 128 ? 1 : 1 + varintLength(Math.floor(n / 128)));

/** slot -> bytes of a decoded RoomFrame or Snapshot's entries (the rest is shared);
 * protocol v2/v3 (slots from 127 take an escape and a varint; v3 delta entries count
 * their nibble payload, and their mask with DELTA for the repeat flag). */
export function entryBytes(entries) {
  const out = new Map();
  let prevMask = -1;
  for (const e of entries) {
    const [mask, payload] = e.delta ? encodeDelta(e.delta) : encodeFields(e.fields);
    const slotBytes = e.slot < SLOT_ESCAPE ? 1 : 1 + varintLength(e.slot - SLOT_ESCAPE);
    out.set(e.slot, slotBytes + (mask === prevMask ? 0 : 1) + payload.length);
    prevMask = mask;
  }
  return out;
}

export class Meter {
  constructor(windowS = 2) {
    this.window = windowS * 1000;
    this.events = []; // [time ms, key, bytes]
    this.totals = new Map();
  }

  add(now, key, bytes) {
    this.events.push([now, key, bytes]);
    this.totals.set(key, (this.totals.get(key) ?? 0) + bytes);
  }

  /** A received binary message of `size` payload bytes, decoded as `msg`. */
  addMessage(now, msg, size) {
    const wire = size + wsOverhead(size);
    this.add(now, "total", wire);
    const entries = msg.updates ?? msg.entries ?? [];
    if (!entries.length) return;
    const per = entryBytes(entries);
    let sum = 0;
    for (const b of per.values()) sum += b;
    const share = (wire - sum) / per.size;
    for (const [slot, b] of per) this.add(now, slot, b + share);
  }

  /** -> {total: B/s, bySlot: Map slot -> B/s} over the window ending at `now`. */
  rates(now) {
    const start = now - this.window;
    while (this.events.length && this.events[0][0] < start) this.events.shift();
    const bySlot = new Map();
    let total = 0;
    for (const [, key, b] of this.events) {
      if (key === "total") total += b;
      else bySlot.set(key, (bySlot.get(key) ?? 0) + b);
    }
    const s = this.window / 1000;
    for (const [k, v] of bySlot) bySlot.set(k, v / s);
    return { total: total / s, bySlot };
  }
}
