// The rare control messages as JSON text frames (SPEC.md "Control messages"; mirrors
// protocol/mien_protocol/control.py): Hello, Roster, RosterUpdate (v3), Latency (v4) and Error.
// Decoding checks the shape strictly, names the offending field, and ignores unknown keys.
//   {type: "hello", version, token, claims: [{avatar_id, owner_token}]}
//   {type: "roster", version, room, members: [{slot, avatar_id, assets: {name: url}}],
//    driven: [slot], expression_library}
//    (v5: members: [{slot, avatar_id, manifest: "/assets/<sha256>"}], the URL of the
//    member's asset manifest instead of its assets; manifest.js fetches them)
//   {type: "roster_update", version, room, members: [...as in a roster], left: [slot],
//    expression_library}
//   {type: "latency", members: {"<slot>": ms}}  (v4; decoded as members: [[slot, ms]] by slot)
//   {type: "error", code, reason}
import { CloseCode, LocalProtocolError, RemoteProtocolError } from "./errors.js";
import { MAX_AVATAR_ID_LENGTH, MAX_SLOTS, MAX_SLOTS_V2 } from "./wire.js";

export const MAX_CONTROL_SIZE = 65536;
/** v5: Roster members name their asset manifest (SPEC.md 6, "Asset manifests"). */
export const MANIFEST_VERSION = 5;
/** A content-addressed asset URL as servers write them (what a v5 manifest must be). */
export const ASSET_URL = /^\/assets\/[0-9a-f]{64}$/;
/** v2: the most a server's Roster may take (a room of 4096 avatars); every other control
 * message stays within MAX_CONTROL_SIZE. */
export const MAX_ROSTER_SIZE = 1 << 20;
export const MAX_STRING_LENGTH = 4096;
/** v4 Latency: a round trip in whole milliseconds, at most a minute. */
export const MAX_LATENCY_MS = 60000;

class Obj {
  constructor(obj, where) {
    if (obj === null || typeof obj !== "object" || Array.isArray(obj)) {
      throw new RemoteProtocolError(`${where}: expected a JSON object`);
    }
    this.obj = obj;
    this.where = where;
  }
  get(key) {
    if (!Object.hasOwn(this.obj, key)) {
      throw new RemoteProtocolError(`${this.where}: missing field '${key}'`);
    }
    return this.obj[key];
  }
  integer(key, lo, hi) {
    const v = this.get(key);
    if (!Number.isInteger(v) || v < lo || v > hi) {
      throw new RemoteProtocolError(`${this.where}: field '${key}' must be an integer in ${lo}..${hi}`);
    }
    return v;
  }
  string(key, limit = MAX_STRING_LENGTH, empty = true) {
    const v = this.get(key);
    if (typeof v !== "string" || [...v].length > limit || (!empty && !v)) {
      throw new RemoteProtocolError(
        `${this.where}: field '${key}' must be a string of at most ${limit} characters` +
        (empty ? "" : ", not empty"));
    }
    return v;
  }
  array(key, limit) {
    const v = this.get(key);
    if (!Array.isArray(v) || v.length > limit) {
      throw new RemoteProtocolError(
        `${this.where}: field '${key}' must be a list of at most ${limit} items`);
    }
    return v;
  }
  avatarId(key) {
    const v = this.string(key, MAX_AVATAR_ID_LENGTH, false);
    if (![...v].every((ch) => ch >= "!" && ch <= "~")) {
      throw new RemoteProtocolError(`${this.where}: field '${key}' must be printable ASCII`);
    }
    return v;
  }
}

function hello(o) {
  const claims = o.array("claims", MAX_SLOTS).map((item, i) => {
    const c = new Obj(item, `hello.claims[${i}]`);
    return { avatar_id: c.avatarId("avatar_id"), owner_token: c.string("owner_token") };
  });
  return { type: "hello", version: o.integer("version", 0, 0xffff), token: o.string("token"), claims };
}

/** A Roster's or RosterUpdate's `members` (`where` names the message in errors): each slot
 * listed once, assets a map of names to URL strings (v5: a manifest URL instead). */
