"""``mentalist run`` (the default command) and ``mentalist replay``: the two commands that open an app.

The Textual apps are imported here only when a command opens one.
"""

from __future__ import annotations

import gc
from pathlib import Path

import rich_click as click

from tui.cli.options import frame_option, language_option, llm_option, renderer_option, world_option


@click.command("run")
@world_option()
@frame_option(default="intentional", draw=True, help="intentional | teleological | mechanistic | draw")
@llm_option()
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--no-record", is_flag=True, help="do not record the session")
@click.option(
    "--recordings",
    type=click.Path(file_okay=False, path_type=Path),
    default="recordings",
    help="folder for recordings (default: recordings/)",
)
@click.option(
    "--speed",
    type=click.FloatRange(min=0, min_open=True),
    default=1.0,
    show_default=True,
    help="sim speed relative to real time",
)
@click.option("--lidar", is_flag=True, help="draw the lidar returns on the plan view")
@renderer_option("the camera pane")
@language_option("the robot's language (en, it): its prompts (a model backend) or phrasings (rules), and place names")
def run(
    world: str,
    frame: str,
    llm: str,
    seed: int,
    no_record: bool,
    recordings: Path,
    speed: float,
    lidar: bool,
    renderer: str,
    language: str,
) -> int:
    """Open the app (the default when no command is given); a bad --llm is a usage error (tui.cli's root)."""
    gc.disable()  # held for the start-up, from before the app's imports to its first screen (tui.app._settle_gc)
    try:
        from tui.app import AppConfig, run_app
    except BaseException:
        gc.enable()
        raise

    config = AppConfig(
        world=world,
        frame=frame,
        llm=llm,
        seed=seed,
        record=not no_record,
        recordings_dir=recordings,
        speed=speed,
        show_lidar=lidar,
        renderer=renderer,
        language=language,
    )
    return run_app(config)


@click.command("replay")
@click.argument("recording", type=click.Path(dir_okay=False, path_type=Path), help="a recording (.mcap)")
@click.option("--paused", is_flag=True, help="start paused")
def replay(recording: Path, paused: bool) -> int:
    """Open a recording in the app: play, seek, re-narrate."""
    from tui.replay_app import ReplayApp

    app = ReplayApp(str(recording), autoplay=not paused)  # a RecordingError is a usage error (tui.cli's root)
    app.run()
    if app.renarrated:
        print(f"re-narrated recording: {app.renarrated}")
    return 0


COMMANDS = (run, replay)
