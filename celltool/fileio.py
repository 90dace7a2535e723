"""Writing output files: the one place every command that writes a file goes through.

Rules (the same for every command, and the same message for each refusal):

* an existing file is never replaced unless the command was given ``--force``;
* an output is never one of the command's own input files, not even with ``--force``;
* whether the output can be created is checked *before* any work starts (:func:`check_output`): its
  directory exists and is writable, the path is not a directory and it can be encoded as a file name
  (a path that is not valid UTF-8 is refused, so no file with a mangled name is ever created);
* the content goes to a temporary file in the same directory that is renamed into place when it is
  complete (:func:`atomic_output`, :func:`write_text`), so a reader never sees a partial file and an
  interrupted command leaves the old file (or none) behind. Without ``--force`` the rename refuses to
  replace a file that appeared meanwhile (a hard link, which fails when the name exists).

Every refusal is a :class:`celltool.errors.UsageError` (exit code 2) naming the path.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterable, Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any

from celltool.errors import UsageError

#: Temporary files are named ``.<name>.<random>.part<suffix>`` beside the output (the suffix kept
#: so writers that look at it still see it).
TMP_MARK = ".part"


def display(path: str | os.PathLike[str]) -> str:
    """A path for a message, printable whatever bytes it holds (undecodable bytes as ``\\xNN``)."""
    text = os.fspath(path)
    if isinstance(text, bytes):
        text = text.decode("utf-8", "backslashreplace")
    return text.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")


def exists_message(path: str | os.PathLike[str], what: str = "output file") -> str:
    """The one message of a refused overwrite."""
    return f"{what} {display(path)} exists; choose another name or pass --force"


def check_output(
    path: str | os.PathLike[str],
    *,
    force: bool = False,
    what: str = "output file",
    inputs: Iterable[str | os.PathLike[str] | None] = (),
) -> Path:
    """Check, before any work, that ``path`` can be created; return it as a Path.

    Args:
        path: the output file.
        force: an existing file may be replaced (``--force``).
        what: how messages name the file ("result file", "scene file", ...).
        inputs: the command's input files: the output may be none of them.

    Raises:
        UsageError: the path is not valid UTF-8, is a directory, is an input of the command, exists
            (without ``force``), or its directory does not exist or is not writable.
    """
    p = Path(path)
    name = display(p)
    try:
        os.fspath(p).encode("utf-8")
    except UnicodeEncodeError:
        raise UsageError(f"{what} {name}: the path is not valid UTF-8; choose a UTF-8 file name") from None
    if not p.name or p.name in (".", ".."):
        raise UsageError(f"{what} {name} is not a file name")
    if p.is_dir():
        raise UsageError(f"{what} {name} is a directory; give a file name")
    for other in inputs:
        if other is None:
            continue
        with suppress(OSError):
            if p.exists() and Path(other).exists() and os.path.samefile(p, other):
                raise UsageError(f"{what} {name} is also an input of the command; choose another name")
    if (p.exists() or p.is_symlink()) and not force:
        raise UsageError(exists_message(p, what))
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        reason = "is not a directory" if parent.exists() else "does not exist"
        raise UsageError(f"cannot write {what} {name}: directory {display(parent)} {reason}")
    if not os.access(parent, os.W_OK | os.X_OK) or not _can_create(parent):
        raise UsageError(f"cannot write {what} {name}: directory {display(parent)} is not writable")
    if p.exists() and not p.is_file():
        raise UsageError(f"{what} {name} exists and is not a regular file")
    return p


def _can_create(directory: Path) -> bool:
    """Whether a file can really be created in ``directory`` (a read-only file system, or a place
    where even root cannot write, passes ``os.access``)."""
    try:
        fd, name = tempfile.mkstemp(prefix=".celltool-probe.", dir=directory)
    except OSError:
        return False
    os.close(fd)
    with suppress(OSError):
        os.unlink(name)
    return True


def _mode() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


@contextmanager
def atomic_output(
    path: str | os.PathLike[str],
    *,
    force: bool = False,
    what: str = "output file",
    inputs: Iterable[str | os.PathLike[str] | None] = (),
) -> Iterator[Path]:
    """Write a file atomically: yields a temporary path in the output's directory; when the block ends
    without an exception the temporary file is renamed to ``path`` (else it is removed).

    Raises:
        UsageError: see :func:`check_output`; also when, without ``force``, ``path`` appeared while the
            content was written, or the file cannot be written.
    """
    p = check_output(path, force=force, what=what, inputs=inputs)
    parent = p.parent if str(p.parent) else Path(".")
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{p.stem}.", suffix=f"{TMP_MARK}{p.suffix}", dir=parent)
    except OSError as exc:
        raise UsageError(f"cannot write {what} {display(p)}: {exc.strerror or exc}") from None
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        os.chmod(tmp, _mode())
        if force:
            os.replace(tmp, p)
        else:
            try:
                os.link(tmp, p)  # fails if the name exists: never replaces a file that appeared meanwhile
            except FileExistsError:
                raise UsageError(exists_message(p, what)) from None
            except OSError:  # a file system without hard links
                if p.exists():
                    raise UsageError(exists_message(p, what)) from None
                os.replace(tmp, p)
    except OSError as exc:
        raise UsageError(f"cannot write {what} {display(p)}: {exc.strerror or exc}") from None
    finally:
        with suppress(OSError):
            tmp.unlink()


def write_text(
    path: str | os.PathLike[str],
    text: str,
    *,
    force: bool = False,
    what: str = "output file",
    inputs: Iterable[str | os.PathLike[str] | None] = (),
) -> Path:
    """Write ``text`` (UTF-8) to ``path`` through :func:`atomic_output`; returns the path."""
    with atomic_output(path, force=force, what=what, inputs=inputs) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


# --------------------------------------------------------------------------------------------------
# reading JSON input files

#: The deepest nesting of a JSON input file celltool reads (scene, module library, population,
#: ``-o`` value); real files are less than 10 levels deep.
MAX_JSON_DEPTH = 64


class JSONDepthError(ValueError):
    """A JSON text nested deeper than :data:`MAX_JSON_DEPTH` levels."""

    def __init__(self) -> None:
        super().__init__(f"JSON nested deeper than {MAX_JSON_DEPTH} levels")


def loads_json(text: str) -> Any:
    """``json.loads`` that refuses texts nested deeper than :data:`MAX_JSON_DEPTH` levels.

    Raises:
        json.JSONDecodeError: not JSON.
        JSONDepthError: nested too deeply (also where the parser itself would run out of stack).
    """
    try:
        data = json.loads(text)
    except RecursionError:
        raise JSONDepthError() from None
    stack = [(data, 1)]
    while stack:  # iterative: the check itself never recurses
        obj, depth = stack.pop()
        if isinstance(obj, dict):
            children: Iterable[Any] = obj.values()
        elif isinstance(obj, list):
            children = obj
        else:
            continue
        if depth > MAX_JSON_DEPTH:
            raise JSONDepthError()
        stack.extend((c, depth + 1) for c in children if isinstance(c, dict | list))
    return data
