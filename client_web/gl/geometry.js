// Buffers and vertex arrays: the mesh's static attributes, the per-frame UV buffer, and
// index buffers, bound to a program's attribute locations by name.

export function createBuffer(gl, data, target = gl.ARRAY_BUFFER, usage = gl.STATIC_DRAW) {
  const buf = gl.createBuffer();
  gl.bindBuffer(target, buf);
  gl.bufferData(target, data, usage);
  gl.bindBuffer(target, null);
  return buf;
}

export function updateBuffer(gl, buf, data) {
  gl.bindBuffer(gl.ARRAY_BUFFER, buf);
  gl.bufferSubData(gl.ARRAY_BUFFER, 0, data);
  gl.bindBuffer(gl.ARRAY_BUFFER, null);
}

/** A vertex array over `attributes` [{name, buffer, size}] and a Uint32 index buffer.
 * Attributes the program optimised away are skipped. */
export function createVertexArray(gl, program, attributes, indexBuffer) {
  const vao = gl.createVertexArray();
  gl.bindVertexArray(vao);
  for (const { name, buffer, size } of attributes) {
    const loc = gl.getAttribLocation(program, name);
    if (loc < 0) continue;
    gl.bindBuffer(gl.ARRAY_BUFFER, buffer);
    gl.enableVertexAttribArray(loc);
    gl.vertexAttribPointer(loc, size, gl.FLOAT, false, 0, 0);
  }
  gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, indexBuffer);
  gl.bindVertexArray(null);
  gl.bindBuffer(gl.ARRAY_BUFFER, null);
  return vao;
}