function memberList(o, where) {
  const seen = new Set();
  // the version is checked after the members (as before v5); here it picks the form
  const version = o.obj.version;
  const manifests = Number.isInteger(version) && version >= MANIFEST_VERSION && version <= 0xffff;
  return o.array("members", MAX_SLOTS_V2).map((item, i) => {
    const m = new Obj(item, `${where}.members[${i}]`);
    const slot = m.integer("slot", 0, MAX_SLOTS_V2 - 1);
    if (seen.has(slot)) throw new RemoteProtocolError(`${where}.members[${i}]: slot ${slot} listed twice`);
    seen.add(slot);
    if (manifests) {
      const url = m.get("manifest");
      if (typeof url !== "string" || !ASSET_URL.test(url)) {
        throw new RemoteProtocolError(
          `${where}.members[${i}]: field 'manifest' must be an /assets/<sha256> URL (64 lower-case hex digits)`);
      }
      return { slot, avatar_id: m.avatarId("avatar_id"), manifest: url };
    }
    const assets = m.get("assets");
    if (assets === null || typeof assets !== "object" || Array.isArray(assets) ||
        !Object.values(assets).every((v) => typeof v === "string" && v.length <= MAX_STRING_LENGTH)) {
      throw new RemoteProtocolError(
        `${where}.members[${i}]: field 'assets' must map names to URL strings`);
    }
    return { slot, avatar_id: m.avatarId("avatar_id"), assets: { ...assets } };
  });
}

function roster(o) {
  const members = memberList(o, "roster");
  const seen = new Set(members.map((m) => m.slot));
  const driven = o.array("driven", MAX_SLOTS_V2).map((s) => {
    if (!Number.isInteger(s) || !seen.has(s)) {
      throw new RemoteProtocolError(`roster: driven slot ${JSON.stringify(s)} is not a member's slot`);
    }
    return s;
  });
  return {
    type: "roster",
    version: o.integer("version", 0, 0xffff),
    room: o.string("room", 256),
    members,
    driven,
    expression_library: o.string("expression_library", 256),
  };
}

/** v3: what changed since the previous Roster or RosterUpdate. `left` ascending (so a slot
 * cannot leave twice) and disjoint from `members` (a slot in both would leave the receiver
 * guessing whether it ends up held). No `driven`: it never changes after the first Roster. */
function rosterUpdate(o) {
  const joined = memberList(o, "roster_update");
  const slots = new Set(joined.map((m) => m.slot));
  const left = [];
  for (const s of o.array("left", MAX_SLOTS_V2)) {
    if (!Number.isInteger(s) || s < 0 || s >= MAX_SLOTS_V2) {
      throw new RemoteProtocolError(`roster_update: left slot ${JSON.stringify(s)} is not a slot`);
    }
    if (left.length && s <= left.at(-1)) {
      throw new RemoteProtocolError(`roster_update: left slots not ascending: ${s} after ${left.at(-1)}`);
    }
    if (slots.has(s)) throw new RemoteProtocolError(`roster_update: left slot ${s} is also in members`);
    left.push(s);
  }
  return {
    type: "roster_update",
    version: o.integer("version", 0, 0xffff),
    room: o.string("room", 256),
    members: joined,
    left,
    expression_library: o.string("expression_library", 256),
  };
}

/** The control message in one websocket text frame (at most `maxSize` bytes; anything
 * but a Roster or RosterUpdate at most MAX_CONTROL_SIZE). */
function latency(o) {
  const members = o.get("members");
  if (members === null || typeof members !== "object" || Array.isArray(members)
      || Object.keys(members).length > MAX_SLOTS_V2) {
    throw new RemoteProtocolError(
      `latency: field 'members' must map at most ${MAX_SLOTS_V2} slots to milliseconds`);
  }
  const out = [];
  for (const [key, ms] of Object.entries(members)) {
    // one spelling per slot: decimal, no sign, no leading zero
    if (!/^(0|[1-9][0-9]*)$/.test(key) || Number(key) >= MAX_SLOTS_V2) {
      throw new RemoteProtocolError(`latency: member key ${JSON.stringify(key)} is not a slot number`);
    }
    if (!Number.isInteger(ms) || ms < 0 || ms > MAX_LATENCY_MS) {
      throw new RemoteProtocolError(
        `latency: members[${JSON.stringify(key)}] must be an integer in 0..${MAX_LATENCY_MS}`);
    }
    out.push([Number(key), ms]);
  }
  out.sort((a, b) => a[0] - b[0]);
  return { type: "latency", members: out };
}

