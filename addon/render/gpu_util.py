"""Small gpu-module helpers: the context check, shader compilation with Blender's log, read-back.

docs/platform.md §2: in background mode the gpu module needs one tiny Workbench render first (the bpy
layer does it: ``addon/gpu_context.py``); compile errors raise a bare exception while the log goes to
stdout or stderr, so both are captured here.
"""
from __future__ import annotations

import contextlib
import os
import tempfile

import numpy as np

SHADER_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), "shaders")


class ShaderCompileError(RuntimeError):
    """A GLSL shader failed to compile; ``log`` holds Blender's compiler output."""

    def __init__(self, name, log):
        super().__init__(f"shader {name!r} failed to compile:\n{log.strip() or '(no log was printed)'}")
        self.log = log


def require_context() -> None:
    """Raise unless a GPU context exists (in background mode the bpy layer creates one first:
    ``addon.gpu_context.ensure_gpu_context``, docs/platform.md §2.1)."""
    import gpu
    try:
        gpu.types.Buffer('FLOAT', 1)
    except SystemError:
        raise RuntimeError("no GPU context: call addon.gpu_context.ensure_gpu_context() before building a "
                           "renderer in background mode") from None


def shader_source(*names: str) -> str:
    """Concatenated GLSL files of shaders/, in order."""
    parts = []
    for name in names:
        with open(os.path.join(SHADER_DIR, name), encoding="utf-8") as f:
            parts.append(f"/* ---- {name} ---- */\n" + f.read())
    return "\n".join(parts)


@contextlib.contextmanager
def _captured_output():
    """Redirect the C-level stdout and stderr (Blender prints compile logs to either) into a temporary
    file; yields a callable returning its text."""
    import sys
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        sys.stdout.flush()
        sys.stderr.flush()
        saved = [os.dup(1), os.dup(2)]
        os.dup2(tmp.fileno(), 1)
        os.dup2(tmp.fileno(), 2)
        text = []
        try:
            yield lambda: "".join(text)
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)
            tmp.seek(0)
            text.append(tmp.read().decode("utf-8", "replace"))


def compile_shader(name: str, info):
    """gpu.shader.create_from_info with the compiler log attached to the error."""
    import gpu
    log = None
    try:
        with _captured_output() as log:
            return gpu.shader.create_from_info(info)
    except Exception as e:                      # Blender raises a bare Exception on compile errors
        text = log() if log is not None else ""
        lines = [line for line in text.splitlines() if "EGL" not in line]
        raise ShaderCompileError(name, "\n".join(lines) or str(e)) from e


def float_buffer(array):
    """A gpu.types.Buffer over a C-contiguous float32 copy of ``array``."""
    import gpu
    a = np.ascontiguousarray(array, dtype=np.float32).ravel()
    return gpu.types.Buffer('FLOAT', a.size, a)


def rgba_texture(array):
    """RGBA32F texture from an (H, W, 4) array, row 0 at the bottom (GL origin)."""
    import gpu
    h, w, _ = array.shape
    return gpu.types.GPUTexture((w, h), format='RGBA32F', data=float_buffer(array))


def read_rgba(framebuffer, width, height, slot=0):
    """(H, W, 4) float32 of one colour slot, rows bottom-up (docs/platform.md §2.5 stride fix)."""
    buf = framebuffer.read_color(0, 0, width, height, 4, slot, 'FLOAT')
    buf.dimensions = width * height * 4
    return np.asarray(buf, dtype=np.float32).reshape(height, width, 4).copy()
