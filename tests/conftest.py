"""Shared pytest configuration. Fixtures that start services live in the modules of the
part that owns the service (e.g. ``sitl.testing``) and are re-exported here.

``sitl`` starts the bundled SITL (``sitl.testing.start_sitl``) on free ports for one test
and stops it afterwards. Parametrise it indirectly with a dict of ``start_sitl`` keyword
arguments, e.g.::

    @pytest.mark.parametrize("sitl", [{"autopilot": "ardupilot", "speed": 4}], indirect=True)
    def test_guided(sitl): ...

Defaults: the paper mission, PX4 flavour, ``speed=4``, no camera, no GCS link.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent
DEFAULT_SITL_MISSION = REPO_ROOT / "missions" / "paper.toml"


@pytest.fixture
def sitl(request: pytest.FixtureRequest) -> Iterator[Any]:
    from sitl.testing import start_sitl

    kwargs: dict[str, Any] = {"speed": 4.0, "autopilot": "px4", "timeout_s": 30.0}
    kwargs.update(getattr(request, "param", None) or {})
    mission = kwargs.pop("mission", DEFAULT_SITL_MISSION)
    with start_sitl(mission, **kwargs) as handle:
        yield handle


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """A test that uses the ``sitl`` fixture starts the SITL: it is ``slow`` (the fast lane,
    ``pytest -m "not slow"``, leaves it out). Tests that start it themselves carry the mark
    in their module."""
    for item in items:
        if "sitl" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.slow)
