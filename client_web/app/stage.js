// The stage: every member's face in a grid on one WebGL 2 canvas, animated locally at
// display rate (requestAnimationFrame; dt from the frame timestamps) toward the latest
// target each avatar's owner sent. Tiles are square and whole device pixels; labels are
// DOM elements laid over the canvas. Bundles load once per avatar id and are cached.
// Two ways to draw (the same pixels): "grid" (the default) draws the tiles that changed
// since the last frame with a few instanced draws (gl/grid.js), textures shrunk to what
// the tiles show, and leaves the others as they are on the canvas; "tiles" (?stage=tiles
// in the page's URL, for comparison: bench/browser_fps.py) draws every tile alone, every
// frame, with the single-avatar FaceRenderer.
import { advance, state } from "../animation.js";
import { loadBundle } from "../bundle.js";
import { GridRenderer } from "../gl/grid.js";
import { settled } from "../gl/gridmath.js";
import { createContext, FaceRenderer, readPixels } from "../gl/renderer.js";

const MAX_TILE = 320;
const MAX_TILE_BIG = 1200;
const GAP = 10;
const LABEL = 24; // CSS px under each tile for its name and bandwidth

/** Wire Fields -> [target row, gaze speed]. */
export function targetOf(lib, fields) {
  const row = state(lib, {
    expressions: fields.expressions, eyes: fields.eyes, gaze: fields.gaze,
    head: fields.head, wrinkle: fields.wrinkle, mouth: fields.mouth,
  });
  return [row, fields.gaze_speed ?? lib.gazeSpeed];
}

/** The drawing path the page's URL asks for: "tiles" with ?stage=tiles, else "grid". */
export function stagePath(search = globalThis.location?.search ?? "") {
  return new URLSearchParams(search).get("stage") === "tiles" ? "tiles" : "grid";
}

export class Stage {
  constructor(container, face, { fetchFn = fetch, path = stagePath() } = {}) {
    this.face = face;
    this.fetchFn = fetchFn;
    this.el = container;
    this.canvas = document.createElement("canvas");
    this.canvas.className = "stage-canvas";
    this.labels = document.createElement("div");
    this.labels.className = "stage-labels";
    container.append(this.canvas, this.labels);
    this.gl = createContext(this.canvas);
    this.bundles = new Map(); // avatar id -> Promise<gpu avatar>
    this.gpu = new Map(); // avatar id -> gpu avatar, once loaded
    this.path = null;
    this.renderers = {}; // path -> its renderer, made on first use
    this.usePath(path);
    this.tiles = new Map(); // slot -> tile
    this.order = [];
    this.tileSize = 0;
    this.cols = 1;
    this.last = null;
    this.frames = 0;
    this.onFrame = null; // (timestamp, drawn tiles) for the test hook
    this.lastDrawn = 0; // tiles the last frame drew
    this.masking = true; // false: non-masking mode (no eye holes, no pupil layer)
    this.backdrop = true; // false: the faces cut out (no hair, ears or shoulders behind)
    this.loop = this.loop.bind(this);
    this.raf = requestAnimationFrame(this.loop);
    new ResizeObserver(() => this.layout()).observe(container);
  }

  /** Draw with `path` ("grid" or "tiles") from the next frame on; the loaded faces are
   * put on its renderer (from the decoded bundles: nothing is fetched again). */
  usePath(path) {
    if (path !== "grid" && path !== "tiles") throw new RangeError(`no stage path '${path}' (grid or tiles)`);
    if (path === this.path) return;
    const { mesh, shaders } = this.face;
    const next = this.renderers[path] ??= path === "tiles" ? new FaceRenderer(this.gl, mesh, shaders)
      : new GridRenderer(this.gl, mesh, shaders);
    const old = this.renderer;
    for (const [id, gpu] of this.gpu) {
      this.gpu.set(id, next.upload(gpu.bundle));
      old.release(gpu);
    }
    this.renderer = next;
    this.path = path;
    this.redrawAll = true; // grid: every tile drawn on the next frame
  }

