// Demo faces: a seeded, procedurally drawn portrait (after face/mien_face/synthetic.py)
// with its pupils and nose tip known exactly, and the same face with its eyes shut, so
// anyone can join with a face without a photo. It goes through the same fitting as a
// photo: the page uploads it to POST /api/avatars.

const SKINS = [[241, 204, 178], [224, 172, 138], [198, 140, 104], [160, 105, 72], [112, 72, 50], [235, 190, 160]];
const HAIRS = [[40, 30, 24], [92, 60, 32], [176, 132, 72], [20, 20, 22], [130, 60, 30], [200, 190, 170]];
const IRISES = [[70, 110, 160], [90, 60, 35], [60, 110, 70], [50, 40, 30], [110, 120, 130]];

/** A small deterministic PRNG (mulberry32). */
function rng(seed) {
  let a = seed >>> 0;
  const next = () => {
    a = (a + 0x6d2b79f5) >>> 0;
    let t = a;
    t = Math.imul(t ^ (t >>> 15), t | 1);
    t ^= t + Math.imul(t ^ (t >>> 7), t | 61);
    return ((t ^ (t >>> 14)) >>> 0) / 4294967296;
  };
  return { uniform: (lo, hi) => lo + (hi - lo) * next(), choice: (xs) => xs[Math.floor(next() * xs.length)] };
}

const css = (c) => `rgb(${c.map((v) => Math.max(0, Math.min(255, Math.round(v)))).join(",")})`;
const shade = (c, k) => c.map((v) => v * k);
const mix = (a, b, t) => a.map((v, i) => v + (b[i] - v) * t);

function ellipse(d, cx, cy, rx, ry, colour) {
  d.fillStyle = css(colour);
  d.beginPath();
  d.ellipse(cx, cy, rx, ry, 0, 0, Math.PI * 2);
  d.fill();
}

