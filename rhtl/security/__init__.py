"""Authenticated zenoh for a lab: certificates, access rules, and loading them per role.

* :mod:`rhtl.security.layout` — the roles and the files of a role's directory.
* :mod:`rhtl.security.certificates` — the CA and role certificates (``cryptography``).
* :mod:`rhtl.security.access_rules` — a role's zenoh ``access_control``, generated from
  :func:`rhtl.keys.role_traffic`.
* :mod:`rhtl.security.session_settings` — a role's zenoh TLS + access-control settings.
* :mod:`rhtl.security.lab_init` — ``rhtl security init DIR`` writes a lab's material.
* :mod:`rhtl.security.role_material` — loads and validates ``DIR/<role>/`` into a
  :class:`~rhtl.security.role_material.RoleSecurity`.
* :mod:`rhtl.security.environment` — how a process finds its material (``RHTL_SECURITY``),
  the ``--security DIR`` argument, and whether the SITL's test interface may exist.

Nothing here runs at import; ``cryptography`` is imported only by the modules that need it.
"""

from __future__ import annotations

from rhtl.errors import RhtlError


class SecurityError(RhtlError, ValueError):
    """Security material that is missing, invalid or not the role's: one line naming the
    file and what is wrong (bad input: exit status 2)."""
