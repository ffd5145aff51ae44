// The room grid's arithmetic, free of WebGL (node tests run it): which texture level a
// tile size needs, the backdrop's screen -> quad map, when a tile must be drawn again,
// and the feature variant a face needs this frame.

// A tile is drawn again when some animated value moved by more than this since the
// frame that last drew it (weights, eyelids and gaze in 0..1 units, the head in degrees:
// 1e-4 of either moves no pixel), or when its avatar, place, size or view changed.
export const SETTLED = 1e-4;

// The face layer's shader variants: a bit each for closed eyes, wrinkles, an open mouth.
export const CLOSED = 1;
export const WRINKLE = 2;
export const MOUTH = 4;
export const VARIANTS = 8;

// Texels across a shrunk texture per pixel across the tile, at least. 1 (client_py's
// GridRenderer) shows the photo smoother than `mien render` does at that size (it samples
// the full texture without mipmaps): a 122 px tile of a photo was 3.2/255 off; 2 keeps
// the pixels within parity.
export const TEXELS_PER_PIXEL = 2;

/** The power of two (1..maxFactor) the textures are shrunk by for `tileSize`-pixel
 * tiles: the largest that keeps TEXELS_PER_PIXEL texels across per pixel across the
 * tile. Small tiles then sample small textures. */
export function textureFactor(textureWidth, tileSize, maxFactor = 8) {
  let f = 1;
  while (f < maxFactor && Math.floor(textureWidth / (f * 2)) >= TEXELS_PER_PIXEL * tileSize) f *= 2;
  return f;
}

/** True when `row` (what the tile would show now) is within SETTLED of `drawn`. */
export function settled(row, drawn) {
  if (!drawn || drawn.length !== row.length) return false;
  for (let i = 0; i < row.length; i++) if (Math.abs(row[i] - drawn[i]) > SETTLED) return false;
  return true;
}

/** The variant bits for drawn closed weights [L, R], wrinkle, mouth (each 0 when below
 * the drawing thresholds already), whether the avatar has a wrinkle image. */
export function variantOf(closed, wrinkle, mouth, hasWrinkles) {
  return (Math.max(closed[0], closed[1]) > 0 ? CLOSED : 0)
    | (hasWrinkles && wrinkle > 0 ? WRINKLE : 0)
    | (mouth > 0 ? MOUTH : 0);
}

function invert3(g) {
  const [a, b, c, d, e, f, h, i, j] = g;
  const A = e * j - f * i;
  const B = -(d * j - f * h);
  const C = d * i - e * h;
  const det = a * A + b * B + c * C;
  if (!(Math.abs(det) > 1e-300)) throw new RangeError("the backdrop quad is seen edge on");
  return [
    A / det, -(b * j - c * i) / det, (b * f - c * e) / det,
    B / det, (a * j - c * h) / det, -(a * f - c * d) / det,
    C / det, -(a * i - b * h) / det, (a * e - b * d) / det,
  ];
}

/** The 3×3 map (row-major) from a cell's NDC [x, y, 1] to the backdrop quad's
 * [s, t, 1] / w (s, t in 0..1 across the quad from corner 0; w > 0 in front): the
 * inverse of the projection `m` (row-major 4×4) of the plane z = `z` rectangle
 * x in [-e, e], y in [cy - e, cy + e]. Drawing a cell-sized quad with this map gives
 * the pixels of drawing the (perspective-textured) quad itself, clipped to the cell. */
export function backdropMap(m, e, cy, z) {
  const g = [];
  for (const r of [0, 1, 3]) {
    const [m0, m1, m2, m3] = [m[4 * r], m[4 * r + 1], m[4 * r + 2], m[4 * r + 3]];
    g.push(2 * e * m0, 2 * e * m1, -e * m0 + (cy - e) * m1 + z * m2 + m3);
  }
  return invert3(g);
}
