// The room grid's arithmetic: the texture level per tile size, the settled test that
// lets an unchanged tile stay as drawn, the feature variants, and the backdrop's
// screen -> quad map (checked against projecting the quad's own corners).
import assert from "node:assert/strict";
import { readFileSync } from "node:fs";
import { test } from "node:test";

import { mvp } from "../camera.js";
import { fromDict } from "../mesh.js";
import {
  backdropMap, CLOSED, MOUTH, SETTLED, settled, TEXELS_PER_PIXEL, textureFactor, variantOf, WRINKLE,
} from "../gl/gridmath.js";
import { mouthInteriorSource } from "../gl/grid.js";

const mesh = fromDict(JSON.parse(readFileSync(new URL("../../protocol/face/mesh.json", import.meta.url))));

test("small tiles sample shrunk textures, never under TEXELS_PER_PIXEL texels a pixel", () => {
  assert.equal(TEXELS_PER_PIXEL, 2);
  assert.equal(textureFactor(512, 400), 1);
  assert.equal(textureFactor(512, 129), 1);
  assert.equal(textureFactor(512, 128), 2);
  assert.equal(textureFactor(512, 118), 2);
  assert.equal(textureFactor(512, 64), 4);
  assert.equal(textureFactor(512, 32), 8);
  assert.equal(textureFactor(512, 8), 8, "capped");
  for (let s = 16; s <= 600; s += 7) {
    const f = textureFactor(512, s);
    assert.ok(f === 1 || 512 / f >= 2 * s, `${s}px`);
  }
});

test("a tile is settled only within SETTLED of what was drawn, in every value", () => {
  const row = Float64Array.of(0.5, 0.2, 10);
  assert.ok(settled(row, Float64Array.of(0.5, 0.2 + SETTLED / 2, 10)));
  assert.ok(!settled(row, Float64Array.of(0.5, 0.2, 10 + 2 * SETTLED)));
  assert.ok(!settled(row, null), "never drawn");
  assert.ok(!settled(row, Float64Array.of(0.5, 0.2)), "another library's row");
});

test("variants: each feature only when it shows", () => {
  assert.equal(variantOf([0, 0], 0, 0, true), 0);
  assert.equal(variantOf([0, 0.3], 0, 0, false), CLOSED);
  assert.equal(variantOf([0, 0], 0.5, 0, false), 0, "no wrinkle image: nothing to blend");
  assert.equal(variantOf([0, 0], 0.5, 0, true), WRINKLE);
  assert.equal(variantOf([1, 1], 0.5, 0.2, true), CLOSED | WRINKLE | MOUTH);
});

test("the backdrop map sends the projected quad's corners to its own s, t", () => {
  const e = 3.0;
  const z = 0.3;
  const cy = mesh.camera.centre_y;
  for (const head of [[0, 0, 0], [25, -10, 5], [-30, 20, -25]]) {
    const m = mvp(mesh, head);
    for (let k = 0; k < 8; k++) m[k] *= 0.8; // the zoomed view over a backdrop
    const h = backdropMap(m, e, cy, z);
    for (const [s, t] of [[0, 0], [1, 0], [0, 1], [1, 1], [0.3, 0.7]]) {
      const p = [-e + 2 * e * s, cy - e + 2 * e * t, z, 1];
      const c = [0, 1, 3].map((r) => p.reduce((acc, v, i) => acc + m[4 * r + i] * v, 0));
      const ndc = [c[0] / c[2], c[1] / c[2], 1];
      const q = [0, 1, 2].map((r) => h[3 * r] * ndc[0] + h[3 * r + 1] * ndc[1] + h[3 * r + 2]);
      assert.ok(q[2] > 0, "in front");
      assert.ok(Math.abs(q[0] / q[2] - s) < 1e-9 && Math.abs(q[1] / q[2] - t) < 1e-9, `${head} ${s},${t}`);
    }
  }
});

test("the grid takes face.frag's mouth interior from the shared source", () => {
  const frag = readFileSync(new URL("../../face/mien_face/render/shaders/face.frag", import.meta.url), "utf8");
  const src = mouthInteriorSource(frag);
  assert.ok(src.startsWith("vec3 mouth_interior(") && src.trimEnd().endsWith("}"));
  assert.ok(!src.includes("void main"));
  assert.throws(() => mouthInteriorSource("void main() {}"), /mouth_interior/);
});
