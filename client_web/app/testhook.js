// window.mienTest: what the browser tests drive. Renders a settled state of an avatar on
// a canvas of its own (size × size) and returns its RGBA pixels, rows top-first, as base64
// — the same framing as the Python renderer's PIL image, for pixel-parity checks.
import { state } from "../animation.js";
import { loadBundle } from "../bundle.js";
import { createContext, FaceRenderer, readPixels } from "../gl/renderer.js";

function toBase64(bytes) {
  let s = "";
  for (let i = 0; i < bytes.length; i += 0x8000) {
    s += String.fromCharCode(...bytes.subarray(i, i + 0x8000));
  }
  return btoa(s);
}

export function installTestHook(getFace, extra = {}) {
  const avatars = new Map();
  let canvas = null;
  let gl = null;
  let renderer = null;

  async function ensure(size) {
    const face = await getFace();
    if (!canvas) {
      canvas = document.createElement("canvas");
      canvas.id = "mien-test-canvas";
      canvas.style.display = "none";
      document.body.append(canvas);
      gl = createContext(canvas);
      renderer = new FaceRenderer(gl, face.mesh, face.shaders);
    }
    if (canvas.width !== size) canvas.width = canvas.height = size;
    return face;
  }

  window.mienTest = {
    ...extra,
    /** Load a bundle from asset URLs; returns its handle. */
    async loadAvatar(assets, handle = "avatar") {
      const face = await ensure(256);
      const bundle = await loadBundle(assets, face.mesh);
      if (avatars.has(handle)) renderer.release(avatars.get(handle));
      avatars.set(handle, renderer.upload(bundle));
      return handle;
    },
    /** Render a settled state {expressions, eyes, gaze, head, wrinkle}; -> base64 RGBA. */
    async render(st = {}, { size = 256, masking = true, handle = "avatar" } = {}) {
      const face = await ensure(size);
      const avatar = avatars.get(handle);
      if (!avatar) throw new Error(`no avatar '${handle}' loaded`);
      const uvs = avatar.bundle.uvset;
      const geo = face.evaluator.evaluate(state(face.lib, st), uvs.uv, uvs.ipdUv);
      gl.bindFramebuffer(gl.FRAMEBUFFER, null);
      renderer.draw(avatar, geo, [0, 0, size, size], { masking });
      return toBase64(readPixels(gl, [0, 0, size, size]));
    },
  };
  return window.mienTest;
}
