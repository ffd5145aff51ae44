// The room as this client knows it, with no I/O: members by slot (avatar id, assets,
// full target Fields), the slots this connection drives, and frame sequencing. A v5 Roster
// names each avatar's asset manifest instead of its assets: `manifests` holds the URL and
// `assets` the map once the caller has fetched it (resolveManifest). It applies
// Roster, RosterUpdate (v3: merged into the held Roster, SPEC.md 6), Snapshot and
// RoomFrame messages as SPEC.md 5.2-5.4 says (leaves, then joins,
// then updates; only the next seq of the same epoch; otherwise one SnapshotRequest and
// nothing applied until the Snapshot), and says what changed. A v3 delta entry applies to
// the slot's state as of the previous frame, after this frame's leaves and joins; one that
// does not apply means this client lost sync, and the frame goes the way of a gap (4.4).
import { CODEC } from "../fieldcodec.js";
import { applyDelta, DeltaMismatch } from "../quant.js";
import { isNext } from "../sequence.js";

/** The state of an avatar that never sent anything: each field's default (fields.js). */
export const DEFAULT_FIELDS = Object.freeze({ ...CODEC.defaults });

/** `base` overlaid with `newer`: per field, the latest present value wins. */
export function mergeFields(base, newer) {
  const out = { ...base };
  for (const [k, v] of Object.entries(newer)) if (v != null) out[k] = v;
  return out;
}

export class RoomState {
  constructor() {
    this.members = new Map(); // slot -> {slot, avatarId, fields}
    this.roster = new Map(); // slot -> avatar id, as the held Roster (and its updates) say
    this.assets = new Map(); // avatar id -> {name: url}
    this.manifests = new Map(); // v5: avatar id -> its manifest's URL (assets: once fetched)
    this.driven = new Set();
    this.room = null;
    this.library = "";
    this.epoch = -1;
    this.seq = -1;
    this.synced = false;
    this.awaitingSnapshot = false;
    this.snapshots = 0; // Snapshots applied so far
  }

  /** A fresh connection: nothing is known until its Roster and Snapshot. */
  reset() {
    this.synced = false;
    this.awaitingSnapshot = false;
    this.driven = new Set();
    this.roster = new Map(); // a RosterUpdate merges into this connection's Roster only
  }

  onRoster(msg) {
    this.room = msg.room;
    this.library = msg.expression_library;
    this.driven = new Set(msg.driven);
    this.roster = new Map(msg.members.map((m) => [m.slot, m.avatar_id]));
    for (const m of msg.members) this.setAssets(m);
    return { roster: true };
  }

  /** A roster member's URLs: its assets (v1-v4), or (v5) its manifest's URL, whose map
   * replaces what was held for the avatar once fetched (a new URL: its files changed). */
  setAssets(m) {
    if (m.manifest === undefined) {
      this.assets.set(m.avatar_id, m.assets);
      this.manifests.delete(m.avatar_id);
    } else if (this.manifests.get(m.avatar_id) !== m.manifest) {
      this.manifests.set(m.avatar_id, m.manifest);
      this.assets.delete(m.avatar_id);
    }
  }

  /** v5: the map fetched from `url` is `avatarId`'s, if the Roster still names that
   * manifest for it (a newer one may have come meanwhile). -> whether it was taken. */
  resolveManifest(avatarId, url, assets) {
    if (this.manifests.get(avatarId) !== url) return false;
    this.assets.set(avatarId, assets);
    return true;
  }

