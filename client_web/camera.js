// The camera and head pose as plain 4x4 matrices (row-major Float64Array(16), column
// vectors), the very same numbers as face/mien_face/render/camera.py: model = pose about a
// pivot behind the face, then a perspective camera on the z axis framing the mesh.

export function multiply(a, b) {
  const out = new Float64Array(16);
  for (let i = 0; i < 4; i++) {
    for (let j = 0; j < 4; j++) {
      let s = 0;
      for (let k = 0; k < 4; k++) s += a[i * 4 + k] * b[k * 4 + j];
      out[i * 4 + j] = s;
    }
  }
  return out;
}

export function perspective(fovyDeg, aspect, near, far) {
  const f = 1 / Math.tan((fovyDeg * Math.PI) / 180 / 2);
  return Float64Array.of(
    f / aspect, 0, 0, 0,
    0, f, 0, 0,
    0, 0, (far + near) / (near - far), (2 * far * near) / (near - far),
    0, 0, -1, 0,
  );
}

export function translate(x, y, z) {
  return Float64Array.of(1, 0, 0, x, 0, 1, 0, y, 0, 0, 1, z, 0, 0, 0, 1);
}

/** Yaw > 0 turns the nose to the viewer's right, pitch > 0 lifts it, roll > 0 tilts the
 * head counter-clockwise as the viewer sees it. R = Rz(roll) · Rx(-pitch) · Ry(yaw). */
export function rotation(yawDeg, pitchDeg, rollDeg) {
  const [y, p, r] = [yawDeg, -pitchDeg, rollDeg].map((v) => (v * Math.PI) / 180);
  const ry = Float64Array.of(Math.cos(y), 0, Math.sin(y), 0, 0, 1, 0, 0,
    -Math.sin(y), 0, Math.cos(y), 0, 0, 0, 0, 1);
  const rx = Float64Array.of(1, 0, 0, 0, 0, Math.cos(p), -Math.sin(p), 0,
    0, Math.sin(p), Math.cos(p), 0, 0, 0, 0, 1);
  const rz = Float64Array.of(Math.cos(r), -Math.sin(r), 0, 0, Math.sin(r), Math.cos(r), 0, 0,
    0, 0, 1, 0, 0, 0, 0, 1);
  return multiply(multiply(rz, rx), ry);
}

/** Projection · view · model for a head pose [yaw, pitch, roll] in degrees. */
export function mvp(mesh, head, aspect = 1) {
  const cam = mesh.camera;
  const cy = cam.centre_y;
  const pz = cam.pivot_z;
  let model = multiply(translate(0, -cy, 0), translate(0, cy, pz));
  model = multiply(model, rotation(head[0], head[1], head[2]));
  model = multiply(model, translate(0, -cy, -pz));
  const view = translate(0, 0, -cam.distance);
  const proj = perspective(cam.fovy_deg, aspect, 1, 20);
  return multiply(multiply(proj, view), model);
}

/** Row-major (column-vector) matrix -> the column-major Float32Array GL expects. */
export function toGL(m) {
  const out = new Float32Array(16);
  for (let i = 0; i < 4; i++) for (let j = 0; j < 4; j++) out[j * 4 + i] = m[i * 4 + j];
  return out;
}
