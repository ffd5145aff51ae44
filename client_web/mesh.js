// The generic face mesh, loaded from protocol/face/mesh.json (the file every client
// loads; mirrors face/mien_face/mesh.py). Arrays are flat typed arrays:
// vertices (V*3), uvDefault (V*2, u right, v down), triangles (T*3, counter-clockwise),
// eyeTriangles (indices into the triangle list), swell (V*3), groups name -> {index, weight}.

export function fromDict(raw) {
  const flat = (rows, Type) => Type.from(rows.flat());
  const groups = {};
  for (const [name, members] of Object.entries(raw.groups)) {
    groups[name] = {
      index: Int32Array.from(members, (m) => m[0]),
      weight: Float64Array.from(members, (m) => m[1]),
    };
  }
  const [x0, y0, x1, y1] = raw.bbox.map(Number);
  const triangles = flat(raw.triangles, Uint32Array);
  const eyeTriangles = Int32Array.from(raw.eye_triangles);
  const eyeIndex = new Uint32Array(eyeTriangles.length * 3);
  eyeTriangles.forEach((t, k) => eyeIndex.set(triangles.subarray(t * 3, t * 3 + 3), k * 3));
  return {
    name: String(raw.name),
    vertexCount: raw.vertices.length,
    vertices: flat(raw.vertices, Float64Array),
    uvDefault: flat(raw.uv_default, Float64Array),
    triangles,
    eyeTriangles,
    eyeIndex,
    groups,
    swell: flat(raw.swell, Float64Array),
    bbox: [x0, y0, x1, y1],
    textureSize: raw.texture_size.map(Number),
    camera: Object.fromEntries(Object.entries(raw.camera).map(([k, v]) => [k, Number(v)])),
    ipdUvDefault: [1 / (x1 - x0), 1 / (y1 - y0)],
    raw,
  };
}

/** Fetch and build the mesh the server serves (default /protocol/face/mesh.json). */
export async function load(url = "/protocol/face/mesh.json", fetchFn = fetch) {
  const res = await fetchFn(url);
  if (!res.ok) throw new Error(`cannot load the face mesh from ${url}: HTTP ${res.status}`);
  return fromDict(await res.json());
}
