// GridRenderer: the room's tiles drawn with a few instanced draws per frame, however many
// avatars there are (the WebGL 2 counterpart of client_py's GridRenderer), straight onto
// the stage's canvas. Every avatar's images live in TEXTURE_2D_ARRAYs (one layer per
// avatar, shrunk by a power of two to what the tiles can show: gridmath.textureFactor),
// its fitted UVs in a float texture; a frame writes only the tiles it redraws: their
// animated UVs (one float texture row each) and one instance record each. Three passes:
// each tile's cell (its backdrop, or transparency, and the far depth: the clear), the
// pupil layer of the eye triangles, then the face layer in one draw per feature variant
// (closed eyes, wrinkles, open mouth: each face pays only for what it shows). Each pass
// computes what FaceRenderer (renderer.js) computes for one tile in its viewport: the
// same matrices, face.frag's arithmetic (its mouth_interior is taken from the served
// face.frag, not copied), the backdrop quad's perspective texturing, and the cell's
// edges cut as a viewport cuts them.
import { mvp, toGL } from "../camera.js";
import {
  BACKDROP_EXTENT, BACKDROP_FOLLOW, BACKDROP_Z, BACKDROP_ZOOM, LOOK_MIN, MOUTH_MIN, RECESS,
  backdropQuad, drawnHead, lipColour, mouthUniforms, rimWeights,
} from "./renderer.js";
import { createBuffer } from "./geometry.js";
import { backdropMap, textureFactor, variantOf, VARIANTS } from "./gridmath.js";
import { createProgram, ShaderError, uniformLocations } from "./shader.js";

const KINDS = ["texture", "closed", "pupil", "eyeball", "wrinkles", "mouth_open", "backdrop"];
const UNIT = { texture: 0, closed: 1, pupil: 2, eyeball: 3, wrinkles: 4, mouth_open: 5, backdrop: 6 };
const UV_UNIT = 7;
const BASE_UNIT = 8;
const FACE_VEC4 = 11; // instance vec4s of the face passes
const CELL_VEC4 = 6; // of the cell pass

const drawn = (w) => (w >= LOOK_MIN ? w : 0);

function zoomed(m, zoom) {
  const out = Float64Array.from(m);
  for (let k = 0; k < 8; k++) out[k] *= zoom;
  return out;
}

/** face.frag's mouth_interior(), cut from the served source. */
export function mouthInteriorSource(faceFrag) {
  const start = faceFrag.indexOf("vec3 mouth_interior(");
  const end = faceFrag.indexOf("\n}\n", start);
  if (start < 0 || end < 0) throw new ShaderError("face.frag has no mouth_interior() to share with the room grid");
  return faceFrag.slice(start, end + 3);
}

const FACE_VERT = `
layout(location = 0) in vec3 a_pos;
layout(location = 1) in vec3 a_swell;
layout(location = 2) in float a_rim;
layout(location = 3) in vec4 i_m0;     // model-view-projection, columns
layout(location = 4) in vec4 i_m1;
layout(location = 5) in vec4 i_m2;
layout(location = 6) in vec4 i_m3;
layout(location = 7) in vec4 i_cell;   // cell x, y (window px, bottom left), size, unused
layout(location = 8) in vec4 i_look;   // swell, wrinkle, closed L, closed R
layout(location = 9) in vec4 i_extra;  // pupil offset u, v; texture layer; row of u_uv
layout(location = 10) in vec4 i_mouth_a;
layout(location = 11) in vec4 i_mouth_b;
layout(location = 12) in vec4 i_mouth_c; // open (0..1), lip colour
layout(location = 13) in vec4 i_mouth_d; // mouth-photo on, over a backdrop, wrinkles on, unused
uniform highp sampler2D u_uv;    // RG32F: animated UVs, a row per drawn tile
uniform highp sampler2D u_base;  // RG32F: fitted UVs, a row per texture layer
uniform vec2 u_canvas;
uniform float u_recess;
out vec2 v_uv;
out vec2 v_base;
out float v_x;
out float v_rim;
flat out vec4 v_cell;
flat out vec4 v_look;
flat out vec4 v_extra;
flat out vec4 v_mouth_a;
flat out vec4 v_mouth_b;
flat out vec4 v_mouth_c;
flat out vec4 v_mouth_d;

void main() {
    int layer = int(i_extra.z);
    vec3 p = a_pos + i_look.x * a_swell;
    vec2 base = texelFetch(u_base, ivec2(gl_VertexID, layer), 0).rg;
    v_base = base;
#ifdef PUPIL
    p.z -= u_recess;
    v_uv = base + i_extra.xy;
#else
    v_uv = texelFetch(u_uv, ivec2(gl_VertexID, int(i_extra.w)), 0).rg;
#endif
    v_x = a_pos.x;
    v_rim = a_rim;
    v_cell = i_cell;
    v_look = i_look;
    v_extra = i_extra;
    v_mouth_a = i_mouth_a;
    v_mouth_b = i_mouth_b;
    v_mouth_c = i_mouth_c;
    v_mouth_d = i_mouth_d;
    vec4 c = mat4(i_m0, i_m1, i_m2, i_m3) * vec4(p, 1.0);
    // the cell's viewport: its NDC squeezed into the cell's place on the canvas
    vec2 half_ = i_cell.zz / u_canvas;
    vec2 centre = (i_cell.xy + 0.5 * i_cell.zz) / u_canvas * 2.0 - 1.0;
    gl_Position = vec4(c.xy * half_ + centre * c.w, c.z, c.w);
}
`;

