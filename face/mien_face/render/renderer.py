"""FaceRenderer: draws one avatar (pupil layer under the holed face layer, per-eye
closed-eye cross-fade, wrinkle blend, cheek morph, head pose) into an offscreen RGBA
framebuffer with a transparent background and returns a PIL image. It owns every GL
object it creates; ``release()`` frees them."""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources

import moderngl
import numpy as np
from PIL import Image

from mien_face.animation import Evaluator, Geometry, state
from mien_face.bundle import Bundle
from mien_face.errors import RenderError
from mien_face.expressions import ExpressionLibrary, default_library
from mien_face.mesh import F64, Mesh, default_mesh
from mien_face.render.camera import mvp

GLSL_HEADER = "#version 330 core\n"
RECESS = 0.035


def shader_source(name: str) -> str:
    """The text of a shared shader file (face.vert, face.frag)."""
    return resources.files("mien_face.render").joinpath("shaders", name).read_text()


def _program(ctx: moderngl.Context) -> moderngl.Program:
    vert, frag = shader_source("face.vert"), shader_source("face.frag")
    try:
        return ctx.program(vertex_shader=GLSL_HEADER + vert, fragment_shader=GLSL_HEADER + frag)
    except moderngl.Error as e:
        raise RenderError(f"shader compile failed: {e}", code="shader") from e


def _uniform(prog: moderngl.Program, name: str) -> moderngl.Uniform:
    member = prog[name]
    if not isinstance(member, moderngl.Uniform):
        raise RenderError(f"shader has no uniform {name!r}", code="shader")
    return member


@dataclass(eq=False)
class AvatarTextures:
    """GL textures and the base-UV buffer of one bundle."""

    face: moderngl.Texture
    closed: moderngl.Texture
    pupil: moderngl.Texture
    eyeball: moderngl.Texture
    wrinkle: moderngl.Texture
    base: moderngl.Buffer
    bundle: Bundle

    def release(self) -> None:
        for obj in (self.face, self.closed, self.pupil, self.eyeball, self.wrinkle, self.base):
            obj.release()