/** Draw face `seed` on a w×h canvas. -> {canvas, pupils [x1, y1, x2, y2], nose [x, y]} */
export function drawFace(seed, { width = 480, height = 600, closed = false } = {}) {
  const r = rng(seed);
  const skin = r.choice(SKINS);
  const hair = r.choice(HAIRS);
  const iris = r.choice(IRISES);
  const canvas = document.createElement("canvas");
  canvas.width = width;
  canvas.height = height;
  const d = canvas.getContext("2d");
  const bg = [r.uniform(150, 210), r.uniform(160, 215), r.uniform(170, 225)];
  d.fillStyle = css(bg);
  d.fillRect(0, 0, width, height);
  const cx = width / 2 + r.uniform(-0.02, 0.02) * width;
  const ipd = width * r.uniform(0.2, 0.24);
  const eyeY = height * r.uniform(0.42, 0.46);
  const faceW = ipd * r.uniform(2.15, 2.4);
  const top = eyeY - ipd * r.uniform(1.25, 1.45);
  const chin = eyeY + ipd * r.uniform(1.75, 1.95);
  ellipse(d, cx, (top - ipd * 0.35 + eyeY + ipd * 0.9) / 2, faceW * 0.62, (eyeY + ipd * 1.25 - top) / 2, hair);
  d.fillStyle = css(shade(skin, 0.85));
  d.fillRect(cx - ipd * 0.5, eyeY + ipd * 1.2, ipd, height);
  ellipse(d, cx, (top + chin) / 2, faceW / 2, (chin - top) / 2, skin);
  d.fillStyle = css(hair);
  d.beginPath();
  d.ellipse(cx, top + ipd * 0.125, faceW * 0.55, ipd * 0.625, 0, Math.PI, Math.PI * 2);
  d.fill();
  for (const sx of [-1, 1]) {
    ellipse(d, cx + sx * ipd * 0.62, eyeY + ipd * 0.615, ipd * 0.22, ipd * 0.165, mix(skin, [220, 120, 120], 0.18));
  }
  const pupils = [];
  const browLift = r.uniform(0.36, 0.44) * ipd;
  for (const sx of [-1, 1]) {
    const ex = cx + (sx * ipd) / 2;
    pupils.push(ex, eyeY);
    const ew = ipd * 0.24;
    const eh = ipd * 0.085;
    d.lineCap = "round";
    if (closed) {
      d.strokeStyle = css(shade(skin, 0.45));
      d.lineWidth = Math.max(2, ipd * 0.018);
      d.beginPath();
      d.ellipse(ex, eyeY - eh * 0.1, ew, eh * 1.1, 0, 0.17, Math.PI - 0.17);
      d.stroke();
    } else {
      ellipse(d, ex, eyeY, ew, eh, [245, 243, 238]);
      const ir = ipd * 0.092;
      d.save();
      d.beginPath();
      d.ellipse(ex, eyeY, ew, eh, 0, 0, Math.PI * 2);
      d.clip();
      ellipse(d, ex, eyeY, ir, ir, iris);
      ellipse(d, ex, eyeY, ir * 0.42, ir * 0.42, [12, 10, 10]);
      ellipse(d, ex + ir * 0.35, eyeY - ir * 0.3, ir * 0.15, ir * 0.15, [250, 250, 250]);
      d.restore();
      d.strokeStyle = css(shade(skin, 0.35));
      d.lineWidth = Math.max(2, ipd * 0.02);
      d.beginPath();
      d.ellipse(ex, eyeY, ew, eh, 0, Math.PI, Math.PI * 2);
      d.stroke();
    }
    d.strokeStyle = css(shade(hair, 0.8));
    d.lineWidth = Math.max(3, ipd * 0.055);
    d.beginPath();
    d.ellipse(ex, eyeY - browLift + ipd * 0.14, ipd * 0.3, ipd * 0.16, 0, Math.PI * 1.11, Math.PI * 1.89);
    d.stroke();
  }
  const noseY = eyeY + ipd * r.uniform(0.68, 0.78);
  d.strokeStyle = css(shade(skin, 0.85));
  d.lineWidth = Math.max(2, ipd * 0.03);
  d.beginPath();
  d.moveTo(cx - ipd * 0.07, eyeY + ipd * 0.1);
  d.lineTo(cx - ipd * 0.1, noseY - ipd * 0.05);
  d.stroke();
  ellipse(d, cx, noseY - ipd * 0.005, ipd * 0.13, ipd * 0.075, shade(skin, 0.93));
  for (const sx of [-1, 1]) ellipse(d, cx + sx * ipd * 0.09, noseY + ipd * 0.0225, ipd * 0.04, ipd * 0.0225, shade(skin, 0.55));
  const my = eyeY + ipd * r.uniform(1.08, 1.18);
  const mw = ipd * r.uniform(0.36, 0.44);
  const lip = mix(skin, [170, 60, 70], 0.55);
  d.fillStyle = css(lip);
  d.beginPath();
  d.ellipse(cx, my - ipd * 0.035, mw, ipd * 0.055, 0, Math.PI, Math.PI * 2);
  d.fill();
  d.fillStyle = css(shade(lip, 1.08));
  d.beginPath();
  d.ellipse(cx, my + ipd * 0.01, mw, ipd * 0.11, 0, 0, Math.PI);
  d.fill();
  d.strokeStyle = css(shade(lip, 0.5));
  d.lineWidth = Math.max(2, ipd * 0.018);
  d.beginPath();
  d.moveTo(cx - mw, my - ipd * 0.005);
  d.lineTo(cx + mw, my - ipd * 0.005);
  d.stroke();
  return { canvas, pupils, nose: [cx, noseY] };
}

const toBlob = (canvas) => new Promise((ok) => canvas.toBlob(ok, "image/png"));

/** -> {photo: Blob, eyesClosed: Blob, pupils, nose, preview: canvas} */
export async function demoFace(seed) {
  const open = drawFace(seed);
  const shut = drawFace(seed, { closed: true });
  return {
    photo: await toBlob(open.canvas), eyesClosed: await toBlob(shut.canvas),
    pupils: open.pupils, nose: open.nose, preview: open.canvas,
  };
}