  /** Load (once) the bundle of `avatarId` from its asset URLs. */
  load(avatarId, assets) {
    // a new set of URLs (its owner saved a new fit) loads again; the old face stays
    // drawn until the new one is ready
    const key = JSON.stringify(Object.entries(assets).sort());
    if (this.bundles.has(avatarId) && this.assetKeys?.get(avatarId) !== key) this.bundles.delete(avatarId);
    (this.assetKeys ??= new Map()).set(avatarId, key);
    if (!this.bundles.has(avatarId)) {
      const p = loadBundle(assets, this.face.mesh, this.fetchFn).then((b) => {
        const gpu = this.renderer.upload(b);
        const old = this.gpu.get(avatarId);
        this.gpu.set(avatarId, gpu);
        if (old) this.renderer.release(old);
        return gpu;
      });
      p.catch((e) => {
        console.error(`avatar ${avatarId}: ${e.message}`);
        this.bundles.delete(avatarId);
      });
      this.bundles.set(avatarId, p);
    }
    return this.bundles.get(avatarId);
  }

  /** Show `slot` (or re-seat it with another avatar). */
  seat(slot, avatarId, label) {
    let t = this.tiles.get(slot);
    if (t && t.avatarId === avatarId) {
      t.labelEl.querySelector(".name").textContent = label;
      return t;
    }
    if (t) this.unseat(slot);
    const labelEl = document.createElement("div");
    labelEl.className = "tile-label";
    labelEl.dataset.slot = String(slot);
    labelEl.dataset.avatar = avatarId;
    labelEl.innerHTML = '<span class="name"></span> <span class="rate"></span>';
    labelEl.querySelector(".name").textContent = label;
    this.labels.append(labelEl);
    const [row, speed] = targetOf(this.face.lib, {});
    t = { slot, avatarId, labelEl, current: row.slice(), target: row, gazeSpeed: speed, rect: null };
    this.tiles.set(slot, t);
    this.order = [...this.tiles.keys()].sort((a, b) => a - b);
    this.layout();
    return t;
  }

  unseat(slot) {
    const t = this.tiles.get(slot);
    if (!t) return;
    t.labelEl.remove();
    this.tiles.delete(slot);
    this.order = [...this.tiles.keys()].sort((a, b) => a - b);
    this.layout();
  }

  clear() {
    for (const slot of [...this.tiles.keys()]) this.unseat(slot);
  }

  /** New target fields (full) for `slot`; `snap` jumps there at once (a snapshot). */
  setTarget(slot, fields, snap = false) {
    const t = this.tiles.get(slot);
    if (!t) return;
    [t.target, t.gazeSpeed] = targetOf(this.face.lib, fields);
    if (snap && !t.seen) t.current = t.target.slice();
    t.seen = true;
    t.targetAt = performance.now();
  }

  /** Square tiles as large as the stage's width and the window's height allow. */
  layout() {
    const n = Math.max(1, this.order.length);
    const dpr = window.devicePixelRatio || 1;
    const width = Math.max(160, this.el.clientWidth);
    const top = this.el.getBoundingClientRect().top + window.scrollY;
    const height = Math.max(240, window.innerHeight - top - 16);
    // big screens get big faces: up to 70 % of the window's height (320 px at least)
    const maxTile = Math.max(MAX_TILE, Math.min(MAX_TILE_BIG, window.innerHeight * 0.7));
    let best = { cols: 1, css: 0 };
    for (let cols = 1; cols <= n; cols++) {
      const rows = Math.ceil(n / cols);
      const css = Math.floor(Math.min(maxTile, (width - GAP * (cols - 1)) / cols,
        (height - (LABEL + GAP) * rows) / rows));
      if (css >= best.css) best = { cols, css }; // a tie: the wider grid
    }
    this.cols = best.cols;
    const rows = Math.ceil(n / this.cols);
    this.tileSize = Math.max(16, Math.floor(Math.max(64, best.css) * dpr));
    const stepX = this.tileSize + Math.round(GAP * dpr);
    const stepY = this.tileSize + Math.round((GAP + LABEL) * dpr);
    this.canvas.width = this.cols * stepX - Math.round(GAP * dpr);
    this.canvas.height = rows * stepY - Math.round(GAP * dpr);
    this.redrawAll = true;
    this.canvas.style.width = `${this.canvas.width / dpr}px`;
    this.canvas.style.height = `${this.canvas.height / dpr}px`;
    this.order.forEach((slot, i) => {
      const t = this.tiles.get(slot);
      const x = (i % this.cols) * stepX;
      const y = Math.floor(i / this.cols) * stepY;
      t.rect = { x, y, size: this.tileSize };
      Object.assign(t.labelEl.style, {
        left: `${x / dpr}px`, top: `${(y + this.tileSize) / dpr}px`, width: `${this.tileSize / dpr}px`,
      });
    });
  }

