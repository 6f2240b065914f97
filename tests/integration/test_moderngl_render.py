"""The moderngl front view: a real frame that matches the EGL plugin's, baked shadows, the same bytes
every time, chosen by --renderer and named in the manifests, and the fallback where EGL is missing."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from core.formats.stimulus_export import read_export_manifest
from core.paths import sha256_file
from core.sim import moderngl_renderer as gl
from core.sim import renderer
from core.stimuli.export import export
from core.world import Box, load_world
from tests.conftest import record

ROOT = Path(__file__).resolve().parents[2]
SKY = np.array([178, 178, 204])  # both renderers' background: (0.7, 0.7, 0.8)
STEPS = [{"say": "Go to the sofa"}, {"wait": 2.0}, {"say": "What is your state?"}, {"wait": 1.0}]


@pytest.fixture(scope="module")
def source(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return record(tmp_path_factory.mktemp("moderngl") / "session.mcap", STEPS, flush=0.02)


def _frame(world: str, name: str, pose: tuple[float, float, float], size: tuple[int, int] = (320, 240)) -> np.ndarray:
    from core.stimuli.render import FrontCamera

    camera = FrontCamera(load_world(world), *size, name)
    try:
        assert (camera.renderer, camera.render_notice) == (name, None)
        return camera.render(*pose).astype(int)
    finally:
        camera.close()


def _blocks(image: np.ndarray, n: int = 8) -> np.ndarray:
    """The mean grey of an n x n grid of blocks."""
    h, w = image.shape[:2]
    grey = image.mean(axis=2)
    return grey[: h // n * n, : w // n * n].reshape(n, h // n, n, w // n).mean(axis=(1, 3))


@pytest.mark.parametrize(
    ("world", "pose"),
    [("bookstore", (0.5, 1.0, -1.57)), ("small_house", (1.0, 1.0, 1.0))],
)
def test_moderngl_draws_the_world_the_egl_plugin_draws(world: str, pose: tuple[float, float, float]) -> None:
    new, old = _frame(world, "moderngl", pose), _frame(world, "pybullet-egl", pose)
    assert new.shape == old.shape == (240, 320, 3)
    # A real textured frame, not a blank or a flat one.
    colours = [len(np.unique(img.reshape(-1, 3), axis=0)) for img in (new, old)]
    assert new.std() > 20 and colours[0] > 1000 and colours[0] > 0.5 * colours[1]
    # The same objects at the same pixels: where the sky shows (nothing drawn) agrees but for edge pixels.
    sky_new, sky_old = (np.abs(img - SKY).max(axis=2) <= 2 for img in (new, old))
    assert sky_old.any() and (sky_new != sky_old).mean() < 0.02
    # The same colours where they are: the overall colour, and the light and dark of each block of the frame.
    assert np.abs(new.mean(axis=(0, 1)) - old.mean(axis=(0, 1))).max() < 12
    a, b = _blocks(new), _blocks(old)
    assert np.corrcoef(a.ravel(), b.ravel())[0, 1] > 0.9 and np.abs(a - b).mean() < 14


def test_the_baked_light_has_the_shadow_of_a_pole_dropped_in() -> None:
    """Looking straight down at free floor, a pole between it and the sun darkens it (its shadow, baked)."""
    light = np.asarray(renderer.LIGHT_DIRECTION) / np.linalg.norm(renderer.LIGHT_DIRECTION)
    fx, fy = 5.0, -4.0  # free floor in the bookstore
    world = load_world("bookstore")
    view = gl.look_at(np.array([fx, fy, 1.5]), np.array([fx, fy, 0.0]), np.array([1.0, 0.0, 0.0]))
    proj = gl.perspective(16.0, 1.0, 0.05, 5.0)
    offset = light[:2] / light[2] * 1.0
    pole = Box("pole", "column", fx + offset[0], fy + offset[1], 0.25, 0.25, 2.0)
    means = []
    for extra in ((), (pole,)):
        scene = gl.Scene(world, extra)
        try:
            means.append(float(scene.render(view, proj, 48, 48).mean()))
        finally:
            scene.close()
    before, after = means
    assert after < before - 10


def test_two_renders_of_a_pose_are_the_same_bytes_baked_afresh_or_from_the_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(gl, "cache_dir", lambda: tmp_path)
    monkeypatch.setattr(gl, "_BAKED", {})
    world = load_world("small_house")
    view = gl.look_at(np.array([1.0, 1.0, 0.1]), np.array([2.0, 1.5, 0.1]), np.array([0.0, 0.0, 1.0]))
    proj = gl.perspective(45.0, 4 / 3, 0.02, 30.0)
    images = []
    for _ in range(2):  # the first bakes and writes the light map, the second reads it back
        scene = gl.Scene(world)
        try:
            images += [scene.render(view, proj, 160, 120), scene.render(view, proj, 160, 120)]
        finally:
            scene.close()
        gl._BAKED.clear()
    assert len(list(tmp_path.glob("*.npy"))) == 1
    assert len({img.tobytes() for img in images}) == 1


def test_fxaa_runs_on_the_marked_box_edges_and_nowhere_else() -> None:
    """The boxes' edges are marked, every silhouette among them; the frame is the filter's output at the
    marked pixels (the very bytes of the filter run over every pixel) and the sharp scene elsewhere,
    where a full-screen filter would have blurred texture detail."""
    w, h = 320, 240
    scene = gl.Scene(load_world("bookstore"))
    view = gl.look_at(np.array([0.5, 1.0, 0.2]), np.array([0.5, 0.0, 0.2]), np.array([0.0, 0.0, 1.0]))
    proj = gl.perspective(45.0, 4 / 3, 0.02, 30.0)

    def depth(fbo: object) -> np.ndarray:
        return np.frombuffer(fbo.read(components=1, attachment=-1, dtype="f4"), dtype="f4").reshape(h, w)

    try:
        image = scene.render(view, proj, w, h)
        with scene.ctx:
            scene._scene_pass(view, proj, w, h)
            scene_fbo, _, out = scene._target(w, h)
            z = 0.02 * 30.0 / (30.0 - depth(scene_fbo) * (30.0 - 0.02))  # metres
            scene._copy_pass(w, h)
            unfiltered = scene._read(w, h)
            scene._mark_pass(view, proj, w, h)
            mark = depth(out) < 0.5
            out.color_mask = (False, False, False, False)
            out.clear(depth=0.0)  # every pixel marked: the filter over the whole frame
            out.color_mask = (True, True, True, True)
            out.use()
            scene._fxaa_pass(w, h)
            everywhere = scene._read(w, h)
    finally:
        scene.close()
    changed = (image != unfiltered).any(axis=2)
    assert 0.001 < changed.mean() < 0.1 and not changed[~mark].any()
    assert image[mark].tobytes() == everywhere[mark].tobytes()
    assert (everywhere != unfiltered).any(axis=2)[~mark].mean() > 0.01  # texture edges a full filter would blur
    # Silhouettes: a jump of over 15% in depth to the next pixel (the grazing floor's rows step by less).
    jump = np.zeros((h, w), dtype=bool)
    jump[1:, :] |= np.abs(np.diff(z, axis=0)) / np.minimum(z[1:], z[:-1]) > 0.15
    jump[:, 1:] |= np.abs(np.diff(z, axis=1)) / np.minimum(z[:, 1:], z[:, :-1]) > 0.15
    assert jump.sum() > 300 and mark[jump].all()


def test_the_camera_pane_draws_with_moderngl_and_sees_a_box_dropped_in() -> None:
    from core.sim.simulator import Simulator

    with Simulator(load_world("small_house"), renderer="moderngl") as sim:
        assert (sim.renderer, sim.render_notice) == ("moderngl", None)
        before = sim.camera_image(96, 72)
        truth = sim.ground_truth()
        ahead = (truth.x + 0.6 * np.cos(truth.yaw), truth.y + 0.6 * np.sin(truth.yaw))
        sim.add_obstacle(Box("crate", "crate", *ahead, 0.3, 0.3, 0.5, color=(0.9, 0.1, 0.1)))
        after = sim.camera_image(96, 72)
    assert before.shape == (72, 96, 3) and before.std() > 10
    red = (after[..., 0].astype(int) - after[..., 1]) > 60  # the flat red crate (it has no material)
    assert red[20:60, 30:66].mean() > 0.5 and not ((before[..., 0].astype(int) - before[..., 1]) > 60).any()


def test_an_export_with_moderngl_is_the_same_bytes_with_any_worker_count_and_names_it(
    source: Path, tmp_path: Path
) -> None:
    from tui.cli import main

    out_cli = tmp_path / "cli"  # the command line, its default two workers; "auto" is TinyRenderer in the tests
    args = ["export", str(source), "--out", str(out_cli), "--frames", "intentional", "--size", "160x120"]
    assert main([*args, "--renderer", "moderngl"]) == 0
    result = export(source, tmp_path / "api", ("intentional",), fps=10, size=(160, 120), workers=0, renderer="moderngl")
    assert result["renderer"] == "moderngl" and not result["notes"], result["notes"]
    manifest = read_export_manifest(out_cli / "manifest.json")
    assert manifest.renderer == "moderngl" and manifest.renderer_version == gl.version()
    assert manifest.renderer_version.startswith("moderngl ") and f"bake {gl.BAKE_VERSION}" in manifest.renderer_version
    for task in manifest.tasks:
        for view in ("front_view.mp4", "plan_view.mp4"):
            assert sha256_file(out_cli / task.folder / view) == sha256_file(tmp_path / "api" / task.folder / view)


def test_a_study_build_takes_the_renderer_and_its_manifest_names_it(tmp_path: Path) -> None:
    from tui.cli import main

    study = tmp_path / "one.toml"
    study.write_text(
        'name = "one"\nseed = 1\nframes = ["intentional"]\nviews = ["plan", "front"]\nfps = 2\nsize = "64x48"\n'
        'llm = "rules"\ndesign = "between"\n\n[[task]]\nid = "table"\nworld = "small_house"\n'
        'steps = [{ say = "Go to the kitchen table" }, { until = "arrived", timeout = 60 }]\n'
    )
    out = tmp_path / "set"
    args = ["stimuli", "build", str(study), "--out", str(out), "--workers", "1", "--quiet", "--renderer", "moderngl"]
    assert main(args) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert (manifest["renderer"], manifest["renderer_version"]) == ("moderngl", gl.version())
    assert manifest.get("renderer_notice") is None


def test_without_egl_the_front_view_falls_back_to_tinyrenderer_and_the_manifest_says_why(source: Path) -> None:
    """A machine with no EGL device: auto and moderngl fall back to TinyRenderer, the export's notes say why."""
    code = (
        "import json, sys\n"
        "from pathlib import Path\n"
        "from core.sim.renderer import choose\n"
        "from core.stimuli.export import export\n"
        "auto, named = choose('auto'), choose('moderngl')\n"
        "r = export(Path(sys.argv[1]), Path(sys.argv[2]), ('intentional',), fps=2, size=(64, 48), workers=0)\n"
        "print('RESULT', json.dumps([auto.name, auto.notice, named.name, named.notice, r['renderer'], r['notes']]))\n"
    )
    out = source.parent / "no-egl"
    env = {
        **os.environ,
        "PYTHONPATH": str(ROOT),
        "__EGL_VENDOR_LIBRARY_FILENAMES": "/nonexistent/vendor.json",
        "MENTALIST_RENDERER": "",  # "auto" as a user has it, not the tests' TinyRenderer
    }
    done = subprocess.run(
        [sys.executable, "-c", code, str(source), str(out)], capture_output=True, text=True, env=env, timeout=300
    )
    assert done.returncode == 0, done.stderr[-1500:]
    line = next(ln for ln in done.stdout.splitlines() if ln.startswith("RESULT "))
    auto, auto_notice, named, named_notice, used, notes = json.loads(line[len("RESULT ") :])
    assert (auto, named, used) == ("tiny", "tiny", "tiny")
    assert auto_notice.startswith("EGL renderer unavailable (no EGL context") and "TinyRenderer" in auto_notice
    assert named_notice.startswith("moderngl renderer unavailable (no EGL context")
    manifest = read_export_manifest(out / "manifest.json")
    assert manifest.renderer == "tiny" and manifest.notes == notes == [auto_notice]
    assert manifest.renderer_version == renderer.version("tiny")
