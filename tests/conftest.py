"""Shared fixtures: worlds are parsed once per test process."""

from __future__ import annotations

import functools

import pytest

from core.world import World, load_world


@functools.cache
def world(name: str) -> World:
    return load_world(name)


@pytest.fixture(params=["bookstore", "small_house"])
def any_world(request) -> World:
    return world(request.param)
