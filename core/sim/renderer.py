"""Which renderer draws the camera images: moderngl (light baked once), PyBullet's EGL plugin, or TinyRenderer.

``moderngl`` (:mod:`core.sim.moderngl_renderer`) draws the world as a static scene whose light and
soft shadows are baked once per world, on a headless EGL context: the default where EGL works.
It needs no probe in a child process: where EGL cannot start, creating its context raises.

The EGL plugin (``eglRenderer``, shipped in the pybullet wheel) renders with OpenGL through
Mesa (the software llvmpipe on machines without a GPU): light, shadows and textures at about
the cost TinyRenderer pays without them. Two of its habits decide the shape of this module:

- it must be loaded into a client *before* any body is created (bodies made earlier are not
  synced to it and the image is only the background), so the choice is made at client creation;
- where EGL cannot start (no libEGL, no usable display) the plugin calls ``exit()`` and takes the
  whole process with it. So the first choice of EGL in a process is checked by a probe in a
  child process (``python -m core.sim.renderer``), and only a probe that drew an image lets the
  plugin into this process; otherwise TinyRenderer is used, with a notice saying why.

``MENTALIST_RENDERER`` (``auto``, ``moderngl``, ``pybullet-egl`` or ``tiny``; ``egl`` is an old name of
``pybullet-egl``) decides what ``auto`` means;
``MENTALIST_EGL_PLUGIN`` names another plugin file (the tests use it to make EGL fail for real).
"""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from core.paths import source_root
from core.sim.quiet import quiet_fds

with quiet_fds():
    import pybullet as p

CHOICES = ("auto", "moderngl", "pybullet-egl", "tiny")
ALIASES = {"egl": "pybullet-egl"}  # the name PyBullet's EGL plugin had before moderngl came
ENV_RENDERER = "MENTALIST_RENDERER"
ENV_PLUGIN = "MENTALIST_EGL_PLUGIN"
PROBE_TIMEOUT = 120.0  # s: the first EGL frame compiles llvmpipe's shaders (seconds on a busy machine)
# Sunlight from the south-east, high up. The EGL renderer takes this vector as the light's position
# for its shadow map (a unit vector puts the light inside the furniture and casts no shadow), so it
# is long; TinyRenderer normalises it.
LIGHT_DIRECTION = (4.5, -3.5, 10.0)
LIGHT_COLOR = (1.0, 0.97, 0.9)


@dataclass(frozen=True)
class RendererChoice:
    """The renderer a client will use, and why it is not the one asked for (None when it is)."""

    name: str  # "moderngl" | "pybullet-egl" | "tiny"
    notice: str | None = None

    @property
    def version(self) -> str:
        """What draws the images and its version, for the manifests (see :func:`version`)."""
        return version(self.name)


def version(name: str) -> str:
    """The renderer ``name`` with the versions that decide its pixels (moderngl's also the GL driver)."""
    from importlib.metadata import version as installed

    if name == "moderngl":
        from core.sim.moderngl_renderer import version as gl_version

        return gl_version()
    what = "eglRenderer plugin" if name == "pybullet-egl" else "TinyRenderer"
    return f"pybullet {installed('pybullet')} {what}"


def plugin_path() -> str | None:
    """The EGL plugin file: ``$MENTALIST_EGL_PLUGIN``, else the one in the pybullet wheel."""
    from core.settings import settings

    override = settings().egl_plugin
    if override:
        return override
    import importlib.util

    spec = importlib.util.find_spec("eglRenderer")
    return spec.origin if spec is not None and spec.origin else None


def wanted(want: str) -> str:
    """The renderer ``want`` stands for here ("auto" read through ``$MENTALIST_RENDERER``), before any probe;
    ValueError for a name that is none of :data:`CHOICES`."""
    return _wanted(want)


def _wanted(want: str) -> str:
    from core.settings import settings

    env = (settings().renderer or "").strip().lower()
    env, want = ALIASES.get(env, env), ALIASES.get(want, want)
    if want == "auto" and env in CHOICES:  # a renderer asked for by name is not overridden
        want = env
    if want not in CHOICES:
        raise ValueError(f"renderer must be one of {', '.join(CHOICES)}, got {want!r}")
    return want


@cache
def _probe(plugin: str) -> str | None:
    """None if EGL drew an image in a child process with ``plugin``, else the reason it did not."""
    if not Path(plugin).is_file():
        return f"no plugin file at {plugin}"
    try:
        done = subprocess.run(
            [sys.executable, "-m", "core.sim.renderer", plugin],
            capture_output=True,
            timeout=PROBE_TIMEOUT,
            stdin=subprocess.DEVNULL,
            env={**os.environ, "PYTHONPATH": _pythonpath()},
        )
    except subprocess.TimeoutExpired:
        return f"the EGL probe took over {PROBE_TIMEOUT:.0f} s"
    except OSError as exc:
        return f"the EGL probe could not start ({exc})"
    if done.returncode == 0 and done.stdout.strip().endswith(b"egl ok"):
        return None
    said = [ln for ln in done.stderr.decode(errors="replace").splitlines() + done.stdout.decode().splitlines() if ln]
    return f"EGL probe exit code {done.returncode}{': ' + said[-1].strip() if said else ''}"


def _pythonpath() -> str:
    root = str(source_root())  # the child must import this very `core`
    return os.pathsep.join(x for x in (root, os.environ.get("PYTHONPATH")) if x)