const FACE_FRAG = (mouthInterior) => `
uniform highp sampler2DArray u_face;
uniform highp sampler2DArray u_closed;
uniform highp sampler2DArray u_pupil;
uniform highp sampler2DArray u_eyeball;
uniform highp sampler2DArray u_wrinkles;
uniform highp sampler2DArray u_mouth_photo;
uniform int u_masking;
in vec2 v_uv;
in vec2 v_base;
in float v_x;
in float v_rim;
flat in vec4 v_cell;
flat in vec4 v_look;
flat in vec4 v_extra;
flat in vec4 v_mouth_a;
flat in vec4 v_mouth_b;
flat in vec4 v_mouth_c;
flat in vec4 v_mouth_d;
out vec4 o_color;

${mouthInterior}

void main() {
    float layer = v_extra.z;
    float edge = v_mouth_d.y > 0.5 ? smoothstep(0.0, 1.0, v_rim) : 1.0;
#ifdef PUPIL
    vec3 ball = texture(u_eyeball, vec3(v_base, layer)).rgb;
    vec4 iris = texture(u_pupil, vec3(v_uv, layer));
    o_color = vec4(mix(ball, iris.rgb, iris.a), edge);
#else
    vec2 t = v_uv;
#ifdef MOUTH
    float fw = max(fwidth(v_uv.y), 1e-6);
    float inner = 0.0;
    float d = 0.0;
    float g = 0.0;
    float xm = 0.0;
    if (v_mouth_c.x > 0.0) {
        xm = (t.x - v_mouth_a.x) / v_mouth_a.z;
        float line = v_mouth_a.y + v_mouth_a.w * xm * xm + v_mouth_b.x * xm;
        g = v_mouth_c.x * v_mouth_b.y * max(1.0 - xm * xm, 0.0);
        d = t.y - line;
        if (g > 0.0 && d > -fw) {
            inner = clamp(d / fw + 0.5, 0.0, 1.0) * clamp((g - d) / fw + 0.5, 0.0, 1.0);
            float f = 1.0 - smoothstep(v_mouth_b.z, v_mouth_b.w, max(d - g, 0.0));
            t.y -= g * f * smoothstep(-fw, fw, d);
        }
    }
#endif
    vec4 open = texture(u_face, vec3(t, layer));
    vec3 rgb = open.rgb;
    float c = 0.0;
#ifdef CLOSED
    vec3 shut = texture(u_closed, vec3(t, layer)).rgb;
    c = mix(v_look.w, v_look.z, smoothstep(-0.02, 0.02, v_x));
    rgb = mix(rgb, shut, c);
#endif
#ifdef WRINKLE
    vec4 wr = texture(u_wrinkles, vec3(t, layer));
    rgb = mix(rgb, wr.rgb, v_look.y * wr.a);
#endif
    float a = u_masking == 1 ? mix(open.a, 1.0, c) : 1.0;
#ifdef MOUTH
    if (inner > 0.0) {
        vec3 inside = v_mouth_d.x > 0.5 ? textureLod(u_mouth_photo, vec3(v_uv, layer), 0.0).rgb
                                        : mouth_interior(d, g, xm, v_mouth_c.yzw, v_mouth_b.y, fw);
        rgb = mix(rgb, inside, inner);
        a = mix(a, 1.0, inner);
    }
#endif
    o_color = vec4(rgb, a * edge);
#endif
    // the cell's edges, as its viewport would cut them (last: derivatives above stay defined)
    vec2 q = gl_FragCoord.xy - v_cell.xy;
    if (q.x < 0.0 || q.y < 0.0 || q.x >= v_cell.z || q.y >= v_cell.z) discard;
}
`;

