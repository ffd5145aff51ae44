// FaceRenderer: draws one avatar exactly as face/mien_face/render/renderer.py does —
// clear to transparent, depth test, the pupil layer (eye triangles only, recessed, no
// blend), then the holed face layer blended over it (per-eye closed-eye cross-fade,
// wrinkle blend, cheek morph, head pose). Owns every GL object it creates; `gl` is passed in.
import { mvp, toGL } from "../camera.js";
import { createBuffer, createVertexArray, updateBuffer } from "./geometry.js";
import { createProgram, uniformLocations } from "./shader.js";
import { bindTextures, blankTexture, createTexture } from "./texture.js";

export const RECESS = 0.035;
const SAMPLERS = ["u_face", "u_closed", "u_pupil", "u_eyeball", "u_wrinkles"];

export class FaceRenderer {
  /** `shaders` {vert, frag}: the shared sources (see gl/shader.js loadShaderSources). */
  constructor(gl, mesh, shaders) {
    this.gl = gl;
    this.mesh = mesh;
    this.program = createProgram(gl, shaders.vert, shaders.frag);
    this.u = uniformLocations(gl, this.program);
    this.pos = createBuffer(gl, Float32Array.from(mesh.vertices));
    this.swell = createBuffer(gl, Float32Array.from(mesh.swell));
    this.uv = createBuffer(gl, new Float32Array(mesh.vertexCount * 2), gl.ARRAY_BUFFER, gl.DYNAMIC_DRAW);
    this.ibo = createBuffer(gl, mesh.triangles, gl.ELEMENT_ARRAY_BUFFER);
    this.eyeIbo = createBuffer(gl, mesh.eyeIndex, gl.ELEMENT_ARRAY_BUFFER);
    this.blank = blankTexture(gl);
    gl.useProgram(this.program);
    SAMPLERS.forEach((name, i) => gl.uniform1i(this.u[name], i));
  }

  /** Put a bundle (see bundle.js loadBundle) on the GPU. */
  upload(bundle) {
    const gl = this.gl;
    const base = createBuffer(gl, Float32Array.from(bundle.uvset.uv));
    const attrs = [
      { name: "a_pos", buffer: this.pos, size: 3 },
      { name: "a_swell", buffer: this.swell, size: 3 },
      { name: "a_base", buffer: base, size: 2 },
      { name: "a_uv", buffer: this.uv, size: 2 },
    ];
    const wrinkles = bundle.wrinkles ? createTexture(gl, bundle.wrinkles) : null;
    return {
      bundle,
      base,
      textures: [
        createTexture(gl, bundle.texture),
        createTexture(gl, bundle.closed),
        createTexture(gl, bundle.pupil),
        createTexture(gl, bundle.eyeball),
        wrinkles ?? this.blank,
      ],
      ownWrinkles: wrinkles,
      faceVao: createVertexArray(gl, this.program, attrs, this.ibo),
      eyeVao: createVertexArray(gl, this.program, attrs, this.eyeIbo),
    };
  }

  /** Draw `geometry` (animation.js evaluate) of `avatar` into the bound framebuffer's
   * viewport [x, y, w, h] (GL coordinates, origin bottom left). */
  draw(avatar, geometry, viewport, { masking = true, clear = true } = {}) {
    const gl = this.gl;
    const u = this.u;
    updateBuffer(gl, this.uv, Float32Array.from(geometry.uv));
    gl.viewport(...viewport);
    if (clear) {
      gl.enable(gl.SCISSOR_TEST);
      gl.scissor(...viewport);
      gl.clearColor(0, 0, 0, 0);
      gl.clearDepth(1);
      gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
      gl.disable(gl.SCISSOR_TEST);
    }
    gl.useProgram(this.program);
    gl.uniformMatrix4fv(u.u_mvp, false, toGL(mvp(this.mesh, geometry.head)));
    gl.uniform1f(u.u_swell, geometry.swell);
    gl.uniform2f(u.u_pupil_offset, geometry.pupilOffset[0], geometry.pupilOffset[1]);
    gl.uniform1f(u.u_recess, RECESS);
    gl.uniform1i(u.u_masking, masking ? 1 : 0);
    gl.uniform2f(u.u_closed_lr, geometry.closed[0], geometry.closed[1]);
    gl.uniform1f(u.u_wrinkle, geometry.wrinkle);
    gl.enable(gl.DEPTH_TEST);
    gl.depthFunc(gl.LESS);
    gl.depthMask(true);
    bindTextures(gl, avatar.textures);
    const n = (vao, count) => {
      gl.bindVertexArray(vao);
      gl.drawElements(gl.TRIANGLES, count, gl.UNSIGNED_INT, 0);
    };
    if (masking) {
      gl.disable(gl.BLEND);
      gl.uniform1i(u.u_layer, 0);
      n(avatar.eyeVao, this.mesh.eyeIndex.length);
    }
    gl.enable(gl.BLEND);
    gl.blendFuncSeparate(gl.SRC_ALPHA, gl.ONE_MINUS_SRC_ALPHA, gl.ONE, gl.ONE_MINUS_SRC_ALPHA);
    gl.uniform1i(u.u_layer, 1);
    n(avatar.faceVao, this.mesh.triangles.length);
    gl.bindVertexArray(null);
  }

  /** Free one avatar's GL objects. */
  release(avatar) {
    const gl = this.gl;
    gl.deleteBuffer(avatar.base);
    avatar.textures.slice(0, 4).forEach((t) => gl.deleteTexture(t));
    if (avatar.ownWrinkles) gl.deleteTexture(avatar.ownWrinkles);
    gl.deleteVertexArray(avatar.faceVao);
    gl.deleteVertexArray(avatar.eyeVao);
  }
}

/** A WebGL 2 context set up as the renderer expects (no antialiasing, straight alpha,
 * readable after drawing). Throws with a clear message when WebGL 2 is missing. */
export function createContext(canvas) {
  const gl = canvas.getContext("webgl2", {
    antialias: false, premultipliedAlpha: false, preserveDrawingBuffer: true,
    alpha: true, depth: true, stencil: false,
  });
  if (!gl) throw new Error("This browser has no WebGL 2: the faces cannot be drawn.");
  return gl;
}

/** The RGBA pixels of a viewport, rows top-first (as PIL images are). */
export function readPixels(gl, [x, y, w, h]) {
  const data = new Uint8Array(w * h * 4);
  gl.pixelStorei(gl.PACK_ALIGNMENT, 1);
  gl.readPixels(x, y, w, h, gl.RGBA, gl.UNSIGNED_BYTE, data);
  const out = new Uint8Array(w * h * 4);
  for (let row = 0; row < h; row++) {
    out.set(data.subarray((h - 1 - row) * w * 4, (h - row) * w * 4), row * w * 4);
  }
  return out;
}
