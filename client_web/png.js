// A small PNG decoder (8-bit, non-interlaced greyscale, grey+alpha, RGB, RGBA, palette)
// to RGBA rows top-first, inflating with the platform's DecompressionStream. The browser's
// own image decoders may premultiply or colour-manage; this gives the file's exact bytes,
// as PIL does for the Python renderer.

export class PNGError extends Error {
  constructor(message) {
    super(message);
    this.name = "PNGError";
  }
}

const SIGNATURE = [137, 80, 78, 71, 13, 10, 26, 10];
const CHANNELS = { 0: 1, 2: 3, 3: 1, 4: 2, 6: 4 };

async function inflate(bytes) {
  const stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("deflate"));
  return new Uint8Array(await new Response(stream).arrayBuffer());
}

function paeth(a, b, c) {
  const p = a + b - c;
  const pa = Math.abs(p - a);
  const pb = Math.abs(p - b);
  const pc = Math.abs(p - c);
  return pa <= pb && pa <= pc ? a : pb <= pc ? b : c;
}

/** PNG bytes -> {width, height, data: Uint8Array RGBA}. */
export async function decodePNG(input) {
  const bytes = input instanceof Uint8Array ? input : new Uint8Array(input);
  if (!SIGNATURE.every((b, i) => bytes[i] === b)) throw new PNGError("not a PNG file");
  const view = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  let pos = 8;
  let width = 0;
  let height = 0;
  let colourType = -1;
  let palette = null;
  let transparency = null;
  const idat = [];
  while (pos + 8 <= bytes.length) {
    const len = view.getUint32(pos);
    const type = String.fromCharCode(...bytes.subarray(pos + 4, pos + 8));
    const start = pos + 8;
    const body = bytes.subarray(start, start + len);
    pos = start + len + 4; // skip the CRC
    if (type === "IHDR") {
      width = view.getUint32(start);
      height = view.getUint32(start + 4);
      const [depth, ct, , , interlace] = body.subarray(8, 13);
      if (depth !== 8 || interlace !== 0 || !(ct in CHANNELS)) {
        throw new PNGError(`unsupported PNG (bit depth ${depth}, colour type ${ct}, interlace ${interlace})`);
      }
      colourType = ct;
    } else if (type === "PLTE") {
      palette = body;
    } else if (type === "tRNS") {
      transparency = body;
    } else if (type === "IDAT") {
      idat.push(body);
    } else if (type === "IEND") {
      break;
    }
  }
  if (colourType < 0 || !idat.length) throw new PNGError("PNG lacks IHDR or IDAT");
  const total = idat.reduce((n, c) => n + c.length, 0);
  const joined = new Uint8Array(total);
  let off = 0;
  for (const c of idat) {
    joined.set(c, off);
    off += c.length;
  }
  const raw = await inflate(joined);
  const bpp = CHANNELS[colourType];
  const stride = width * bpp;
  if (raw.length < height * (stride + 1)) throw new PNGError("PNG image data is truncated");
  const px = new Uint8Array(height * stride);
  for (let y = 0; y < height; y++) {
    const filter = raw[y * (stride + 1)];
    const src = raw.subarray(y * (stride + 1) + 1, (y + 1) * (stride + 1));
    const row = y * stride;
    for (let x = 0; x < stride; x++) {
      const a = x >= bpp ? px[row + x - bpp] : 0;
      const b = y > 0 ? px[row - stride + x] : 0;
      const c = x >= bpp && y > 0 ? px[row - stride + x - bpp] : 0;
      let v = src[x];
      if (filter === 1) v += a;
      else if (filter === 2) v += b;
      else if (filter === 3) v += (a + b) >> 1;
      else if (filter === 4) v += paeth(a, b, c);
      else if (filter !== 0) throw new PNGError(`bad PNG filter ${filter}`);
      px[row + x] = v;
    }
  }
  const data = new Uint8Array(width * height * 4);
  for (let i = 0, j = 0; i < width * height; i++, j += bpp) {
    const o = i * 4;
    if (colourType === 6) {
      data.set(px.subarray(j, j + 4), o);
    } else if (colourType === 2) {
      data[o] = px[j];
      data[o + 1] = px[j + 1];
      data[o + 2] = px[j + 2];
      data[o + 3] = 255;
    } else if (colourType === 0 || colourType === 4) {
      data[o] = data[o + 1] = data[o + 2] = px[j];
      data[o + 3] = colourType === 4 ? px[j + 1] : 255;
    } else {
      const k = px[j];
      data[o] = palette[k * 3];
      data[o + 1] = palette[k * 3 + 1];
      data[o + 2] = palette[k * 3 + 2];
      data[o + 3] = transparency && k < transparency.length ? transparency[k] : 255;
    }
  }
  return { width, height, data };
}