const CELL_VERT = `
layout(location = 0) in vec2 a_corner;
layout(location = 1) in vec4 i_cell;  // x, y (window px, bottom left), size, backdrop layer (-1: none)
layout(location = 2) in vec4 i_h0;    // cell NDC -> quad [s, t, 1] / w (rows)
layout(location = 3) in vec4 i_h1;
layout(location = 4) in vec4 i_h2;
layout(location = 5) in vec4 i_uv;    // the quad's corner-0 UV; its UV step along s
layout(location = 6) in vec4 i_uv2;   // its UV step along t
uniform vec2 u_canvas;
out vec3 v_h;
flat out vec4 v_cell;
flat out vec4 v_uv;
flat out vec2 v_uv2;

void main() {
    vec3 ndc = vec3(a_corner * 2.0 - 1.0, 1.0);
    v_h = vec3(dot(i_h0.xyz, ndc), dot(i_h1.xyz, ndc), dot(i_h2.xyz, ndc));
    v_cell = i_cell;
    v_uv = i_uv;
    v_uv2 = i_uv2.xy;
    vec2 px = i_cell.xy + a_corner * i_cell.z;
    gl_Position = vec4(px / u_canvas * 2.0 - 1.0, 1.0, 1.0); // depth 1: the clear's
}
`;

const CELL_FRAG = `
uniform highp sampler2DArray u_backdrop_image;
in vec3 v_h;
flat in vec4 v_cell;
flat in vec4 v_uv;
flat in vec2 v_uv2;
out vec4 o_color;

void main() {
    o_color = vec4(0.0);
    if (v_cell.w >= 0.0 && v_h.z > 0.0) {
        vec2 st = v_h.xy / v_h.z;
        if (st.x >= 0.0 && st.y >= 0.0 && st.x <= 1.0 && st.y <= 1.0) {
            vec2 uv = v_uv.xy + st.x * v_uv.zw + st.y * v_uv2;
            o_color = vec4(texture(u_backdrop_image, vec3(uv, v_cell.w)).rgb, 1.0);
        }
    }
}
`;

function defines(mask) {
  return (mask & 1 ? "#define CLOSED\n" : "") + (mask & 2 ? "#define WRINKLE\n" : "")
    + (mask & 4 ? "#define MOUTH\n" : "");
}

