"""The celltool error tree and the process exit codes.

Every error a user can cause (bad input, unknown names, unreadable files) is a :class:`CelltoolError`.
The CLI's single error boundary (``celltool.cli.main.main``) turns one into one line on stderr and
its ``exit_code``; set ``CELLTOOL_DEBUG=1`` to see the traceback as well.
"""

from __future__ import annotations

from enum import IntEnum


class ExitCode(IntEnum):
    """Process exit codes of the ``celltool`` command (documented in README)."""

    OK = 0
    FAILURE = 1  #: an unexpected internal error (a bug: please report it)
    USAGE = 2  #: bad command line: unknown option, planner, plugin option, malformed composition string
    NO_SOLUTION = 3  #: the planner ran but found no motion (cost = inf); results are still written
    INPUT = 4  #: a malformed or inconsistent input file (module library, scene, URDF)
    PLUGIN = 5  #: a plugin failed to load or registered a conflicting name
    CACHE = 6  #: the cache directory cannot be used
    RESULTS = 7  #: a result file is unreadable or has an unknown schema
    CLUSTER = 8  #: the Dask scheduler cannot be reached, or the cluster lost a job on every worker
    PLAN_ERROR = 9  #: a planner raised on at least one job; every result is still written, errors counted
    INTERRUPTED = 130  #: Ctrl-C or SIGTERM; results finished so far are kept


class CelltoolError(Exception):
    """Base of every error celltool reports to a user as one line."""

    exit_code: ExitCode = ExitCode.FAILURE

    def __init__(self, message: str, *, exit_code: ExitCode | None = None) -> None:
        super().__init__(message)
        if exit_code is not None:
            self.exit_code = exit_code

    @property
    def message(self) -> str:
        return str(self.args[0]) if self.args else self.__class__.__name__


class UsageError(CelltoolError):
    """The command line or an API call was used wrongly."""

    exit_code = ExitCode.USAGE


class UnknownComponentError(UsageError):
    """A planner, optimizer or scenario name that no plugin registered."""


class OptionsError(UsageError):
    """Options of a component that fail validation (unknown key, wrong type, out of range)."""


class InputError(CelltoolError):
    """A malformed or inconsistent input file or value."""

    exit_code = ExitCode.INPUT


class ModuleLibraryError(InputError):
    """A module library file that cannot be read or is inconsistent."""


class CompositionError(UsageError):
    """An invalid composition: unknown module id, connectors that do not fit, too many motors."""


class SceneError(InputError):
    """A malformed or inconsistent scene file or scenario specification."""


class RobotFileError(InputError):
    """A URDF robot file that cannot be loaded as a celltool robot."""


class PluginError(CelltoolError):
    """A plugin that fails to load, misspells a hook or registers a duplicate name."""

    exit_code = ExitCode.PLUGIN


class CacheError(CelltoolError):
    """The cache directory cannot be opened or written."""

    exit_code = ExitCode.CACHE


class ResultFileError(CelltoolError):
    """A result file that is unreadable, corrupt or of an unknown schema version."""

    exit_code = ExitCode.RESULTS


class ClusterError(CelltoolError):
    """A Dask scheduler that cannot be reached, a local cluster that does not start, a job lost on every
    worker that ran it."""

    exit_code = ExitCode.CLUSTER


class RunInterrupted(CelltoolError):
    """A run stopped by Ctrl-C or SIGTERM; the message says where the finished results are."""

    exit_code = ExitCode.INTERRUPTED
