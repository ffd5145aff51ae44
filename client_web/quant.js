// Quantisation: field values <-> the small integers the wire carries (mirrors
// protocol/mien_protocol/quant.py). Rounding is floor(x * scale + 0.5), then clamping,
// so JavaScript and Python produce the same bytes.
import { LocalProtocolError } from "./errors.js";

export const WEIGHT_SCALE = 255;
export const EYELID_SCALE = 15;
export const GAZE_SCALE = 127;
export const SPEED_SCALE = 4;
export const ANGLE_MAX = 127;
export const MAX_WEIGHTS = 255;
export const MAX_EXPRESSION_ID = 255;

function code(x, scale, lo, hi, what) {
  if (typeof x !== "number" || !Number.isFinite(x)) {
    throw new LocalProtocolError(`${what} is not a finite number: ${x}`);
  }
  const q = Math.floor(x * scale + 0.5);
  return q < lo ? lo : q > hi ? hi : q;
}

export const weightCode = (w) => code(w, WEIGHT_SCALE, 0, 255, "expression weight");
export const eyelidCode = (e) => code(e, EYELID_SCALE, 0, 15, "eyelid");
export const gazeCode = (g) => code(g, GAZE_SCALE, -127, 127, "gaze");
export const speedCode = (s) => code(s, SPEED_SCALE, 0, 255, "gaze speed");
export const angleCode = (a) => code(a, 1, -ANGLE_MAX, ANGLE_MAX, "head angle");
export const wrinkleCode = (w) => code(w, WEIGHT_SCALE, 0, 255, "wrinkle");

/** [[id, weight]] -> [[id, u8]]: ascending ids, zero weights dropped. */
export function expressionCodes(weights) {
  const seen = new Set();
  const out = [];
  for (const [eid, w] of weights) {
    if (!Number.isInteger(eid) || eid < 0 || eid > MAX_EXPRESSION_ID) {
      throw new LocalProtocolError(`expression id ${eid} is not in 0..${MAX_EXPRESSION_ID}`);
    }
    if (seen.has(eid)) throw new LocalProtocolError(`expression id ${eid} listed twice`);
    seen.add(eid);
    const q = weightCode(w);
    if (q) out.push([eid, q]);
  }
  if (out.length > MAX_WEIGHTS) {
    throw new LocalProtocolError(
      `${out.length} nonzero expression weights (at most ${MAX_WEIGHTS})`);
  }
  out.sort((a, b) => a[0] - b[0]);
  return out;
}

/** Fields as a receiver will see them: every value rounded to what the wire carries. */
export function quantiseFields(f) {
  const out = {};
  if (f.expressions != null) {
    out.expressions = expressionCodes(f.expressions).map(([e, q]) => [e, q / WEIGHT_SCALE]);
  }
  if (f.eyes != null) out.eyes = f.eyes.map((e) => eyelidCode(e) / EYELID_SCALE);
  if (f.gaze != null) out.gaze = f.gaze.map((g) => gazeCode(g) / GAZE_SCALE);
  if (f.gaze_speed != null) out.gaze_speed = speedCode(f.gaze_speed) / SPEED_SCALE;
  if (f.head != null) out.head = f.head.map((a) => angleCode(a));
  if (f.wrinkle != null) out.wrinkle = wrinkleCode(f.wrinkle) / WEIGHT_SCALE;
  return out;
}
