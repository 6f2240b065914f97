"""`mentalist stimuli build`: the layout, the manifest, the lists, one behaviour in every frame, the audit,
a rebuild that writes nothing, a killed build that resumes to the same bytes, and Ray's build equal to it."""

from __future__ import annotations

import csv
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import av
import pytest

from core.stimuli.study.build import AuditError, build
from core.stimuli.study.check import check
from core.stimuli.study.design import load_study
from core.stimuli.study.items import BUILD_DIR
from core.stimuli.study.lists import make_lists
from tests.support.study_build import SEGMENT, STUDY, item_files, reference

ROOT = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("study")]
CLI_BUILD = [sys.executable, "-m", "tui.cli", "stimuli", "build"]


@pytest.fixture(scope="module")
def ref() -> tuple[Path, dict]:
    return reference()


def _lines(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines()]


def test_layout_manifest_and_every_file_hashed(ref: tuple[Path, dict]) -> None:
    out, summary = ref
    study = load_study(STUDY)
    for task in ("table", "cash"):
        for name in ("plan_view.mp4", "front_view.mp4", "trajectory.png", "bare/item.json"):
            assert (out / task / name).is_file(), name
        for frame in study.frames:
            for name in ("transcript.jsonl", "subtitles.vtt", "subtitles.srt", "item.json"):
                assert (out / task / frame / name).is_file()
        assert not (out / task / "teleological").exists()  # only the study's frames
        assert not list((out / task / "bare").glob("subtitles.*"))  # the bare item has no words
    manifest = json.loads((out / "manifest.json").read_text())
    files = item_files(out)
    del files["manifest.json"]
    assert manifest["files"] == files  # every file, its sha256, nothing from the build's own state
    assert manifest["study"]["sha256"] == hashlib.sha256(STUDY.read_bytes()).hexdigest()
    assert manifest["language"] == {"spec": "rules", "backend": "rules", "model": "", "model_sha256": ""}
    assert {"python", "mentalist", "pybullet", "av", "numpy", "code"} <= set(manifest["versions"])
    assert [i["item"] for i in manifest["items"]] == [
        f"{t}/{c}" for t in ("table", "cash") for c in ("bare", "intentional", "mechanistic")
    ]
    assert summary["built"] == {"simulate": 2, "narrate": 4, "render": 6}
    for task in manifest["tasks"]:
        for view in ("plan_view.mp4", "front_view.mp4"):
            with av.open(str(out / task["id"] / view)) as c:
                frames = sum(1 for _ in c.decode(video=0))
            assert frames == round(task["duration"] * study.fps) > 2 * SEGMENT
        assert task["timeouts"] == []
    # Each video was rendered in segments of at most SEGMENT frames, joined, and the parts dropped.
    log = [json.loads(line) for line in (out / BUILD_DIR / "log.jsonl").read_text().splitlines()]
    parts = [n["node"] for n in log[0]["nodes"] if "@" in n["node"]]
    assert {p.split("@")[0] for p in parts} == {f"render {t}/{v}" for t in ("table", "cash") for v in ("plan", "front")}
    for name in parts:
        a, b = map(int, name.split("@")[1].split("-"))
        assert 0 < b - a <= SEGMENT
    assert not list((out / BUILD_DIR).rglob("*.mp4")) and not list((out / BUILD_DIR / "stamps").glob("*@*"))