export class GridRenderer {
  /** `shaders` as FaceRenderer takes them (face.frag supplies mouth_interior). */
  constructor(gl, mesh, shaders) {
    this.gl = gl;
    this.mesh = mesh;
    const mouth = mouthInteriorSource(shaders.frag);
    const prog = (defs) => {
      const p = createProgram(gl, defs + FACE_VERT, defs + FACE_FRAG(mouth));
      return { p, u: uniformLocations(gl, p) };
    };
    this.faces = Array.from({ length: VARIANTS }, (_, mask) => prog(defines(mask)));
    this.pupils = prog("#define PUPIL\n");
    const cp = createProgram(gl, CELL_VERT, CELL_FRAG);
    this.cell = { p: cp, u: uniformLocations(gl, cp) };
    for (const { p, u } of [...this.faces, this.pupils]) {
      gl.useProgram(p);
      const set = (name, unit) => { if (u[name]) gl.uniform1i(u[name], unit); };
      set("u_face", UNIT.texture);
      set("u_closed", UNIT.closed);
      set("u_pupil", UNIT.pupil);
      set("u_eyeball", UNIT.eyeball);
      set("u_wrinkles", UNIT.wrinkles);
      set("u_mouth_photo", UNIT.mouth_open);
      set("u_uv", UV_UNIT);
      set("u_base", BASE_UNIT);
      if (u.u_recess) gl.uniform1f(u.u_recess, RECESS);
    }
    gl.useProgram(cp);
    gl.uniform1i(this.cell.u.u_backdrop_image, UNIT.backdrop);
    // the mesh: positions, swell, rim; the eye triangles and all triangles
    const V = mesh.vertexCount;
    this.V = V;
    this.meshVbo = [
      createBuffer(gl, Float32Array.from(mesh.vertices)),
      createBuffer(gl, Float32Array.from(mesh.swell)),
      createBuffer(gl, Float32Array.from(rimWeights(mesh))),
    ];
    this.faceIbo = createBuffer(gl, mesh.triangles, gl.ELEMENT_ARRAY_BUFFER);
    this.eyeIbo = createBuffer(gl, mesh.eyeIndex, gl.ELEMENT_ARRAY_BUFFER);
    this.inst = gl.createBuffer();
    this.cellInst = gl.createBuffer();
    this.faceVao = this.meshVao(this.faceIbo);
    this.eyeVao = this.meshVao(this.eyeIbo);
    this.corners = createBuffer(gl, Float32Array.of(0, 0, 1, 0, 0, 1, 1, 1));
    this.cellVao = gl.createVertexArray();
    gl.bindVertexArray(this.cellVao);
    gl.bindBuffer(gl.ARRAY_BUFFER, this.corners);
    gl.enableVertexAttribArray(0);
    gl.vertexAttribPointer(0, 2, gl.FLOAT, false, 0, 0);
    this.pointInstances(this.cellVao, this.cellInst, 1, CELL_VEC4, 0);
    gl.bindVertexArray(null);
    this.maxLayers = gl.getParameter(gl.MAX_ARRAY_TEXTURE_LAYERS);
    this.factor = 0;
    this.capacity = 0;
    this.arrays = null;
    this.baseTex = null;
    this.layers = new Map(); // layer -> avatar (see upload)
    this.rows = 0;
    this.uvTex = null;
    this.scratch = { inst: new Float32Array(0), cell: new Float32Array(0), uv: new Float32Array(0) };
    const [tw, th] = mesh.textureSize;
    this.textureSize = [tw, th];
    this.quadUv = null;
    this.setFactor(1);
    this.draws = 0; // draw calls of the last frame
  }

