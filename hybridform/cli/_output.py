"""Output files of the verbs: checked before any work, written so nothing is destroyed.

:func:`check_output_file` runs before a verb simulates or certifies, so a bad path costs
nothing: ``-`` means standard output; a regular file (or a missing one in an existing,
writable directory) is fine; a symbolic link is written *through* (its target is
replaced, the link stays); a directory, FIFO, device or socket is refused. Writability is
probed by creating (and removing) a temporary file next to the target, which also catches
directories the process may not write (``/proc``, read-only mounts) when ``os.access``
would say yes (root).

:func:`write_output_file` writes a temporary file in the target's directory and renames it
over the target (readers see the old file or the new one), with the permissions a new file
gets under the umask (normally 0644), not the 0600 of :func:`tempfile.mkstemp`.
:func:`check_cache` checks ``$HYBRIDFORM_CACHE`` the same way before a verb needs it.
"""

from __future__ import annotations

import os
import stat
import sys
import tempfile

from hybridform.errors import HybridformError

__all__ = ["check_output_file", "write_output_file", "check_cache", "STDOUT"]

STDOUT = "-"
"""The path meaning standard output."""


class OutputError(HybridformError):
    """An output path that cannot receive the verb's result (exit 2, before any work)."""


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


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
    """Write ``text`` to ``path`` atomically (``-``: ``stdout``, default :data:`sys.stdout`)."""
    if path == STDOUT:
        stream = stdout if stdout is not None else sys.stdout
        stream.write(text if text.endswith("\n") else text + "\n")
        stream.flush()
        return
    check_output_file(path, option)
    target = _resolve(path)
    fd, tmp = tempfile.mkstemp(dir=os.path.dirname(os.path.abspath(target)), prefix=".hybridform-",
                               suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, target)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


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
