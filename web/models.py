"""The JSON bodies of the API, validated before anything reaches the study (422 with the field otherwise)."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field


def _storable(value: str) -> str:
    # Stored verbatim, but it must be storable anywhere: PostgreSQL refuses NUL, and UTF-8 lone surrogates.
    if "\x00" in value:
        raise ValueError("text may not contain NUL characters")
    try:
        value.encode("utf-8")
    except UnicodeEncodeError:
        raise ValueError("text must be valid Unicode (no lone surrogates)") from None
    return value


def Text(max_length: int) -> type[str]:
    return Annotated[str, Field(max_length=max_length), AfterValidator(_storable)]  # type: ignore[return-value]


ExternalId = Annotated[str, Field(min_length=1, max_length=128, pattern=r"^[\x21-\x7e]+$"), AfterValidator(_storable)]
Millis = Annotated[int, Field(ge=0, le=7 * 24 * 3600 * 1000)]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class StartRequest(Strict):
    """Start (or resume by external id) a session; the Prolific URL parameters are kept."""

    PROLIFIC_PID: ExternalId | None = None
    STUDY_ID: ExternalId | None = None
    SESSION_ID: ExternalId | None = None


class ConsentRequest(Strict):
    agree: bool


class Empty(Strict):
    pass


class VideoReport(Strict):
    """How the item's video went: played to the end, or failed to load (after ``attempts`` tries)."""

    status: Literal["ended", "failed"]
    error: Text(500) | None = None
    play_ms: Millis | None = None
    attempts: Annotated[int, Field(ge=1, le=100)] = 1


class IstAnswer(Strict):
    """The slider: where the handle ended (0..100 from the left) and when it was first moved."""

    handle: Annotated[int, Field(ge=0, le=1000)]
    first_move_ms: Millis | None = None


class ItemAnswer(Strict):
    """The measures of one item; none of them when the video failed."""

    video: VideoReport
    ist: IstAnswer | None = None
    godspeed: Annotated[list[Annotated[int, Field(ge=1, le=9)]], Field(max_length=64)] | None = None
    why: Text(20000) | None = None
    measures_ms: Millis | None = None


class EventReport(Strict):
    kind: Annotated[str, Field(max_length=32)]
    position: Annotated[int, Field(ge=0, le=100000)] | None = None
    detail: Text(500) = ""


class DebriefRequest(Strict):
    comments: Text(5000) = ""
