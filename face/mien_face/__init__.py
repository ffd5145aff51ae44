"""mien's face engine: the generic Expressive Textures mesh, photo fitting, the expression
library, frame-rate independent animation (pure numpy, time is an argument) and the
headless moderngl renderer (mien_face.render)."""