export function decodeControl(text, maxSize = MAX_ROSTER_SIZE) {
  const size = new TextEncoder().encode(text).length;
  const tooBig = (limit) => new RemoteProtocolError(
    `control message of ${size} bytes exceeds ${limit}`, CloseCode.MESSAGE_TOO_BIG);
  if (size > maxSize) throw tooBig(maxSize);
  let obj;
  try {
    obj = JSON.parse(text);
  } catch (e) {
    throw new RemoteProtocolError(`control message is not valid JSON: ${e.message}`);
  }
  if (obj === null || typeof obj !== "object" || Array.isArray(obj)) {
    throw new RemoteProtocolError("control message is not a JSON object");
  }
  const kind = obj.type;
  // A RosterUpdate counts against the Roster limit (SPEC.md 6): a burst of joins may be big.
  const rosterLike = kind === "roster" || kind === "roster_update";
  if (!rosterLike && size > MAX_CONTROL_SIZE) throw tooBig(MAX_CONTROL_SIZE);
  if (kind === "hello") return hello(new Obj(obj, "hello"));
  if (kind === "roster") return roster(new Obj(obj, "roster"));
  if (kind === "roster_update") return rosterUpdate(new Obj(obj, "roster_update"));
  if (kind === "latency") return latency(new Obj(obj, "latency"));
  if (kind === "error") {
    const o = new Obj(obj, "error");
    return { type: "error", code: o.integer("code", 1000, 4999), reason: o.string("reason", 123) };
  }
  if (kind === undefined) throw new RemoteProtocolError("control message has no 'type'");
  throw new RemoteProtocolError(`unknown control message type ${JSON.stringify(kind)}`);
}

/** A member as a Roster of `version` writes it: v5 names its manifest, older its assets. */
function memberJSON(m, version) {
  if (version >= MANIFEST_VERSION) return { slot: m.slot, avatar_id: m.avatar_id, manifest: m.manifest };
  return { slot: m.slot, avatar_id: m.avatar_id, assets: m.assets };
}

/** The JSON text of a control message (compact, keys in a fixed order). */
export function encodeControl(msg) {
  let obj;
  if (msg.type === "hello") {
    obj = {
      type: "hello", version: msg.version, token: msg.token,
      claims: (msg.claims ?? []).map((c) => ({ avatar_id: c.avatar_id, owner_token: c.owner_token })),
    };
  } else if (msg.type === "roster") {
    obj = {
      type: "roster", version: msg.version, room: msg.room,
      members: msg.members.map((m) => memberJSON(m, msg.version)),
      driven: msg.driven ?? [], expression_library: msg.expression_library ?? "",
    };
  } else if (msg.type === "roster_update") {
    obj = {
      type: "roster_update", version: msg.version, room: msg.room,
      members: (msg.members ?? []).map((m) => memberJSON(m, msg.version)),
      left: msg.left ?? [], expression_library: msg.expression_library ?? "",
    };
  } else if (msg.type === "latency") {
    obj = { type: "latency", members: Object.fromEntries((msg.members ?? []).map(([s, ms]) => [String(s), ms])) };
  } else if (msg.type === "error") {
    obj = { type: "error", code: msg.code, reason: msg.reason };
  } else {
    throw new LocalProtocolError(`not a control message: ${msg?.type}`);
  }
  const text = JSON.stringify(obj);
  try {
    decodeControl(text);
  } catch (e) {
    throw new LocalProtocolError(`cannot encode ${msg.type}: ${e.message}`);
  }
  return text;
}
