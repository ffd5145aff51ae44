// Textures as the face renderer needs them: RGBA8, LINEAR, CLAMP_TO_EDGE, no mipmaps,
// rows uploaded top row first (v = 0 is the image's top, as in the moderngl renderer),
// never premultiplied and never colour-converted, so sampled values equal the PNG's bytes.

function setParameters(gl) {
  gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.LINEAR);
  gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.LINEAR);
  gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE);
  gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE);
}

function setUnpack(gl) {
  gl.pixelStorei(gl.UNPACK_FLIP_Y_WEBGL, false);
  gl.pixelStorei(gl.UNPACK_PREMULTIPLY_ALPHA_WEBGL, false);
  gl.pixelStorei(gl.UNPACK_COLORSPACE_CONVERSION_WEBGL, gl.NONE);
  gl.pixelStorei(gl.UNPACK_ALIGNMENT, 1);
}

/** A texture from {width, height, data: Uint8Array RGBA rows top-first}. */
export function createTexture(gl, image) {
  const tex = gl.createTexture();
  gl.bindTexture(gl.TEXTURE_2D, tex);
  setUnpack(gl);
  gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA8, image.width, image.height, 0, gl.RGBA,
    gl.UNSIGNED_BYTE, image.data);
  setParameters(gl);
  gl.bindTexture(gl.TEXTURE_2D, null);
  return tex;
}

/** The 1×1 transparent texture that stands in for a missing wrinkle image. */
export function blankTexture(gl) {
  return createTexture(gl, { width: 1, height: 1, data: new Uint8Array(4) });
}

export function bindTextures(gl, textures) {
  textures.forEach((tex, unit) => {
    gl.activeTexture(gl.TEXTURE0 + unit);
    gl.bindTexture(gl.TEXTURE_2D, tex);
  });
}
