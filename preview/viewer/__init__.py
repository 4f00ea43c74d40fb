"""The viewer: the scene, its brickmap and its reflections drawn with moderngl.

One code path for the window (`app`, moderngl-window + imgui-bundle) and offscreen shots
(`offscreen`, EGL): both draw a `renderer.Renderer` frame into a float framebuffer and
then run the same present pass (exposure, channel, sRGB). GLSL lives in ``shaders/``.
"""
