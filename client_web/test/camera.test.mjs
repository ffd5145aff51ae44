// The camera: head-pose rotations are orthonormal, the pose turns the way camera.py
// documents (yaw > 0: nose to the viewer's right; pitch > 0: nose up; roll > 0:
// counter-clockwise), and the mesh at rest fills the frame.
import assert from "node:assert/strict";
import { test } from "node:test";

import { multiply, mvp, rotation, toGL } from "../camera.js";
import { fromDict } from "../mesh.js";
import { loadJSON } from "./vectors.mjs";

const mesh = fromDict(loadJSON("protocol", "face", "mesh.json"));

function project(m, [x, y, z]) {
  const p = [0, 1, 2, 3].map((i) => m[i * 4] * x + m[i * 4 + 1] * y + m[i * 4 + 2] * z + m[i * 4 + 3]);
  return [p[0] / p[3], p[1] / p[3]];
}

const noseTip = () => {
  const i = mesh.raw.landmarks.nose_tip;
  return [...mesh.vertices.subarray(i * 3, i * 3 + 3)];
};

test("rotations are orthonormal", () => {
  const r = rotation(33, -12, 21);
  const rt = new Float64Array(16);
  for (let i = 0; i < 4; i++) for (let j = 0; j < 4; j++) rt[j * 4 + i] = r[i * 4 + j];
  const id = multiply(r, rt);
  for (let i = 0; i < 16; i++) assert.ok(Math.abs(id[i] - (i % 5 === 0 ? 1 : 0)) < 1e-12);
});

test("head pose turns the nose as camera.py documents", () => {
  const rest = project(mvp(mesh, [0, 0, 0]), noseTip());
  assert.ok(project(mvp(mesh, [20, 0, 0]), noseTip())[0] > rest[0] + 0.02, "yaw right");
  assert.ok(project(mvp(mesh, [0, 20, 0]), noseTip())[1] > rest[1] + 0.02, "pitch up");
  const top = [0, mesh.bbox[3], 0];
  assert.ok(project(mvp(mesh, [0, 0, 20]), top)[0] < project(mvp(mesh, [0, 0, 0]), top)[0] - 0.02,
    "roll counter-clockwise moves the forehead left");
});

test("the mesh at rest lies inside the frame and fills most of it", () => {
  const m = mvp(mesh, [0, 0, 0]);
  let lo = Infinity;
  let hi = -Infinity;
  for (let i = 0; i < mesh.vertexCount; i++) {
    const [x, y] = project(m, mesh.vertices.subarray(i * 3, i * 3 + 3));
    assert.ok(Math.abs(x) < 1 && Math.abs(y) < 1, `vertex ${i} outside the frame`);
    lo = Math.min(lo, y);
    hi = Math.max(hi, y);
  }
  assert.ok(hi - lo > 1.4, `the face spans ${hi - lo} of 2`);
});

test("toGL writes column-major order", () => {
  const m = Float64Array.from({ length: 16 }, (_, i) => i);
  assert.deepStrictEqual(Array.from(toGL(m).subarray(0, 4)), [0, 4, 8, 12]);
});
