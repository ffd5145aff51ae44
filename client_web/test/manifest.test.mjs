// Protocol v5 in the web client: Roster members name their asset manifest (the same
// protocol/vectors/control_v5.json the Python decoder passes); ManifestCache fetches each
// manifest URL once however many members share it; the room model holds the URL until the
// map is fetched, and a RoomView seats a v5 member's face from its manifest's assets.
import assert from "node:assert/strict";
import { test } from "node:test";

import { PROTOCOL_VERSION, SUPPORTED_VERSIONS } from "../codec.js";
import { decodeControl, encodeControl, MANIFEST_VERSION } from "../control.js";
import { CloseCode, RemoteProtocolError } from "../errors.js";
import { ManifestCache, ManifestError, parseManifest } from "../manifest.js";
import { RoomView } from "../app/room.js";
import { RoomState } from "../app/roomstate.js";
import { loadJSON } from "./vectors.mjs";

const V = loadJSON("protocol", "vectors", "control_v5.json");
const PINNED = V.manifest;
const URL_A = PINNED.url;
const URL_B = PINNED.empty_url;

test("the client speaks v5 first", () => {
  assert.equal(PROTOCOL_VERSION, 5);
  assert.equal(MANIFEST_VERSION, 5);
  assert.deepEqual(SUPPORTED_VERSIONS, [1, 2, 3, 4, 5]);
});

for (const v of V.valid) {
  test(`v5 members decode: ${v.name}`, () => {
    const msg = decodeControl(v.text);
    assert.equal(msg.version, 5);
    assert.deepEqual(msg.members.map((m) => [m.slot, m.avatar_id, m.manifest]), v.members);
    assert.ok(msg.members.every((m) => m.assets === undefined));
    assert.deepEqual(decodeControl(encodeControl(msg)), msg);
  });
}

test("v5 members encode to the vectors' text", () => {
  for (const v of V.valid.slice(0, 2)) assert.equal(encodeControl(decodeControl(v.text)), v.text);
});

for (const v of V.invalid) {
  test(`v5 member refused: ${v.name}`, () => {
    assert.throws(() => decodeControl(v.text), (e) =>
      e instanceof RemoteProtocolError && e.code === CloseCode.PROTOCOL_ERROR && e.message.includes(v.error));
  });
}

test("a v4 roster still carries the assets inline", () => {
  const text = V.valid[0].text.replace('"version":5', '"version":4');
  assert.throws(() => decodeControl(text), /members\[0\]: missing field 'assets'/);
});

test("a manifest's bytes parse to its asset map", () => {
  assert.deepEqual(parseManifest(PINNED.bytes, URL_A), PINNED.assets);
  assert.throws(() => parseManifest("{not json", URL_A), ManifestError);
  assert.throws(() => parseManifest('["/assets/x"]'), /must map/);
  assert.throws(() => parseManifest('{"texture.png": 5}'), /must map/);
});

/** A fetch that serves `files` (URL -> text), counting requests; `fail` URLs 500 once. */
function server(files, fail = new Set()) {
  const asked = [];
  const fetchFn = async (url) => {
    asked.push(url);
    await new Promise((r) => setTimeout(r, 5));
    if (fail.delete(url)) return { ok: false, status: 500 };
    if (!(url in files)) return { ok: false, status: 404 };
    return { ok: true, status: 200, text: async () => files[url] };
  };
  return { asked, fetchFn };
}

test("one fetch per manifest URL however many ask, even at once", async () => {
  const { asked, fetchFn } = server({ [URL_A]: PINNED.bytes, [URL_B]: "{}" });
  const cache = new ManifestCache(fetchFn);
  const got = await Promise.all([URL_A, URL_A, URL_B, URL_A, URL_B].map((u) => cache.get(u)));
  assert.deepEqual(got[0], PINNED.assets);
  assert.deepEqual(got[2], {});
  assert.deepEqual(asked.sort(), [URL_A, URL_B].sort());
  await cache.get(URL_A);
  assert.equal(cache.fetches, 2, "kept: no fetch for a URL already had");
});

test("a failed fetch is tried again; a URL that is no asset is never fetched", async () => {
  const { asked, fetchFn } = server({ [URL_A]: PINNED.bytes }, new Set([URL_A]));
  const cache = new ManifestCache(fetchFn);
  await assert.rejects(cache.get(URL_A), /HTTP 500/);
  assert.deepEqual(await cache.get(URL_A), PINNED.assets);
  await assert.rejects(cache.get("/api/avatars/x"), /not an \/assets\/<sha256> URL/);
  assert.deepEqual(asked, [URL_A, URL_A]);
});

const roster = (members) => ({
  type: "roster", version: 5, room: "r", driven: [], expression_library: "", members,
});

test("the room model holds a v5 member's manifest until its map is fetched", () => {
  const r = new RoomState();
  r.onRoster(roster([{ slot: 0, avatar_id: "ann", manifest: URL_A }]));
  assert.equal(r.manifests.get("ann"), URL_A);
  assert.equal(r.assets.has("ann"), false);
  assert.ok(r.resolveManifest("ann", URL_A, PINNED.assets));
  assert.deepEqual(r.assets.get("ann"), PINNED.assets);
  // the same manifest again (a later Roster): the map stays
  r.onRoster(roster([{ slot: 0, avatar_id: "ann", manifest: URL_A }]));
  assert.deepEqual(r.assets.get("ann"), PINNED.assets);
  // a changed avatar: a new URL, the old map dropped; a late answer for the old URL is not taken
  r.onRosterUpdate({ type: "roster_update", version: 5, room: "r", expression_library: "", left: [],
    members: [{ slot: 0, avatar_id: "ann", manifest: URL_B }] });
  assert.equal(r.assets.has("ann"), false);
  assert.equal(r.resolveManifest("ann", URL_A, PINNED.assets), false);
  assert.ok(r.resolveManifest("ann", URL_B, {}));
  r.onRosterUpdate({ type: "roster_update", version: 5, room: "r", expression_library: "", left: [0], members: [] });
  assert.equal(r.manifests.has("ann"), false);
  assert.equal(r.assets.has("ann"), false);
});

test("a RoomView seats v5 faces from their manifests, one fetch for members sharing one", async () => {
  const { asked, fetchFn } = server({ [URL_A]: PINNED.bytes });
  const loaded = [];
  const v = Object.create(RoomView.prototype);
  Object.assign(v, {
    state: new RoomState(),
    manifestCache: new ManifestCache(fetchFn),
    names: new Map(),
    stage: { seat() {}, load: (id, assets) => loaded.push([id, assets]) },
    controls: { refreshMembers() {} },
    api: { avatar: async (id) => ({ name: id, assets: { "texture.png": `/rest/${id}` } }) },
  });
  // twins: two avatars whose files are the same, so one manifest
  v.state.onRoster(roster([
    { slot: 0, avatar_id: "ann", manifest: URL_A },
    { slot: 1, avatar_id: "ann2", manifest: URL_A },
  ]));
  v.state.onMessage({ type: "snapshot", epoch: 1, seq: 1, entries: [],
    members: [{ slot: 0, avatar_id: "ann" }, { slot: 1, avatar_id: "ann2" }] });
  await Promise.all([v.seat(0), v.seat(1)]);
  assert.deepEqual(loaded.sort(), [["ann", PINNED.assets], ["ann2", PINNED.assets]]);
  assert.deepEqual(asked, [URL_A]);
  assert.equal(v.names.get("ann"), "ann", "names still come from the REST API");
});
