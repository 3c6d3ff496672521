"""Files written so that nothing is destroyed: the one atomic writer of every stage.

:func:`write_atomic` writes a temporary file in the target's directory and renames it over
the target (``os.replace``): a reader sees the old file or the new one, never half of one,
and a failure (disk full, Ctrl-C) removes the temporary file and leaves the old one as it
was. The new file gets the permissions a newly created file gets under the process umask
(normally 0644), not the 0600 of :func:`tempfile.mkstemp`.

The umask is *read*, never set: :func:`umask` takes it from ``/proc/self/status`` (Linux
4.7 and later) and elsewhere from the mode the kernel gives a freshly created probe file;
setting it to read it back (``os.umask(m); os.umask(old)``) would race with every other
thread creating files meanwhile.

Leaf module: imports nothing from hybridform, so every stage can use it.
"""

from __future__ import annotations

import os
import tempfile

__all__ = ["umask", "new_file_mode", "new_dir_mode", "write_atomic"]


def _umask_from_proc() -> int | None:
    try:
        with open("/proc/self/status", encoding="ascii", errors="replace") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        return None
    return None


def _umask_from_probe() -> int:
    d = tempfile.mkdtemp(prefix=".hybridform-umask-")
    try:
        probe = os.path.join(d, "probe")
        os.close(os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o777))
        return 0o777 & ~os.stat(probe).st_mode & 0o777
    finally:
        for name in os.listdir(d):
            os.unlink(os.path.join(d, name))
        os.rmdir(d)


def umask() -> int:
    """The process umask, read without changing it (see the module docstring)."""
    mask = _umask_from_proc()
    return _umask_from_probe() if mask is None else mask


def new_file_mode() -> int:
    """The permissions of a newly created regular file (``0o666 & ~umask``)."""
    return 0o666 & ~umask()


def new_dir_mode() -> int:
    """The permissions of a newly created directory (``0o777 & ~umask``)."""
    return 0o777 & ~umask()


def write_atomic(path: str | os.PathLike, data: str | bytes, *, encoding: str = "utf-8") -> None:
    """Write ``data`` to ``path`` atomically (see the module docstring).

    A symbolic link at ``path`` is written through: its target is replaced, the link stays.
    Raises ``OSError`` as the file system does (the caller turns it into a message).
    """
    target = os.path.realpath(path) if os.path.islink(path) else os.fspath(path)
    directory = os.path.dirname(os.path.abspath(target))
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{os.path.basename(target)}-", suffix=".tmp")
    try:
        try:
            os.fchmod(fd, new_file_mode())
            fh = os.fdopen(fd, "wb")
        except BaseException:
            os.close(fd)
            raise
        with fh:
            fh.write(data.encode(encoding) if isinstance(data, str) else data)
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