  /** v3: merge what changed since the held Roster: left slots are dropped, joined members'
   * URLs added or replaced exactly as a Roster's; `driven` stays as the first Roster said.
   * Presence is still the frames' business. -> {joined: [slot], left: [slot]} as listed. */
  onRosterUpdate(msg) {
    this.room = msg.room;
    this.library = msg.expression_library;
    // Avatars no longer held: those of left slots and of slots a member now takes over
    // (SPEC.md keeps `left` apart from `members`, so a rejoined slot is only in `members`).
    const gone = [];
    for (const slot of [...msg.left, ...msg.members.map((m) => m.slot)]) {
      if (this.roster.has(slot)) gone.push(this.roster.get(slot));
    }
    for (const slot of msg.left) this.roster.delete(slot);
    for (const m of msg.members) this.roster.set(m.slot, m.avatar_id);
    // An avatar still held at another slot (or moved to one in this update) keeps its URLs.
    const held = new Set(this.roster.values());
    for (const id of gone) {
      if (!held.has(id)) {
        this.assets.delete(id);
        this.manifests.delete(id);
      }
    }
    for (const m of msg.members) this.setAssets(m);
    return { joined: msg.members.map((m) => m.slot), left: [...msg.left] };
  }

  /** Apply a decoded binary message. -> {requestSnapshot, joined: [slot], left: [slot],
   * updated: [slot], reset: bool} */
  onMessage(msg) {
    const out = { requestSnapshot: false, joined: [], left: [], updated: [], reset: false };
    if (msg.type === "snapshot") {
      const before = new Map(this.members);
      this.members = new Map();
      for (const j of msg.members) {
        const old = before.get(j.slot);
        this.members.set(j.slot, { slot: j.slot, avatarId: j.avatar_id, fields: { ...DEFAULT_FIELDS } });
        if (!old || old.avatarId !== j.avatar_id) out.joined.push(j.slot);
      }
      for (const slot of before.keys()) {
        const now = this.members.get(slot);
        if (!now || now.avatarId !== before.get(slot).avatarId) out.left.push(slot);
      }
      for (const e of msg.entries) {
        const m = this.members.get(e.slot);
        m.fields = mergeFields(DEFAULT_FIELDS, e.fields);
      }
      out.updated = [...this.members.keys()];
      this.epoch = msg.epoch;
      this.seq = msg.seq;
      this.synced = true;
      this.awaitingSnapshot = false;
      this.snapshots += 1;
      out.reset = true;
      return out;
    }
    if (msg.type !== "room_frame" || !this.synced) return out;
    if (this.awaitingSnapshot) return out;
    if (!isNext(this.epoch, this.seq, msg.epoch, msg.seq)) return this.lostSync(out);
    const next = this.entryFields(msg);
    if (!next) return this.lostSync(out); // nothing of this frame is applied
    this.seq = msg.seq;
    for (const slot of msg.leaves) {
      if (this.members.delete(slot)) out.left.push(slot);
    }
    for (const j of msg.joins) {
      this.members.set(j.slot, { slot: j.slot, avatarId: j.avatar_id, fields: { ...DEFAULT_FIELDS } });
      out.joined.push(j.slot);
    }
    for (const [slot, fields] of next) {
      this.members.get(slot).fields = fields; // the same member object (room.js seat checks it)
      out.updated.push(slot);
    }
    return out;
  }

  /** slot -> full fields after each of the frame's updates, computed before anything is
   * applied (a delta that does not apply drops the whole frame), against each slot's
   * state after the frame's leaves and joins; null when some delta does not apply. */
  entryFields(msg) {
    const joined = new Set(msg.joins.map((j) => j.slot));
    const left = new Set(msg.leaves);
    const next = new Map();
    for (const e of msg.updates) {
      const held = joined.has(e.slot) ? DEFAULT_FIELDS
        : left.has(e.slot) ? null : this.members.get(e.slot)?.fields;
      if (!held) continue; // not a member (as before v3: nothing to update)
      let fields = e.fields;
      if (e.delta) {
        try {
          fields = applyDelta(held, e.delta);
        } catch (err) {
          if (!(err instanceof DeltaMismatch)) throw err;
          return null;
        }
      }
      next.set(e.slot, mergeFields(held, fields));
    }
    return next;
  }

  /** A gap in the frames or a delta that does not apply: keep the targets we have, drop
   * frames until a Snapshot, and ask for it once (SPEC.md 5.4). */
  lostSync(out) {
    this.awaitingSnapshot = true;
    out.requestSnapshot = true;
    return out;
  }
}
