"""Headless render benchmark on this machine's GL (llvmpipe without a GPU): one avatar at
512×512 per frame, state changing every frame, image read back. Side by side with the
floor a renderer cannot beat — one plain textured pass of the same mesh with the same
readback — measured in the same run on the same context.

    .venv/bin/python bench/render_bench.py [--size 512] [--frames 60]
"""

from __future__ import annotations

import argparse
import time

import moderngl
import numpy as np

from mien_face.animation import state
from mien_face.bundle import make_bundle
from mien_face.expressions import default_library
from mien_face.render.camera import mvp
from mien_face.render.context import create_context
from mien_face.render.renderer import FaceRenderer
from mien_face.synthetic import make_face

PLAIN_VS = """#version 330 core
in vec3 a_pos; in vec2 a_uv; uniform mat4 u_mvp; out vec2 v_uv;
void main() { v_uv = a_uv; gl_Position = u_mvp * vec4(a_pos, 1.0); }"""
PLAIN_FS = """#version 330 core
uniform sampler2D u_tex; in vec2 v_uv; out vec4 o;
void main() { o = texture(u_tex, v_uv); }"""


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--frames", type=int, default=60)
    args = ap.parse_args()
    ctx = create_context()
    lib = default_library()
    im, pupils, nose = make_face(2)
    bundle = make_bundle(im, pupils, nose=nose)
    r = FaceRenderer(ctx, args.size)
    avatar = r.upload(bundle)
    rows = [
        state(
            lib,
            expressions={"happy": (k % 30) / 30},
            eyes=((k % 7) / 7, 0.0),
            gaze=(np.sin(k / 5), 0.0),
            head=(10 * np.sin(k / 9), 0.0, 0.0),
        )
        for k in range(args.frames)
    ]
    r.render_state(avatar, rows[0])  # warm up (shader compile, first upload)
    t = time.perf_counter()
    for row in rows:
        r.render_state(avatar, row)
    mien_ms = (time.perf_counter() - t) / args.frames * 1000

    # The floor: one textured pass, same mesh, same size, same readback.
    prog = ctx.program(vertex_shader=PLAIN_VS, fragment_shader=PLAIN_FS)
    m = r.mesh
    vbo = ctx.buffer(m.vertices.astype("f4").tobytes())
    uvb = ctx.buffer(bundle.uvset.uv.astype("f4").tobytes())
    ibo = ctx.buffer(m.triangles.astype("i4").tobytes())
    vao = ctx.vertex_array(
        prog, [(vbo, "3f", "a_pos"), (uvb, "2f", "a_uv")], index_buffer=ibo, index_element_size=4
    )
    tex = ctx.texture(bundle.texture.size, 4, bundle.texture.tobytes())
    fbo = ctx.simple_framebuffer((args.size, args.size), components=4)
    mat = mvp(m, (0, 0, 0)).T.astype("f4").tobytes()
    prog["u_mvp"].write(mat)  # type: ignore[union-attr]
    t = time.perf_counter()
    for _ in range(args.frames):
        fbo.use()
        ctx.clear(0, 0, 0, 0)
        tex.use(0)
        uvb.write(bundle.uvset.uv.astype("f4").tobytes())
        vao.render(moderngl.TRIANGLES)
        fbo.read(components=4)
    floor_ms = (time.perf_counter() - t) / args.frames * 1000
    print(f"renderer: {ctx.info['GL_RENDERER']}")
    print(f"{args.size}×{args.size}, {args.frames} frames, state changing every frame")
    print(f"{'variant':<44}{'ms/frame':>9}{'frames/s':>10}")
    print(f"{'mien (pupil + face layers, readback)':<44}{mien_ms:>9.2f}{1000 / mien_ms:>10.1f}")
    print(
        f"{'floor: one plain textured pass + readback':<44}{floor_ms:>9.2f}{1000 / floor_ms:>10.1f}"
    )
    print(f"mien / floor: {mien_ms / floor_ms:.2f}")


if __name__ == "__main__":
    main()
