// The JS codec against protocol/vectors/codec_valid.json and codec_invalid.json: every
// valid vector both ways, byte for byte; every strict prefix fails as truncated; any
// trailing byte fails; every invalid vector fails with its close code and error text.
import assert from "node:assert/strict";
import { test } from "node:test";

import { decode, decodeControl, encode, encodeControl } from "../codec.js";
import { CloseCode, LocalProtocolError, RemoteProtocolError } from "../errors.js";
import { quantiseFields } from "../quant.js";
import { bytesToHex, hexToBytes, loadJSON } from "./vectors.mjs";

const valid = loadJSON("protocol", "vectors", "codec_valid.json");
const invalid = loadJSON("protocol", "vectors", "codec_invalid.json");

test("the vector files are version 1 and not empty", () => {
  assert.equal(valid.version, 1);
  assert.ok(valid.vectors.length >= 10);
  assert.ok(invalid.vectors.length >= 10);
});

for (const v of valid.vectors) {
  test(`valid ${v.name}: decode`, () => {
    assert.deepStrictEqual(decode(hexToBytes(v.hex)), v.message);
  });
  test(`valid ${v.name}: encode`, () => {
    assert.equal(bytesToHex(encode(v.message)), v.hex);
  });
  test(`valid ${v.name}: prefixes and trailing bytes fail`, () => {
    const bytes = hexToBytes(v.hex);
    for (let n = 0; n < bytes.length; n++) {
      assert.throws(() => decode(bytes.subarray(0, n)),
        (e) => e instanceof RemoteProtocolError && /truncated/.test(e.message),
        `prefix of ${n} bytes`);
    }
    for (const extra of [0x00, 0x7f, 0xff]) {
      const longer = Uint8Array.of(...bytes, extra);
      assert.throws(() => decode(longer), RemoteProtocolError, `trailing 0x${extra.toString(16)}`);
    }
  });
}

for (const v of invalid.vectors) {
  test(`invalid ${v.name}`, () => {
    assert.throws(() => decode(hexToBytes(v.hex)), (e) => {
      assert.ok(e instanceof RemoteProtocolError, `${e}`);
      assert.equal(e.code, v.code);
      assert.ok(e.message.includes(v.error), `${JSON.stringify(e.message)} lacks ${v.error}`);
      return true;
    });
  });
}

test("decode accepts an ArrayBuffer as a websocket delivers it", () => {
  const v = valid.vectors.find((x) => x.message.type === "room_frame");
  const bytes = hexToBytes(v.hex);
  assert.deepStrictEqual(decode(bytes.buffer.slice(0)), v.message);
});

test("encode quantises and clamps like the Python codec", () => {
  const msg = { type: "state_update", slot: 2, fields: { gaze: [2, -0.3], head: [300, -0.4, 0.5] } };
  const back = decode(encode(msg));
  assert.deepStrictEqual(back.fields, quantiseFields(msg.fields));
  assert.deepStrictEqual(back.fields.head, [127, -0, 1].map((x) => x + 0));
});

test("encoding a bad message is the local side's fault", () => {
  assert.throws(() => encode({ type: "state_update", slot: 200, fields: { gaze: [0, 0] } }),
    (e) => e instanceof LocalProtocolError && e.code === CloseCode.INTERNAL_ERROR);
  assert.throws(() => encode({ type: "state_update", slot: 1, fields: {} }), LocalProtocolError);
  assert.throws(() => encode({ type: "state_update", slot: 1, fields: { wrinkle: NaN } }),
    LocalProtocolError);
});

test("control messages round-trip and bad ones name the field", () => {
  const hello = { type: "hello", version: 1, token: "t.k", claims: [{ avatar_id: "a1", owner_token: "o" }] };
  assert.deepStrictEqual(decodeControl(encodeControl(hello)), hello);
  const roster = {
    type: "roster", version: 1, room: "r", driven: [3], expression_library: "e1",
    members: [{ slot: 3, avatar_id: "a1", assets: { "texture.png": "/assets/x" } }],
  };
  assert.deepStrictEqual(decodeControl(encodeControl(roster)), roster);
  assert.deepStrictEqual(decodeControl('{"type":"error","code":4003,"reason":"room full"}'),
    { type: "error", code: 4003, reason: "room full" });
  assert.throws(() => decodeControl('{"type":"roster","version":1}'), /missing field 'room'|missing field 'members'/);
  assert.throws(() => decodeControl("[1]"), /not a JSON object/);
  assert.throws(() => decodeControl('{"type":"nope"}'), /unknown control message type "nope"/);
  assert.throws(() => decodeControl("x".repeat(70000)),
    (e) => e.code === CloseCode.MESSAGE_TOO_BIG);
});
