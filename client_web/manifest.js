// v5 asset manifests (SPEC.md 6, "Asset manifests"; mirrors protocol/mien_protocol/
// manifest.py): a Roster member names the URL of its avatar's {name: url} asset map,
// content-addressed like the images. ManifestCache fetches each URL once, however many
// members (or Rosters) name it and however many ask at the same time, and checks what
// comes back is such a map; a failed fetch is forgotten, so the next ask tries again.
import { ASSET_URL, MAX_STRING_LENGTH } from "./control.js";

/** The most names a manifest may map (an avatar has about a dozen assets). */
export const MAX_MANIFEST_ASSETS = 256;

export class ManifestError extends Error {}

/** The {name: url} map in a fetched manifest's JSON text (`url` names it in errors). */
export function parseManifest(text, url = "manifest") {
  let obj;
  try {
    obj = JSON.parse(text);
  } catch (e) {
    throw new ManifestError(`${url}: not valid JSON: ${e.message}`);
  }
  if (obj === null || typeof obj !== "object" || Array.isArray(obj)
      || Object.keys(obj).length > MAX_MANIFEST_ASSETS
      || !Object.values(obj).every((v) => typeof v === "string" && v.length <= MAX_STRING_LENGTH)) {
    throw new ManifestError(`${url}: must map at most ${MAX_MANIFEST_ASSETS} names to URL strings`);
  }
  return { ...obj };
}

export class ManifestCache {
  constructor(fetchFn = (url) => fetch(url)) {
    this.fetchFn = fetchFn;
    this.byUrl = new Map(); // manifest URL -> Promise<{name: url}>
    this.fetches = 0; // how many requests went out (tests, the readout)
  }

  /** The asset map at `url` (a Promise): fetched once per URL. */
  get(url) {
    let p = this.byUrl.get(url);
    if (!p) {
      p = this.fetch(url);
      this.byUrl.set(url, p);
      p.catch(() => { if (this.byUrl.get(url) === p) this.byUrl.delete(url); });
    }
    return p;
  }

  async fetch(url) {
    if (!ASSET_URL.test(url)) throw new ManifestError(`${url}: not an /assets/<sha256> URL`);
    this.fetches += 1;
    const res = await this.fetchFn(url);
    if (!res.ok) throw new ManifestError(`${url}: HTTP ${res.status}`);
    return parseManifest(await res.text(), url);
  }
}
