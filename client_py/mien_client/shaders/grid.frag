// mien room grid, fragment stage: face.frag of mien_face with every image taken from a
// texture array, one layer per avatar, so a whole room shares one set of bindings.
// Compiled twice: with PLAIN defined it leaves out the eyes-closed cross-fade and the
// wrinkles, for the avatars whose eyes are open and skin unfolded this frame (most, most
// of the time): on llvmpipe a texture fetch is paid even where its weight is 0.
uniform sampler2DArray u_face;     // RGBA: photo, alpha = 1 - hole mask
uniform sampler2DArray u_closed;   // RGB(A): the same face with eyes closed
uniform sampler2DArray u_pupil;    // RGBA: iris, alpha = pupil mask
uniform sampler2DArray u_eyeball;  // RGB(A): the photo with the iris painted out
uniform sampler2DArray u_wrinkles; // RGBA: skin folds, one layer per avatar that has them
uniform int u_layer;

in vec2 v_uv;
in vec2 v_base;
in float v_x;
flat in vec4 v_look;    // swell, wrinkle, closed L, closed R
flat in vec2 v_layers;  // texture layer, wrinkle layer (-1: none)
flat in vec2 v_pupil;   // pupil-layer UV offset (gaze)
out vec4 o_color;

void main() {
    float layer = v_layers.x;
    if (u_layer == 0) {
        vec3 ball = texture(u_eyeball, vec3(v_base, layer)).rgb;
        vec4 iris = texture(u_pupil, vec3(v_uv, layer));
        o_color = vec4(mix(ball, iris.rgb, iris.a), 1.0);
        return;
    }
    vec4 open = texture(u_face, vec3(v_uv, layer));
#ifndef PLAIN
    if (u_layer == 2) {
        // The eye triangles draw both layers in one pass: the pupil layer is sampled at
        // this fragment rather than on its own recessed copy of the triangles (less
        // than half a pixel of parallax apart at 128 px), and the face layer blended
        // over it here, as the blend unit would.
        vec3 ball = texture(u_eyeball, vec3(v_base, layer)).rgb;
        vec4 iris = texture(u_pupil, vec3(v_base + v_pupil, layer));
        vec3 under = mix(ball, iris.rgb, iris.a);
        vec3 shut2 = texture(u_closed, vec3(v_uv, layer)).rgb;
        float c2 = mix(v_look.w, v_look.z, smoothstep(-0.02, 0.02, v_x));
        vec3 rgb2 = mix(open.rgb, shut2, c2);
        if (v_layers.y >= 0.0) {
            vec4 wr = texture(u_wrinkles, vec3(v_uv, v_layers.y));
            rgb2 = mix(rgb2, wr.rgb, v_look.y * wr.a);
        }
        o_color = vec4(mix(under, rgb2, mix(open.a, 1.0, c2)), 1.0);
        return;
    }
#endif
#ifdef PLAIN
    o_color = open;
#else
    vec3 shut = texture(u_closed, vec3(v_uv, layer)).rgb;
    float c = mix(v_look.w, v_look.z, smoothstep(-0.02, 0.02, v_x));
    vec3 rgb = mix(open.rgb, shut, c);
    if (v_layers.y >= 0.0) {
        vec4 wr = texture(u_wrinkles, vec3(v_uv, v_layers.y));
        rgb = mix(rgb, wr.rgb, v_look.y * wr.a);
    }
    float a = mix(open.a, 1.0, c);
    o_color = vec4(rgb, a);
#endif
}
