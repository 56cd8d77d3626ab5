"""Fixtures for the security tests: a lab made by ``rhtl security init`` and a rogue one
(another CA, the same role names), and no ``RHTL_SECURITY`` leaking in from the shell."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import ExitStack
from pathlib import Path

import pytest

from rhtl.security.lab_init import init_lab


@pytest.fixture(scope="session")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A lab's material; tests must not change it (copy it first: ``lab_copy``)."""
    path = tmp_path_factory.mktemp("lab") / "lab"
    init_lab(path)
    return path


@pytest.fixture(scope="session")
def rogue_lab(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """What an attacker makes with the same tool: its own CA, certificates with the same
    common names."""
    path = tmp_path_factory.mktemp("rogue") / "lab"
    init_lab(path)
    return path


@pytest.fixture(autouse=True)
def _no_ambient_security(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("RHTL_SECURITY", raising=False)
    monkeypatch.delenv("RHTL_SECURITY_ROLE", raising=False)


@pytest.fixture
def sessions() -> Iterator[ExitStack]:
    """Close every session a test opens (``sessions.enter_context(s)``)."""
    with ExitStack() as stack:
        yield stack