  /** Tile rect in CSS pixels relative to the canvas (for pointer maths). */
  cssRect(slot) {
    const t = this.tiles.get(slot);
    if (!t?.rect) return null;
    const dpr = window.devicePixelRatio || 1;
    return { x: t.rect.x / dpr, y: t.rect.y / dpr, size: t.rect.size / dpr };
  }

  /** The slot under a client-space point, if any. */
  slotAt(clientX, clientY) {
    const box = this.canvas.getBoundingClientRect();
    for (const slot of this.order) {
      const r = this.cssRect(slot);
      const x = clientX - box.left - r.x;
      const y = clientY - box.top - r.y;
      if (x >= 0 && y >= 0 && x < r.size && y < r.size) return slot;
    }
    return null;
  }

  loop(ts) {
    this.raf = requestAnimationFrame(this.loop);
    const dt = this.last === null ? 0 : Math.max(0, (ts - this.last) / 1000);
    this.last = ts;
    this.draw(dt, ts);
  }

  draw(dt, ts = performance.now()) {
    if (this.path === "grid") return this.drawGrid(dt, ts);
    const gl = this.gl;
    const { evaluator, rates } = this.face;
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    gl.viewport(0, 0, this.canvas.width, this.canvas.height);
    gl.clearColor(0, 0, 0, 0);
    gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    const drawn = [];
    for (const slot of this.order) {
      const t = this.tiles.get(slot);
      t.current = advance(t.current, t.target, dt, rates, t.gazeSpeed);
      const gpu = this.gpu.get(t.avatarId);
      if (!gpu || !t.rect) continue;
      const uvs = gpu.bundle.uvset;
      const geo = evaluator.evaluate(t.current, uvs.uv, uvs.ipdUv);
      const { x, y, size } = t.rect;
      const viewport = [x, this.canvas.height - y - size, size, size];
      this.renderer.draw(gpu, geo, viewport, {
        clear: false, masking: this.masking, backdrop: this.backdrop,
      });
      drawn.push(slot);
    }
    this.lastDrawn = drawn.length;
    this.frames += 1;
    this.onFrame?.(ts, drawn);
  }

  /** The grid path: advance every tile, draw those whose picture changed. */
  drawGrid(dt, ts) {
    const gl = this.gl;
    const { evaluator, rates } = this.face;
    const grid = this.renderer;
    const factor = grid.factor;
    grid.fitTiles(this.tileSize);
    const all = this.redrawAll || grid.factor !== factor;
    if (all) {
      gl.bindFramebuffer(gl.FRAMEBUFFER, null);
      gl.viewport(0, 0, this.canvas.width, this.canvas.height);
      gl.clearColor(0, 0, 0, 0);
      gl.clearDepth(1);
      gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
      this.redrawAll = false;
    }
    const view = `${this.masking} ${this.backdrop} ${grid.factor}`;
    const items = [];
    const drawn = [];
    for (const slot of this.order) {
      const t = this.tiles.get(slot);
      t.current = advance(t.current, t.target, dt, rates, t.gazeSpeed);
      const gpu = this.gpu.get(t.avatarId);
      if (!gpu || !t.rect) continue;
      const { x, y, size } = t.rect;
      const key = `${x} ${y} ${size} ${view}`;
      if (!all && t.drawnGpu === gpu && t.drawnKey === key && settled(t.current, t.drawnRow)) continue;
      const uvs = gpu.bundle.uvset;
      const geometry = evaluator.evaluate(t.current, uvs.uv, uvs.ipdUv);
      items.push({ avatar: gpu, geometry, rect: [x, this.canvas.height - y - size, size] });
      t.drawnRow = t.current.slice();
      t.drawnGpu = gpu;
      t.drawnKey = key;
      drawn.push(slot);
    }
    this.lastDrawn = items.length;
    if (items.length) {
      gl.bindFramebuffer(gl.FRAMEBUFFER, null);
      grid.draw(items, this.canvas.width, this.canvas.height, { masking: this.masking, backdrop: this.backdrop });
    }
    this.frames += 1;
    this.onFrame?.(ts, drawn);
  }

  /** RGBA pixels (rows top-first) of `slot`'s tile as last drawn. */
  pixels(slot) {
    const t = this.tiles.get(slot);
    const { x, y, size } = t.rect;
    return readPixels(this.gl, [x, this.canvas.height - y - size, size, size]);
  }
}
