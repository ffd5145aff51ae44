// RoomView.seat loads a face once its name and URLs are known. A Snapshot that arrives while
// it waits for the REST description replaces the member objects without counting the slot
// as joined, so seat() must still load that face (a 20-avatar room once stayed at 16-18
// faces for minutes); a slot that changed hands meanwhile is left to its new join.
import assert from "node:assert/strict";
import { test } from "node:test";

import { RoomView } from "../app/room.js";
import { RoomState } from "../app/roomstate.js";

const snapshot = (seq, members) => ({ type: "snapshot", epoch: 1, seq, members, entries: [] });

function view(onDescribe) {
  const loaded = [];
  const v = Object.create(RoomView.prototype);
  Object.assign(v, {
    state: new RoomState(),
    names: new Map(),
    stage: { seat() {}, load: (id, assets) => loaded.push([id, assets]) },
    controls: { refreshMembers() {} },
    api: {
      avatar: async (id) => {
        onDescribe(v);
        return { name: id, assets: { texture: `/a/${id}.png` } };
      },
    },
  });
  return { v, loaded };
}

test("a Snapshot during the description still loads the face", async () => {
  const { v, loaded } = view((vv) => vv.state.onMessage(snapshot(2, [{ slot: 0, avatar_id: "alice" }])));
  v.state.onMessage(snapshot(1, [{ slot: 0, avatar_id: "alice" }]));
  await v.seat(0);
  assert.deepStrictEqual(loaded, [["alice", { texture: "/a/alice.png" }]]);
});

test("a slot that changed hands during the description is not loaded for the old avatar", async () => {
  const { v, loaded } = view((vv) => vv.state.onMessage(snapshot(2, [{ slot: 0, avatar_id: "bob" }])));
  v.state.onMessage(snapshot(1, [{ slot: 0, avatar_id: "alice" }]));
  await v.seat(0);
  assert.deepStrictEqual(loaded, []);
});
