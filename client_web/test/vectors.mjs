// Loads protocol/vectors and protocol/face data for the node tests (the one source of truth).
import { readFileSync } from "node:fs";
import { dirname, join } from "node:path";
import { fileURLToPath } from "node:url";

export const ROOT = join(dirname(fileURLToPath(import.meta.url)), "..", "..");

export function loadJSON(...parts) {
  return JSON.parse(readFileSync(join(ROOT, ...parts), "utf8"));
}

export const hexToBytes = (hex) =>
  Uint8Array.from(hex.match(/../g) ?? [], (h) => parseInt(h, 16));

export const bytesToHex = (bytes) =>
  Array.from(bytes, (b) => b.toString(16).padStart(2, "0")).join("");
