// Quantisation: field values <-> the small integers the wire carries (mirrors
// protocol/mien_protocol/quant.py). Rounding is floor(x * scale + 0.5), then clamping,
// so JavaScript and Python produce the same bytes. applyDelta turns a v3 delta entry and
// the state it applies to into fields.
import { LocalProtocolError, RemoteProtocolError } from "./errors.js";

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

/** A delta entry that does not apply to the state this receiver holds (a code out of
 * range, another number of expressions): the receiver has lost sync and resyncs with a
 * SnapshotRequest (SPEC.md 4.4). Not a close: decoding alone cannot see it. */
export class DeltaMismatch extends RemoteProtocolError {}

export const DELTA_MIN = -8; // a signed nibble
export const DELTA_MAX = 7;

function step(base, d, lo, hi, what) {
  const q = base + d;
  if (q < lo || q > hi) {
    throw new DeltaMismatch(`${what} code ${base} ${d < 0 ? "" : "+"}${d} is out of ${lo}..${hi}`);
  }
  return q;
}

/** The fields delta `d` (wire.js's {slot, delta} codes) stands for on top of `base`, the
 * full state held for its slot (DEFAULT_FIELDS overlaid with what was received): only
 * the fields `d` carries, valued exactly as an absolute entry would decode them. The
 * held values are quantised back to codes (they came off the wire, so that is exact).
 * Throws DeltaMismatch when it does not apply (mirrors quant.apply_delta). */
export function applyDelta(base, d) {
  const out = {};
  if (d.expressions != null) {
    const pairs = expressionCodes(base.expressions ?? []);
    if (pairs.length !== d.expressions.length) {
      throw new DeltaMismatch(`delta for ${d.expressions.length} expression weight(s),` +
        ` the state has ${pairs.length}`);
    }
    // Steps go to the held pairs in ascending id order; the ids stay as they are.
    out.expressions = pairs.map(([eid, q], i) =>
      [eid, step(q, d.expressions[i], 1, 255, "expression weight") / WEIGHT_SCALE]);
  }
  if (d.eyes != null) out.eyes = d.eyes.map((e) => e / EYELID_SCALE); // absolute codes
  if (d.gaze != null) {
    const [gx, gy] = base.gaze;
    out.gaze = [
      step(gazeCode(gx), d.gaze[0], -127, 127, "gaze x") / GAZE_SCALE,
      step(gazeCode(gy), d.gaze[1], -127, 127, "gaze y") / GAZE_SCALE,
    ];
  }
  if (d.gaze_speed != null) {
    out.gaze_speed = step(speedCode(base.gaze_speed), d.gaze_speed, 0, 255, "gaze speed") /
      SPEED_SCALE;
  }
  if (d.head != null) {
    out.head = ["head yaw", "head pitch", "head roll"].map((what, i) =>
      step(angleCode(base.head[i]), d.head[i], -ANGLE_MAX, ANGLE_MAX, what));
  }
  if (d.wrinkle != null) {
    out.wrinkle = step(wrinkleCode(base.wrinkle), d.wrinkle, 0, 255, "wrinkle") / WEIGHT_SCALE;
  }
  return out;
}