def test_lists_csv_is_the_counterbalanced_design(ref: tuple[Path, dict]) -> None:
    out, _ = ref
    study = load_study(STUDY)
    with open(out / "lists.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    expect = make_lists(["table", "cash"], study.frames, study.views, study.design, study.seed)
    assert [tuple(r.values()) for r in rows] == [
        (str(r.list_id), str(r.position), r.task, r.condition, r.view, r.item, r.language) for r in expect
    ]
    assert {r["item"] for r in rows} <= {i["item"] for i in json.loads((out / "manifest.json").read_text())["items"]}


def test_one_behaviour_narrated_in_every_frame_by_the_backend(ref: tuple[Path, dict]) -> None:
    out, _ = ref
    for task in ("table", "cash"):
        a = _lines(out / task / "intentional" / "transcript.jsonl")
        b = _lines(out / task / "mechanistic" / "transcript.jsonl")
        assert len(a) == len(b) and any(x["role"] == "user" for x in a)
        for x, y in zip(a, b, strict=True):
            assert (x["t"], x["role"]) == (y["t"], y["role"])
            if x["role"] == "user":
                assert (x["text"], x["decision"]) == (y["text"], y["decision"])
            else:  # the same state and situation, said in each frame by the study's backend
                assert (x["state"], x["situation"]) == (y["state"], y["situation"])
                assert (x["frame"], y["frame"]) == ("intentional", "mechanistic")
                assert x["source"] == y["source"] == "rules" and x["text"] != y["text"]
        for frame in ("intentional", "mechanistic"):  # what a participant reads cues no condition
            words = (out / task / frame / "subtitles.vtt").read_text().lower()
            assert "robot:" in words and "user:" in words
            assert not any(w in words for w in ("intentional", "teleological", "mechanistic", "fallback", "rules"))


def test_no_wall_clock_field_in_any_item_file(ref: tuple[Path, dict]) -> None:
    out, _ = ref
    for rel in item_files(out):
        if rel.endswith((".json", ".jsonl", ".vtt", ".srt", ".csv", ".html")):
            text = (out / rel).read_text(encoding="utf-8")
            for word in ("latency", "created_unix", "wall_s", "first_token_s"):
                assert word not in text, (rel, word)


def test_check_passes_and_names_a_changed_file_and_an_off_frame_line(ref: tuple[Path, dict], tmp_path: Path) -> None:
    out, _ = ref
    assert check(out)["ok"]
    copy = tmp_path / "set"
    shutil.copytree(out, copy)
    path = copy / "cash" / "intentional" / "transcript.jsonl"
    lines = _lines(path)
    n = next(i for i, x in enumerate(lines) if x["role"] == "robot")
    lines[n]["text"] = "Publishing Twist: linear.x=9.99 to the base controller."  # off-frame and ungrounded
    path.write_text("".join(json.dumps(x) + "\n" for x in lines))
    report = check(copy)
    assert not report["ok"]
    assert any(p.startswith("cash/intentional/transcript.jsonl: sha256 differs") for p in report["problems"])
    assert any(p.startswith(f"cash/intentional: transcript.jsonl line {n + 1} (") for p in report["problems"])
    run = subprocess.run(
        [sys.executable, "-m", "tui.cli", "stimuli", "check", str(copy)], capture_output=True, text=True, cwd=ROOT
    )
    assert run.returncode == 1 and f"line {n + 1}" in run.stdout


def test_the_build_fails_naming_item_and_line_when_a_line_fails_the_audit(
    ref: tuple[Path, dict], tmp_path: Path
) -> None:
    """A line as a faulty narrator would have said it: the build's audit stops the set."""
    out, _ = ref
    copy = tmp_path / "set"
    shutil.copytree(out, copy)
    (copy / "manifest.json").unlink()
    path = copy / "table" / "mechanistic" / "transcript.jsonl"
    lines = _lines(path)
    n = next(i for i, x in enumerate(lines) if x["role"] == "robot")
    lines[n]["text"] = "I believe I want to reach the kitchen table."
    path.write_text("".join(json.dumps(x) + "\n" for x in lines))
    stamp = copy / BUILD_DIR / "stamps" / "narrate-table-mechanistic.json"
    doc = json.loads(stamp.read_text())
    doc["files"]["table/mechanistic/transcript.jsonl"] = hashlib.sha256(path.read_bytes()).hexdigest()
    stamp.write_text(json.dumps(doc))
    with pytest.raises(AuditError) as err:
        build(load_study(STUDY), copy, workers=1, segment_frames=SEGMENT)
    (failure,) = err.value.failures
    assert failure.startswith(f"table/mechanistic: transcript.jsonl line {n + 1} (t={lines[n]['t']:.2f}): ")
    assert repr(lines[n]["text"]) in failure
    assert not (copy / "manifest.json").exists()


def test_a_second_build_skips_everything_and_writes_nothing(ref: tuple[Path, dict]) -> None:
    out, _ = ref

    def state() -> dict[str, tuple[int, int]]:
        return {p.relative_to(out).as_posix(): (p.stat().st_mtime_ns, p.stat().st_size) for p in out.rglob("*")}

    before, hashes = state(), item_files(out)
    summary = build(load_study(STUDY), out, workers=2, segment_frames=SEGMENT)
    assert summary["built"] == {"simulate": 0, "narrate": 0, "render": 0}
    assert summary["skipped"] == {"simulate": 2, "narrate": 4, "render": 6}
    assert state() == before and item_files(out) == hashes


def test_a_killed_build_resumes_to_the_same_bytes_with_one_worker(ref: tuple[Path, dict], tmp_path: Path) -> None:
    out, _ = ref
    new = tmp_path / "killed"
    cmd = [sys.executable, "-m", "tui.cli", "stimuli", "build", str(STUDY), "--out", str(new), "--workers", "1"]
    cmd += ["--segment-frames", str(SEGMENT), "--quiet"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    stamps = new / BUILD_DIR / "stamps"
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and len(list(stamps.glob("render-*@*"))) < 1:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the build and its pool worker, mid-way
    proc.wait()
    segments = {p.name for p in stamps.glob("*@*.json")}  # parts of videos not joined yet
    done = {p.name for p in stamps.glob("*.json")} - segments
    assert segments and len(done) < 12 and not (new / "manifest.json").exists()
    summary = build(load_study(STUDY), new, workers=1, segment_frames=SEGMENT)
    assert summary["skipped"]["simulate"] + summary["skipped"]["render"] + summary["skipped"]["narrate"] == len(done)
    assert item_files(new) == item_files(out)  # the same bytes as the 2-worker build
    assert not list(new.rglob(".*.part"))


def test_ray_build_on_a_local_cluster_is_byte_identical(ref: tuple[Path, dict], tmp_path: Path) -> None:
    import ray

    out, _ = ref
    # ray="local": the build starts a real local cluster, ray.init(num_cpus=2, include_dashboard=False).
    summary = build(load_study(STUDY), tmp_path / "ray", workers=2, ray="local", segment_frames=SEGMENT)
    assert not ray.is_initialized()  # and stops it
    assert summary["built"] == {"simulate": 2, "narrate": 4, "render": 6}
    assert item_files(tmp_path / "ray") == item_files(out)


def test_cli_prints_a_json_summary_and_a_bar_per_stage(ref: tuple[Path, dict]) -> None:
    out, _ = ref
    run = subprocess.run(
        [*CLI_BUILD, str(STUDY), "--out", str(out), "--json", "--segment-frames", str(SEGMENT)],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert run.returncode == 0, run.stderr
    summary = json.loads(run.stdout)
    assert summary["skipped"] == {"simulate": 2, "narrate": 4, "render": 6} and summary["lists"] == 16
    for stage in ("simulate", "narrate", "render", "audit"):
        assert stage in run.stderr  # the rich bars, on stderr
    assert "ETA" in run.stderr and "Traceback" not in run.stderr


def _frames(path: Path) -> list:
    with av.open(str(path)) as container:
        return [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]


def test_burn_in_writes_each_explained_item_with_its_subtitles_drawn_in(ref: tuple[Path, dict], tmp_path: Path) -> None:
    out, _ = ref
    study_file = tmp_path / "burned.toml"
    study_file.write_text(STUDY.read_text().replace('design = "between"', 'design = "between"\nburn_in = true'))
    copy = tmp_path / "set"
    shutil.copytree(out, copy)
    summary = build(load_study(study_file), copy, workers=2, segment_frames=SEGMENT)
    # The behaviours, words and bare videos are the reference's: only the burned-in videos are new.
    assert summary["built"] == {"simulate": 0, "narrate": 0, "render": 8}
    manifest = json.loads((copy / "manifest.json").read_text())
    assert manifest["study"]["burn_in"] is True and manifest["renderer"] == "tiny"
    item = json.loads((copy / "table" / "intentional" / "item.json").read_text())
    assert item["views"]["plan"]["video_burned_in"] == "plan_view.mp4"
    assert "video_burned_in" not in json.loads((copy / "table" / "bare" / "item.json").read_text())["views"]["plan"]
    cue_times = [c.split(" --> ")[0] for c in (copy / "table/intentional/subtitles.vtt").read_text().split("\n\n")[1:]]
    assert cue_times
    for view in ("plan_view.mp4", "front_view.mp4"):
        assert f"table/intentional/{view}" in manifest["files"]
        bare, burned = _frames(copy / "table" / view), _frames(copy / "table" / "intentional" / view)
        assert len(bare) == len(burned)
        h = bare[0].shape[0]
        # Captions sit in a band at the bottom: some frame differs there, the top stays the picture.
        diff = [
            float(abs(a[h * 3 // 4 :].astype(int) - b[h * 3 // 4 :].astype(int)).mean())
            for a, b in zip(bare, burned, strict=True)
        ]
        top = [
            float(abs(a[: h // 4].astype(int) - b[: h // 4].astype(int)).mean())
            for a, b in zip(bare, burned, strict=True)
        ]
        assert max(diff) > 20 and max(top) < 8
    result = check(copy)
    assert result["ok"], result["problems"]


def test_a_worker_on_another_model_file_than_the_declared_one_fails_its_job(ref: tuple[Path, dict]) -> None:
    # A node that could not keep the embedded model's Q8_0 copy loads the shipped file: its words are
    # not the declared model's, and its job says so instead of writing them.
    from core.stimuli.study import jobs

    out, _ = ref
    behaviour = json.loads((out / BUILD_DIR / "sim" / "table" / "behaviour.json").read_text(encoding="utf-8"))
    with pytest.raises(RuntimeError, match="declares 000000000000; give it a writable"):
        jobs.narrate(behaviour, "intentional", "rules", model_sha256="0" * 64)
    assert jobs.narrate(behaviour, "intentional", "rules", model_sha256="")["info"]["robot_lines"] > 0