@cache
def _gl_probe() -> str | None:
    """None if moderngl drew a frame here (in this process: its EGL context raises where it cannot start)."""
    try:
        from core.sim.moderngl_renderer import probe
    except ImportError as exc:
        return f"moderngl is not installed ({exc})"
    return probe()


def _egl_why() -> str | None:
    plugin = plugin_path()
    return "the pybullet wheel has no eglRenderer plugin" if plugin is None else _probe(plugin)


def choose(want: str = "auto") -> RendererChoice:
    """The renderer for ``want``: "auto" (moderngl if it draws here, else PyBullet's EGL plugin if
    that does, else TinyRenderer), "moderngl" or "pybullet-egl" (each checked, TinyRenderer where
    it fails), "tiny". A renderer that is not the one asked for comes with the reason.

    Each probe runs once per process (the EGL plugin's once per plugin file); later calls reuse its answer.
    """
    want = _wanted(want)
    if want == "tiny":
        return RendererChoice("tiny")
    gl_why = _gl_probe() if want in ("auto", "moderngl") else None
    if want in ("auto", "moderngl") and gl_why is None:
        return RendererChoice("moderngl")
    if want == "moderngl":
        why = f"moderngl renderer unavailable ({gl_why}); camera images drawn with TinyRenderer"
        return RendererChoice("tiny", why)
    egl_why = _egl_why()
    if egl_why is None:
        notice = f"moderngl renderer unavailable ({gl_why}); camera images drawn with PyBullet's EGL plugin"
        return RendererChoice("pybullet-egl", notice if want == "auto" else None)
    why = f"{gl_why}; {egl_why}" if want == "auto" else egl_why
    return RendererChoice("tiny", f"EGL renderer unavailable ({why}); camera images drawn with TinyRenderer")


def attach(client: int, choice: RendererChoice) -> RendererChoice:
    """Load the plugin into a fresh ``client`` (before any body) for PyBullet's EGL; returns what is in use.

    Call with a choice from :func:`choose`: its probe is what makes loading safe.
    """
    if choice.name != "pybullet-egl":
        return choice
    plugin = plugin_path()
    with quiet_fds():
        pid = p.loadPlugin(plugin, "_eglRendererPlugin", physicsClientId=client) if plugin else -1
    if pid < 0:
        return RendererChoice("tiny", f"EGL plugin {plugin} did not load; camera images drawn with TinyRenderer")
    return choice


def warm_up(client: int, renderer: str) -> None:
    """Draw the two throwaway frames after which the EGL renderer casts shadows.

    Measured: an EGL client's first two images have no shadows at all, whatever their size, and
    every later one has them; without this, the first frames of each render worker would differ
    from the same poses drawn later (and the export would depend on how frames are split).
    """
    if renderer != "pybullet-egl":
        return
    view = p.computeViewMatrix([0, 0, 1], [1, 0, 0], [0, 0, 1], physicsClientId=client)
    proj = p.computeProjectionMatrixFOV(60, 1, 0.05, 10, physicsClientId=client)
    for _ in range(2):
        p.getCameraImage(8, 8, view, proj, physicsClientId=client, **camera_kwargs(renderer))


def camera_kwargs(renderer: str) -> dict[str, object]:
    """The getCameraImage arguments for ``renderer``: lit in both, shadowed with EGL.

    TinyRenderer's shadows cost about 3.5 times its plain frame (230 against 66 ms at 640x480),
    so the fallback keeps the light and drops the shadow.
    """
    # No segmentation mask: nothing reads it, and drawing it is a second pass (a quarter of an EGL frame).
    common = {
        "lightDirection": list(LIGHT_DIRECTION),
        "lightColor": list(LIGHT_COLOR),
        "flags": p.ER_NO_SEGMENTATION_MASK,
    }
    if renderer == "pybullet-egl":
        return {"renderer": p.ER_BULLET_HARDWARE_OPENGL, "shadow": 1, **common}
    return {
        "renderer": p.ER_TINY_RENDERER,
        "shadow": 0,
        "lightAmbientCoeff": 0.55,
        "lightDiffuseCoeff": 0.5,
        "lightSpecularCoeff": 0.05,
        **common,
    }


def _probe_main(plugin: str) -> int:
    """Load the plugin, draw a box, and say ``egl ok`` if the box shows (the parent reads stdout)."""
    out = os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)  # the plugin's own chatter goes to stderr
    cid = p.connect(p.DIRECT)
    if p.loadPlugin(plugin, "_eglRendererPlugin", physicsClientId=cid) < 0:
        print("loadPlugin failed", file=sys.stderr)
        return 1
    red = [0.9, 0.1, 0.1, 1]
    vis = p.createVisualShape(p.GEOM_BOX, halfExtents=[0.3, 0.3, 0.3], rgbaColor=red, physicsClientId=cid)
    p.createMultiBody(0, -1, vis, basePosition=[1.5, 0, 0], physicsClientId=cid)
    view = p.computeViewMatrix([0, 0, 0], [1, 0, 0], [0, 0, 1], physicsClientId=cid)
    proj = p.computeProjectionMatrixFOV(60, 1, 0.05, 10, physicsClientId=cid)
    rgba = p.getCameraImage(16, 16, view, proj, physicsClientId=cid, **camera_kwargs("pybullet-egl"))[2]
    centre = np.asarray(rgba, dtype=np.uint8).reshape(16, 16, 4)[8, 8]
    if not (centre[0] > 100 and centre[1] < 80):
        print(f"the probe's red box did not show (centre pixel {centre.tolist()})", file=sys.stderr)
        return 1
    out.write("egl ok\n")
    out.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(_probe_main(sys.argv[1]))
