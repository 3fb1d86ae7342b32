"""Rendering helpers: the headless OpenGL backend default, an offscreen renderer, the viewer.

MuJoCo picks its OpenGL backend from ``MUJOCO_GL`` when ``mujoco`` is first imported, so
:func:`configure_gl_backend` runs in ``solo_gym/__init__.py`` before anything imports mujoco.
This module must not import mujoco at its top level.
"""

from __future__ import annotations

import ctypes.util
import importlib
import logging
import os
import sys
from typing import Any

logger = logging.getLogger(__name__)

DEFAULT_WIDTH = 640  # pixels
DEFAULT_HEIGHT = 480  # pixels


def has_display() -> bool:
    """Return whether a window system is reachable (X11 or Wayland on Linux; assumed elsewhere)."""
    if sys.platform.startswith("linux"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


def configure_gl_backend() -> str | None:
    """Set ``MUJOCO_GL`` for headless offscreen rendering if the user has not chosen one.

    On Linux without a display: ``egl`` when libEGL is installed (Debian: libegl1 with a Mesa
    driver, libegl-mesa0 and libgl1-mesa-dri), else ``osmesa`` when libOSMesa is (libosmesa6).
    Returns the value in force, or None when MuJoCo's default (GLFW, needs a display) applies.
    """
    if "MUJOCO_GL" in os.environ:
        return os.environ["MUJOCO_GL"]
    if has_display() or not sys.platform.startswith("linux"):
        return None
    if "mujoco" in sys.modules:
        # Too late to choose: mujoco picked its backend at import. make_renderer switches to
        # a headless context if mujoco picked GLFW.
        logger.debug("mujoco imported before solo_gym without MUJOCO_GL: GL backend left to mujoco")
        return None
    for backend, library in (("egl", "EGL"), ("osmesa", "OSMesa")):
        if ctypes.util.find_library(library):
            os.environ["MUJOCO_GL"] = backend
            if backend == "osmesa":
                os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
            return backend
    logger.warning(
        "no display and neither libEGL nor libOSMesa found: rgb_array rendering will not work. "
        "Install libegl1 libegl-mesa0 libgl1-mesa-dri (or libosmesa6)."
    )
    return None


_HEADLESS_ADVICE = (
    "Headless machines need MUJOCO_GL=egl (Debian: apt-get install libegl1 libegl-mesa0 "
    "libgl1-mesa-dri) or MUJOCO_GL=osmesa (libosmesa6), set before mujoco is imported."
)


def _ensure_headless_context() -> None:
    """Switch mujoco's offscreen context to EGL/OSMesa if it chose GLFW on a machine without display.

    That happens when mujoco was imported before solo_gym with MUJOCO_GL unset. GLFW cannot
    work then, and a second failed GLFW attempt aborts the process, so never let it try.
    """
    if has_display():
        return
    try:
        from mujoco.rendering.classic import gl_context
    except ImportError:  # another mujoco layout: leave the choice to mujoco
        return
    current = getattr(gl_context, "GLContext", None)
    if current is None or not getattr(current, "__module__", "").startswith("mujoco.glfw"):
        return
    for backend, library in (("egl", "EGL"), ("osmesa", "OSMesa")):
        if not ctypes.util.find_library(library):
            continue
        try:
            module = importlib.import_module(f"mujoco.{backend}")
        except (ImportError, OSError, RuntimeError):
            continue
        gl_context.GLContext = module.GLContext
        logger.info("no display: offscreen rendering switched from GLFW to %s", backend)
        return
    raise RuntimeError(f"no display and no headless OpenGL backend available. {_HEADLESS_ADVICE}")


def make_renderer(model: Any, width: int = DEFAULT_WIDTH, height: int = DEFAULT_HEIGHT) -> Any:
    """Return a ``mujoco.Renderer`` for offscreen images, with an actionable error if GL fails."""
    import mujoco

    _ensure_headless_context()
    try:
        return mujoco.Renderer(model, height=height, width=width)
    # What a missing or broken GL backend raises, depending on the backend and the machine.
    except (mujoco.FatalError, RuntimeError, AttributeError, OSError, ImportError) as err:
        raise RuntimeError(
            "could not create an offscreen OpenGL context "
            f"(MUJOCO_GL={os.environ.get('MUJOCO_GL')!r}): {err}. {_HEADLESS_ADVICE}"
        ) from err


def launch_viewer(model: Any, data: Any) -> Any:
    """Return a passive ``mujoco.viewer`` window on (model, data); needs a display."""
    if not has_display():
        raise RuntimeError(
            'render_mode="human" needs a display (DISPLAY or WAYLAND_DISPLAY unset); '
            'use render_mode="rgb_array" on a headless machine'
        )
    import mujoco.viewer

    return mujoco.viewer.launch_passive(model, data, show_left_ui=False, show_right_ui=False)
