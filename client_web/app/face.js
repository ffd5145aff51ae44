// The shared face data every view needs, fetched once from the server: the mesh, the
// expression library and the shader sources (no copies live in client_web).
import { Evaluator, rates } from "../animation.js";
import { fromDict as libraryFromDict } from "../expressions.js";
import { load as loadMesh } from "../mesh.js";
import { loadShaderSources } from "../gl/shader.js";

/** -> {mesh, lib, evaluator, rates, shaders}. `libraryJSON` overrides the shipped library
 * (a room's library with user-defined expressions). */
export async function loadFace({ base = "", libraryJSON = null, fetchFn = fetch } = {}) {
  const [mesh, libRaw, shaders] = await Promise.all([
    loadMesh(`${base}/protocol/face/mesh.json`, fetchFn),
    libraryJSON ? Promise.resolve(libraryJSON)
      : fetchFn(`${base}/protocol/face/expressions.json`).then((r) => {
        if (!r.ok) throw new Error(`cannot load the expression library: HTTP ${r.status}`);
        return r.json();
      }),
    loadShaderSources(`${base}/shaders`, fetchFn),
  ]);
  const lib = libraryFromDict(libRaw, mesh);
  return { mesh, lib, evaluator: new Evaluator(lib), rates: rates(lib), shaders };
}
