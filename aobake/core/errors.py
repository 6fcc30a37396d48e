"""The exceptions aobake raises, and the exit code the CLI gives each.

Every message says what failed, where (file, flag or setting) and how to fix
it.  The library never prints or exits; the CLI maps these to exit codes.
"""

from __future__ import annotations


class AobakeError(Exception):
    """Base class of every error aobake raises on purpose."""

    exit_code = 1


class SettingsError(AobakeError):
    """A setting is out of range, or two settings conflict."""

    exit_code = 2


class LoadError(AobakeError):
    """An input file is unreadable, truncated, corrupt or unsupported."""

    exit_code = 3


class InvalidMeshError(LoadError):
    """The file reads, but holds nothing that can be baked (no triangles, NaN)."""


class OutputError(AobakeError):
    """The output can't be written where or how it was asked for."""

    exit_code = 1


class ResourceError(AobakeError):
    """The bake would need more memory than the machine has: refused before allocating."""

    exit_code = 1


# Exit codes, stated once (the CLI and README use these).
EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2
EXIT_BAD_INPUT = 3
