"""How a process finds its security material, and what it may do without.

* ``RHTL_SECURITY=DIR`` names the lab directory (the one ``rhtl security init`` wrote, or
  one holding the role directories copied to this machine). Every ``rhtl`` command that
  speaks zenoh has a role (``rhtl run`` is ``ground``, ``rhtl vision`` is ``vision``, ...):
  the dispatcher checks ``DIR/<role>/`` before the command starts (:func:`adopt_role`,
  exit status 2 with one line if it is missing or invalid) and records the role in
  ``RHTL_SECURITY_ROLE`` for this process, where :func:`security_from_environment` (and so
  :func:`rhtl.zenoh_config.make_config`) finds it. Children started through the dispatcher
  set their own role; a script outside the ``rhtl`` command sets ``RHTL_SECURITY_ROLE``
  itself (a test harness: ``test``).
* :func:`security_argument` is what a ``--security DIR`` option calls (argparse ``type=``),
  once the commands have one.
* :func:`test_interface_enabled` decides whether the SITL declares its control queryable.

``cryptography`` is imported only when ``RHTL_SECURITY`` is set: an unsecured run pays
nothing.
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Callable, MutableMapping
from pathlib import Path
from typing import TYPE_CHECKING

from rhtl.security import SecurityError

if TYPE_CHECKING:
    from rhtl.security.role_material import RoleSecurity

SECURITY_ENV = "RHTL_SECURITY"
ROLE_ENV = "RHTL_SECURITY_ROLE"


def _load(lab_dir: str, role: str) -> RoleSecurity:
    from rhtl.security.role_material import load_role_security

    return load_role_security(Path(lab_dir), role)


def security_from_environment(
    environ: MutableMapping[str, str] | None = None,
) -> RoleSecurity | None:
    """This process's material (``RHTL_SECURITY`` and ``RHTL_SECURITY_ROLE``), or None when
    ``RHTL_SECURITY`` is unset or empty. Raises :class:`SecurityError`."""
    env = os.environ if environ is None else environ
    lab = env.get(SECURITY_ENV, "")
    if not lab:
        return None
    role = env.get(ROLE_ENV, "")
    if not role:
        raise SecurityError(
            f"{SECURITY_ENV}={lab} is set but this process has no role: "
            f"set {ROLE_ENV} (rhtl commands set it themselves)"
        )
    return _load(lab, role)


def lab_signing_key_hex(environ: MutableMapping[str, str] | None = None) -> str | None:
    """The lab's MAVLink signing key (64 hex digits) from this process's role material, or
    None when ``RHTL_SECURITY`` is unset or the role holds none (only ground, onboard and
    sitl do). Under ``--security`` this is what signs and checks MAVLink unless
    ``--signing-key`` names another key. Raises :class:`SecurityError`."""
    security = security_from_environment(environ)
    if security is None or security.files.mavlink_key is None:
        return None
    return security.mavlink_signing_key().hex()


def adopt_role(role: str, environ: MutableMapping[str, str] | None = None) -> RoleSecurity | None:
    """For the dispatcher of a command with ``role``: when ``RHTL_SECURITY`` is set, record
    the role for this process and check its material (raises :class:`SecurityError`)."""
    env = os.environ if environ is None else environ
    if not env.get(SECURITY_ENV, ""):
        return None
    env[ROLE_ENV] = role
    return security_from_environment(env)


def security_argument(role: str) -> Callable[[str], RoleSecurity]:
    """An argparse ``type=`` for ``--security DIR`` of a command with ``role``: loads and
    checks ``DIR/<role>/``; a problem is argparse's one-line usage error (exit status 2).
    Use ``default=os.environ.get(SECURITY_ENV)`` to fall back on the environment."""

    def parse(text: str) -> RoleSecurity:
        try:
            return _load(text, role)
        except SecurityError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    parse.__name__ = "security directory"  # what argparse names in "invalid ... value"
    return parse


def test_interface_enabled(security: RoleSecurity | None, *, started_for_tests: bool) -> bool:
    """Whether the SITL may declare its control queryable (fault injection, ground truth,
    stats). Without security every zenoh peer can do anything anyway, so it stays as it
    always was; with security it exists only in a SITL started for tests, and even then
    the access rules answer only the ``test`` role."""
    return security is None or started_for_tests
