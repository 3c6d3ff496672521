"""Output files of the verbs: checked before any work, written so nothing is destroyed.

:func:`check_output_file` runs before a verb simulates or certifies, so a bad path costs
nothing: ``-`` means standard output; a regular file (or a missing one in an existing,
writable directory) is fine; a symbolic link is written *through* (its target is
replaced, the link stays); a directory, FIFO, device or socket is refused. Writability is
probed by creating (and removing) a temporary file next to the target, which also catches
directories the process may not write (``/proc``, read-only mounts) when ``os.access``
would say yes (root).

:func:`write_output_file` writes through :func:`hybridform._files.write_atomic` (a
temporary file renamed over the target: readers see the old file or the new one, with the
permissions a new file gets under the umask); a failure of the file system (disk full)
is an :class:`OutputError` naming the path and the cause, the old file left as it was.
:func:`check_cache` checks ``$HYBRIDFORM_CACHE`` the same way before a verb needs it.
"""

from __future__ import annotations

import os
import shlex
import shutil
import stat
import sys
import tempfile

from hybridform._files import write_atomic
from hybridform.errors import HybridformError

__all__ = ["check_output_file", "write_output_file", "check_cache", "check_compiler", "OutputError", "STDOUT"]

STDOUT = "-"
"""The path meaning standard output."""


class OutputError(HybridformError):
    """An output path that cannot receive the verb's result (exit 2, before any work)."""


def _probe(directory: str, what: str, fix: str) -> None:
    """Create and remove a temporary file in ``directory``; raise OutputError if impossible."""
    try:
        fd, tmp = tempfile.mkstemp(dir=directory, prefix=".hybridform-probe-")
    except OSError as exc:
        raise OutputError(f"{what}: cannot write in {directory} ({exc.strerror or exc}); fix: {fix}") from None
    os.close(fd)
    try:
        os.unlink(tmp)
    except OSError:
        pass


def _resolve(path: str) -> str:
    """The file a write to ``path`` lands in: a symbolic link's final target."""
    return os.path.realpath(path) if os.path.islink(path) else path


def check_output_file(path: str, option: str = "--json") -> None:
    """Raise :class:`OutputError` unless ``path`` can receive an output file (see module doc)."""
    if path == STDOUT:
        return
    if not path.strip():
        raise OutputError(f"{option} {path!r}: an empty path; fix: give a file name, e.g. {option} run.json, or "
                          f"{option} - for standard output")
    what = f"{option} {path}"
    example = os.path.join(path, "run.json")
    target = _resolve(path)
    try:
        st = os.stat(target)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise OutputError(f"{what}: cannot inspect it ({exc.strerror or exc}); fix: choose another path") from None
    if st is not None:
        if stat.S_ISDIR(st.st_mode):
            raise OutputError(f"{what}: is a directory; fix: give a file name, e.g. {option} {example}")
        if not stat.S_ISREG(st.st_mode):
            kind = ("a FIFO" if stat.S_ISFIFO(st.st_mode) else "a device" if stat.S_ISCHR(st.st_mode)
                    or stat.S_ISBLK(st.st_mode) else "a socket" if stat.S_ISSOCK(st.st_mode) else "not a regular file")
            raise OutputError(f"{what}: is {kind}, not a regular file, and would not be replaced; fix: give a "
                              f"regular file path, or {option} - for standard output")
    directory = os.path.dirname(os.path.abspath(target))
    if not os.path.isdir(directory):
        raise OutputError(f"{what}: directory {directory} does not exist; fix: create it or choose another path")
    _probe(directory, what, "choose a path in a directory you can write")


def write_output_file(path: str, text: str, option: str = "--json", stdout=None) -> None:
    """Write ``text`` to ``path`` atomically (``-``: ``stdout``, default :data:`sys.stdout`;
    a failing standard output raises ``OSError``, which the CLI reports as such)."""
    if path == STDOUT:
        stream = stdout if stdout is not None else sys.stdout
        stream.write(text if text.endswith("\n") else text + "\n")
        stream.flush()
        return
    check_output_file(path, option)
    try:
        write_atomic(path, text)
    except OSError as exc:
        raise OutputError(f"{option} {path}: writing it failed ({exc.strerror or exc}); an existing file there is "
                          f"unchanged; fix: free space or choose another path") from None


def check_cache() -> None:
    """Raise :class:`OutputError` unless the compiled-library cache can be created and written."""
    env = os.environ.get("HYBRIDFORM_CACHE")
    if not env:
        return  # the default falls back to a per-user temporary directory on its own
    what = f"HYBRIDFORM_CACHE={env}"
    fix = "point HYBRIDFORM_CACHE at a directory you can write, or unset it (default ~/.cache/hybridform)"
    if os.path.exists(env) and not os.path.isdir(env):
        raise OutputError(f"{what}: exists and is not a directory; fix: {fix}")
    try:
        os.makedirs(env, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{what}: cannot create it ({exc.strerror or exc}); fix: {fix}") from None
    _probe(env, what, fix)


def check_compiler() -> None:
    """Raise :class:`OutputError` when ``$CC`` is set but names no executable: the compiled
    simulator would otherwise be built by another compiler than the one asked for."""
    cc = os.environ.get("CC")
    if cc is None or not cc.strip():
        return
    try:
        exe = shlex.split(cc)[0]
    except ValueError:
        exe = cc
    if shutil.which(exe) is None:
        raise OutputError(f"CC={cc}: no such compiler (not found{' on PATH' if os.sep not in exe else ''}); fix: "
                          f"point CC at a C compiler, e.g. CC=gcc, or unset it (default gcc, else cc)")
