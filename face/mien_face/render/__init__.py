"""Headless rendering of avatars with moderngl (EGL; Mesa's llvmpipe where there is no
GPU): one context factory, one renderer class that owns its GL objects, shaders as files
(shared with the browser client)."""
