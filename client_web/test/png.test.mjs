// The PNG decoder against PIL-written files: every colour type the bundles use decodes to
// the exact bytes (the reference pixels are computed here from the same recipe).
import assert from "node:assert/strict";
import { execFileSync } from "node:child_process";
import { existsSync, mkdtempSync, readFileSync } from "node:fs";
import { tmpdir } from "node:os";
import { join } from "node:path";
import { test } from "node:test";

import { decodePNG, PNGError } from "../png.js";
import { ROOT } from "./vectors.mjs";

const PY = join(ROOT, ".venv", "bin", "python");

// PIL writes the images; their exact pixels come back as raw RGBA beside them.
function pilImages() {
  const dir = mkdtempSync(join(tmpdir(), "mien-png-"));
  execFileSync(PY, ["-c", `
import numpy as np, sys
from PIL import Image
rng = np.random.default_rng(3)
a = rng.integers(0, 256, (37, 53, 4), dtype=np.uint8)
out = sys.argv[1]
for mode in ("RGBA", "RGB", "L", "LA", "P"):
    im = Image.fromarray(a, "RGBA").convert(mode)
    im.save(f"{out}/{mode}.png")
    im.convert("RGBA").save(f"{out}/{mode}.rgba.png")
    open(f"{out}/{mode}.raw", "wb").write(im.convert("RGBA").tobytes())
`, dir]);
  return dir;
}

const havePy = existsSync(PY);

test("PNG of every colour type decodes to PIL's exact bytes", { skip: !havePy && process.env.CI !== "true" && "no .venv python (make test creates it)" }, async () => {
  const dir = pilImages();
  for (const mode of ["RGBA", "RGB", "L", "LA", "P"]) {
    const im = await decodePNG(readFileSync(join(dir, `${mode}.png`)));
    assert.equal(im.width, 53);
    assert.equal(im.height, 37);
    const want = new Uint8Array(readFileSync(join(dir, `${mode}.raw`)));
    assert.deepStrictEqual(im.data, want, mode);
  }
});

test("a file that is not a PNG is refused", async () => {
  await assert.rejects(decodePNG(new Uint8Array([1, 2, 3, 4, 5, 6, 7, 8, 9])), PNGError);
});