  meshVao(ibo) {
    const gl = this.gl;
    const vao = gl.createVertexArray();
    gl.bindVertexArray(vao);
    [3, 3, 1].forEach((size, loc) => {
      gl.bindBuffer(gl.ARRAY_BUFFER, this.meshVbo[loc]);
      gl.enableVertexAttribArray(loc);
      gl.vertexAttribPointer(loc, size, gl.FLOAT, false, 0, 0);
    });
    this.pointInstances(vao, this.inst, 3, FACE_VEC4, 0);
    gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, ibo);
    gl.bindVertexArray(null);
    return vao;
  }

  /** Point `vao`'s instance attributes (vec4s from location `first`) at instance `from`. */
  pointInstances(vao, buffer, first, count, from) {
    const gl = this.gl;
    gl.bindVertexArray(vao);
    gl.bindBuffer(gl.ARRAY_BUFFER, buffer);
    const stride = count * 16;
    for (let k = 0; k < count; k++) {
      gl.enableVertexAttribArray(first + k);
      gl.vertexAttribPointer(first + k, 4, gl.FLOAT, false, stride, from * stride + k * 16);
      gl.vertexAttribDivisor(first + k, 1);
    }
  }

  /** Shrink the textures by `factor` (a power of two); re-uploads every avatar. */
  setFactor(factor) {
    if (factor === this.factor) return;
    this.factor = factor;
    this.allocate(Math.max(4, this.capacity));
  }

  /** Keep textures shrunk for `tileSize`-pixel tiles (gridmath.textureFactor). */
  fitTiles(tileSize) {
    this.setFactor(textureFactor(this.textureSize[0], tileSize));
  }

  allocate(capacity) {
    const gl = this.gl;
    if (capacity > this.maxLayers) throw new RangeError(`the room grid holds at most ${this.maxLayers} faces`);
    if (this.arrays) for (const t of Object.values(this.arrays)) gl.deleteTexture(t);
    if (this.baseTex) gl.deleteTexture(this.baseTex);
    this.capacity = capacity;
    const [w, h] = this.textureSize.map((v) => Math.max(1, Math.floor(v / this.factor)));
    this.arraySize = [w, h];
    this.arrays = {};
    for (const kind of KINDS) {
      const t = gl.createTexture();
      gl.bindTexture(gl.TEXTURE_2D_ARRAY, t);
      gl.texStorage3D(gl.TEXTURE_2D_ARRAY, 1, gl.RGBA8, w, h, capacity);
      gl.texParameteri(gl.TEXTURE_2D_ARRAY, gl.TEXTURE_MIN_FILTER, gl.LINEAR);
      gl.texParameteri(gl.TEXTURE_2D_ARRAY, gl.TEXTURE_MAG_FILTER, gl.LINEAR);
      gl.texParameteri(gl.TEXTURE_2D_ARRAY, gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE);
      gl.texParameteri(gl.TEXTURE_2D_ARRAY, gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE);
      this.arrays[kind] = t;
    }
    gl.bindTexture(gl.TEXTURE_2D_ARRAY, null);
    this.baseTex = this.floatTexture(this.V, capacity);
    for (const avatar of this.layers.values()) this.write(avatar);
  }

  floatTexture(width, height) {
    const gl = this.gl;
    const t = gl.createTexture();
    gl.bindTexture(gl.TEXTURE_2D, t);
    gl.texStorage2D(gl.TEXTURE_2D, 1, gl.RG32F, width, height);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.NEAREST);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.NEAREST);
    gl.bindTexture(gl.TEXTURE_2D, null);
    return t;
  }

  /** Put a bundle (bundle.js loadBundle) in the arrays -> the avatar the stage draws. */
  upload(bundle) {
    let layer = 0;
    while (this.layers.has(layer)) layer += 1;
    if (layer >= this.capacity) this.allocate(Math.min(this.maxLayers, Math.max(layer + 1, this.capacity * 2)));
    const uv = bundle.uvset.uv;
    const [mouthA, mouthB] = mouthUniforms(this.mesh, uv, bundle.uvset.ipdUv[1]);
    let backdrop = null;
    if (bundle.backdrop) {
      const q = backdropQuad(this.mesh, uv);
      const c = (k) => [q[5 * k + 3], q[5 * k + 4]];
      const [c0, c1, c2] = [c(0), c(1), c(2)];
      backdrop = [c0[0], c0[1], c1[0] - c0[0], c1[1] - c0[1], c2[0] - c0[0], c2[1] - c0[1]];
    }
    const avatar = {
      bundle, layer, mouthA, mouthB, backdrop,
      lip: lipColour(this.mesh, uv, bundle.texture),
      wrinkles: Boolean(bundle.wrinkles), mouthPhoto: Boolean(bundle.mouth_open),
    };
    this.layers.set(layer, avatar);
    this.write(avatar);
    return avatar;
  }

  /** (Re)write an avatar's layer: each image through a mip chain (box averages) to the
   * arrays' size, and its fitted UVs. */
  write(avatar) {
    const gl = this.gl;
    const { bundle, layer } = avatar;
    const [w, h] = this.arraySize;
    const read = gl.createFramebuffer();
    const draw = gl.createFramebuffer();
    gl.pixelStorei(gl.UNPACK_FLIP_Y_WEBGL, false);
    gl.pixelStorei(gl.UNPACK_PREMULTIPLY_ALPHA_WEBGL, false);
    gl.pixelStorei(gl.UNPACK_COLORSPACE_CONVERSION_WEBGL, gl.NONE);
    gl.pixelStorei(gl.UNPACK_ALIGNMENT, 1);
    for (const kind of KINDS) {
      const img = bundle[kind];
      if (!img) continue;
      if (img.width === w && img.height === h) {
        gl.bindTexture(gl.TEXTURE_2D_ARRAY, this.arrays[kind]);
        gl.texSubImage3D(gl.TEXTURE_2D_ARRAY, 0, 0, 0, layer, w, h, 1, gl.RGBA, gl.UNSIGNED_BYTE, img.data);
        continue;
      }
      // the level whose size is the nearest at or above the arrays', blitted (scaled) in
      let level = 0;
      while ((img.width >> (level + 1)) >= w && (img.height >> (level + 1)) >= h) level += 1;
      const levels = level + 1;
      const tmp = gl.createTexture();
      gl.bindTexture(gl.TEXTURE_2D, tmp);
      gl.texStorage2D(gl.TEXTURE_2D, levels, gl.RGBA8, img.width, img.height);
      gl.texSubImage2D(gl.TEXTURE_2D, 0, 0, 0, img.width, img.height, gl.RGBA, gl.UNSIGNED_BYTE, img.data);
      if (levels > 1) gl.generateMipmap(gl.TEXTURE_2D);
      gl.bindFramebuffer(gl.READ_FRAMEBUFFER, read);
      gl.framebufferTexture2D(gl.READ_FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.TEXTURE_2D, tmp, level);
      gl.bindFramebuffer(gl.DRAW_FRAMEBUFFER, draw);
      gl.framebufferTextureLayer(gl.DRAW_FRAMEBUFFER, gl.COLOR_ATTACHMENT0, this.arrays[kind], 0, layer);
      const sw = Math.max(1, img.width >> level);
      const sh = Math.max(1, img.height >> level);
      gl.blitFramebuffer(0, 0, sw, sh, 0, 0, w, h, gl.COLOR_BUFFER_BIT, sw === w && sh === h ? gl.NEAREST : gl.LINEAR);
      gl.bindFramebuffer(gl.READ_FRAMEBUFFER, null);
      gl.bindFramebuffer(gl.DRAW_FRAMEBUFFER, null);
      gl.deleteTexture(tmp);
    }
    gl.deleteFramebuffer(read);
    gl.deleteFramebuffer(draw);
    gl.bindTexture(gl.TEXTURE_2D_ARRAY, null);
    gl.bindTexture(gl.TEXTURE_2D, this.baseTex);
    gl.texSubImage2D(gl.TEXTURE_2D, 0, 0, layer, this.V, 1, gl.RG, gl.FLOAT, Float32Array.from(bundle.uvset.uv));
    gl.bindTexture(gl.TEXTURE_2D, null);
  }

  /** Free an avatar's layer for the next upload. */
  release(avatar) {
    if (this.layers.get(avatar.layer) === avatar) this.layers.delete(avatar.layer);
  }

  ensureRows(n) {
    if (n <= this.rows) return;
    const gl = this.gl;
    if (this.uvTex) gl.deleteTexture(this.uvTex);
    this.rows = Math.max(n, this.rows * 2, 16);
    this.uvTex = this.floatTexture(this.V, this.rows);
    this.scratch = {
      inst: new Float32Array(this.rows * FACE_VEC4 * 4),
      cell: new Float32Array(this.rows * CELL_VEC4 * 4),
      uv: new Float32Array(this.rows * this.V * 2),
    };
  }

  /** Draw `items` [{avatar, geometry, rect: [x, y, size] (window px, bottom left)}] onto the
   * bound framebuffer of `width`×`height`; each item's cell is overwritten whole (nothing
   * outside the cells is touched). */
  draw(items, width, height, { masking = true, backdrop = true } = {}) {
    const gl = this.gl;
    const n = items.length;
    this.draws = 0;
    if (!n) return;
    this.ensureRows(n);
    const { inst, cell, uv } = this.scratch;
    const V = this.V;
    // sort by variant: one face draw per variant in use
    const keyed = items.map((it) => {
      const g = it.geometry;
      const closed = [drawn(g.closed[0]), drawn(g.closed[1])];
      const wrinkle = drawn(g.wrinkle);
      const m = g.mouth ?? 0;
      const mouth = m >= MOUTH_MIN ? m : 0;
      return { it, closed, wrinkle, mouth, mask: variantOf(closed, wrinkle, mouth, it.avatar.wrinkles) };
    });
    keyed.sort((a, b) => a.mask - b.mask);
    const cy = this.mesh.camera.centre_y;
    keyed.forEach(({ it, closed, wrinkle, mouth }, row) => {
      const { avatar, geometry: g, rect } = it;
      const head = drawnHead(g.head);
      const behind = backdrop && avatar.backdrop !== null;
      const m = toGL(zoomed(mvp(this.mesh, head), behind ? BACKDROP_ZOOM : 1));
      const o = row * FACE_VEC4 * 4;
      inst.set(m, o);
      inst.set([rect[0], rect[1], rect[2], 0], o + 16);
      inst.set([g.swell, wrinkle, closed[0], closed[1]], o + 20);
      inst.set([g.pupilOffset[0], g.pupilOffset[1], avatar.layer, row], o + 24);
      inst.set(avatar.mouthA, o + 28);
      inst.set(avatar.mouthB, o + 32);
      inst.set([mouth, ...avatar.lip], o + 36);
      inst.set([avatar.mouthPhoto ? 1 : 0, behind ? 1 : 0, 0, 0], o + 40);
      uv.set(g.uv, row * V * 2);
      const c = row * CELL_VEC4 * 4;
      cell.fill(0, c, c + CELL_VEC4 * 4);
      cell.set([rect[0], rect[1], rect[2], behind ? avatar.layer : -1], c);
      if (behind) {
        const follow = head.map((v) => v * BACKDROP_FOLLOW);
        const bm = zoomed(mvp(this.mesh, follow), BACKDROP_ZOOM);
        const h = backdropMap(bm, BACKDROP_EXTENT, cy, BACKDROP_Z);
        cell.set([h[0], h[1], h[2], 0, h[3], h[4], h[5], 0, h[6], h[7], h[8], 0], c + 4);
        cell.set(avatar.backdrop, c + 16);
      }
    });
    gl.bindBuffer(gl.ARRAY_BUFFER, this.inst);
    gl.bufferData(gl.ARRAY_BUFFER, inst.subarray(0, n * FACE_VEC4 * 4), gl.STREAM_DRAW);
    gl.bindBuffer(gl.ARRAY_BUFFER, this.cellInst);
    gl.bufferData(gl.ARRAY_BUFFER, cell.subarray(0, n * CELL_VEC4 * 4), gl.STREAM_DRAW);
    gl.bindBuffer(gl.ARRAY_BUFFER, null);
    gl.activeTexture(gl.TEXTURE0 + UV_UNIT);
    gl.bindTexture(gl.TEXTURE_2D, this.uvTex);
    gl.pixelStorei(gl.UNPACK_ALIGNMENT, 4);
    gl.texSubImage2D(gl.TEXTURE_2D, 0, 0, 0, V, n, gl.RG, gl.FLOAT, uv.subarray(0, n * V * 2));
    gl.activeTexture(gl.TEXTURE0 + BASE_UNIT);
    gl.bindTexture(gl.TEXTURE_2D, this.baseTex);
    for (const kind of KINDS) {
      gl.activeTexture(gl.TEXTURE0 + UNIT[kind]);
      gl.bindTexture(gl.TEXTURE_2D_ARRAY, this.arrays[kind]);
    }
    gl.viewport(0, 0, width, height);
    gl.disable(gl.SCISSOR_TEST);
    // 1. the cells: backdrop or transparency, depth 1 (a clear of each cell, and its backdrop)
    gl.useProgram(this.cell.p);
    gl.uniform2f(this.cell.u.u_canvas, width, height);
    gl.disable(gl.BLEND);
    gl.enable(gl.DEPTH_TEST);
    gl.depthFunc(gl.ALWAYS);
    gl.depthMask(true);
    gl.bindVertexArray(this.cellVao);
    gl.drawArraysInstanced(gl.TRIANGLE_STRIP, 0, 4, n);
    this.draws += 1;
    // 2. the pupil layer (blending is exact where alpha is 1: off a backdrop)
    gl.depthFunc(gl.LESS);
    gl.enable(gl.BLEND);
    gl.blendFuncSeparate(gl.SRC_ALPHA, gl.ONE_MINUS_SRC_ALPHA, gl.ONE, gl.ONE_MINUS_SRC_ALPHA);
    if (masking) {
      gl.useProgram(this.pupils.p);
      gl.uniform2f(this.pupils.u.u_canvas, width, height);
      this.pointInstances(this.eyeVao, this.inst, 3, FACE_VEC4, 0);
      gl.drawElementsInstanced(gl.TRIANGLES, this.mesh.eyeIndex.length, gl.UNSIGNED_INT, 0, n);
      this.draws += 1;
    }
    // 3. the face layer, a draw per variant
    let first = 0;
    while (first < n) {
      const mask = keyed[first].mask;
      let end = first;
      while (end < n && keyed[end].mask === mask) end += 1;
      const { p, u } = this.faces[mask];
      gl.useProgram(p);
      gl.uniform2f(u.u_canvas, width, height);
      if (u.u_masking) gl.uniform1i(u.u_masking, masking ? 1 : 0);
      this.pointInstances(this.faceVao, this.inst, 3, FACE_VEC4, first);
      gl.drawElementsInstanced(gl.TRIANGLES, this.mesh.triangles.length, gl.UNSIGNED_INT, 0, end - first);
      this.draws += 1;
      first = end;
    }
    gl.bindVertexArray(null);
    gl.disable(gl.BLEND);
    gl.disable(gl.DEPTH_TEST);
    gl.depthFunc(gl.LESS);
  }
}