class FaceRenderer:
    """Renders avatars at ``size`` × ``size`` pixels on ``ctx``."""

    def __init__(
        self,
        ctx: moderngl.Context,
        size: int = 512,
        mesh: Mesh | None = None,
        lib: ExpressionLibrary | None = None,
    ) -> None:
        if not 16 <= size <= 4096:
            raise RenderError(f"size must be within 16..4096 pixels, not {size}", code="bad_size")
        self.ctx = ctx
        self.size = size
        self.mesh = mesh or default_mesh()
        self.lib = lib or default_library()
        self.evaluator = Evaluator(self.lib)
        m = self.mesh
        self.prog = _program(ctx)
        self.pos = ctx.buffer(m.vertices.astype("f4").tobytes())
        self.swell = ctx.buffer(m.swell.astype("f4").tobytes())
        self.uv = ctx.buffer(reserve=m.vertex_count * 8, dynamic=True)
        self.ibo = ctx.buffer(m.triangles.astype("i4").tobytes())
        self.eye_ibo = ctx.buffer(m.triangles[m.eye_triangles].astype("i4").tobytes())
        self.blank = ctx.texture((1, 1), 4, bytes(4))
        self.color = ctx.texture((size, size), 4)
        self.depth = ctx.depth_renderbuffer((size, size))
        self.fbo = ctx.framebuffer(color_attachments=[self.color], depth_attachment=self.depth)
        for i, name in enumerate(("u_face", "u_closed", "u_pupil", "u_eyeball", "u_wrinkles")):
            _uniform(self.prog, name).value = i

    def upload(self, bundle: Bundle) -> AvatarTextures:
        """Put a bundle's images on the GPU."""
        ctx = self.ctx

        def tex(im: Image.Image, comps: int) -> moderngl.Texture:
            mode = {3: "RGB", 4: "RGBA"}[comps]
            t = ctx.texture(im.size, comps, im.convert(mode).tobytes())
            t.filter = (moderngl.LINEAR, moderngl.LINEAR)
            t.repeat_x = t.repeat_y = False
            return t

        wr = tex(bundle.wrinkles, 4) if bundle.wrinkles is not None else self.blank
        return AvatarTextures(
            face=tex(bundle.texture, 4),
            closed=tex(bundle.closed, 3),
            pupil=tex(bundle.pupil, 4),
            eyeball=tex(bundle.eyeball, 3),
            wrinkle=wr,
            base=ctx.buffer(bundle.uvset.uv.astype("f4").tobytes()),
            bundle=bundle,
        )

    def draw(
        self, avatar: AvatarTextures, geometry: Geometry, index: int = 0, *, masking: bool = True
    ) -> Image.Image:
        """Render avatar ``index`` of ``geometry`` and return an RGBA image."""
        ctx = self.ctx
        self.uv.write(np.ascontiguousarray(geometry.uv[index], dtype="f4").tobytes())
        prog = self.prog
        _uniform(prog, "u_mvp").write(mvp(self.mesh, geometry.head[index]).T.astype("f4").tobytes())
        _uniform(prog, "u_swell").value = float(geometry.swell[index])
        _uniform(prog, "u_pupil_offset").value = tuple(
            float(c) for c in geometry.pupil_offset[index]
        )
        _uniform(prog, "u_recess").value = RECESS
        _uniform(prog, "u_masking").value = 1 if masking else 0
        _uniform(prog, "u_closed_lr").value = tuple(float(c) for c in geometry.closed[index])
        _uniform(prog, "u_wrinkle").value = float(geometry.wrinkle[index])
        content = [
            (self.pos, "3f", "a_pos"),
            (self.swell, "3f", "a_swell"),
            (avatar.base, "2f", "a_base"),
            (self.uv, "2f", "a_uv"),
        ]
        face_vao = ctx.vertex_array(prog, content, index_buffer=self.ibo, index_element_size=4)
        eye_vao = ctx.vertex_array(prog, content, index_buffer=self.eye_ibo, index_element_size=4)
        try:
            self.fbo.use()
            ctx.viewport = (0, 0, self.size, self.size)
            ctx.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
            ctx.enable(moderngl.DEPTH_TEST)
            avatar.face.use(0)
            avatar.closed.use(1)
            avatar.pupil.use(2)
            avatar.eyeball.use(3)
            avatar.wrinkle.use(4)
            if masking:
                ctx.disable(moderngl.BLEND)
                _uniform(prog, "u_layer").value = 0
                eye_vao.render(moderngl.TRIANGLES)
            ctx.enable(moderngl.BLEND)
            ctx.blend_func = (  # type: ignore[assignment]
                moderngl.SRC_ALPHA,
                moderngl.ONE_MINUS_SRC_ALPHA,
                moderngl.ONE,
                moderngl.ONE_MINUS_SRC_ALPHA,
            )
            _uniform(prog, "u_layer").value = 1
            face_vao.render(moderngl.TRIANGLES)
            ctx.finish()
            data = self.fbo.read(components=4, alignment=1)
        finally:
            face_vao.release()
            eye_vao.release()
        # GL rows run bottom-up; images top-down.
        return Image.frombuffer("RGBA", (self.size, self.size), data, "raw", "RGBA", 0, -1).copy()

    def render_state(
        self, avatar: AvatarTextures, row: F64, *, masking: bool = True
    ) -> Image.Image:
        """Render one settled state row (see mien_face.animation.state)."""
        uvs = avatar.bundle.uvset
        geo = self.evaluator.evaluate(row[None, :], uvs.uv, uvs.ipd_uv)
        return self.draw(avatar, geo, 0, masking=masking)

    def release(self) -> None:
        for obj in (
            self.prog,
            self.pos,
            self.swell,
            self.uv,
            self.ibo,
            self.eye_ibo,
            self.blank,
            self.color,
            self.depth,
            self.fbo,
        ):
            obj.release()


def neutral(lib: ExpressionLibrary | None = None) -> F64:
    """The neutral, eyes-open, straight-ahead state row."""
    return state(lib or default_library())
