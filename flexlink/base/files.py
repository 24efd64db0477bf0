"""Atomic writes: every file the project writes appears complete or not at all.

``atomic_write(path, write)`` lets ``write(fh)`` fill a temporary file beside
``path`` (hidden, named after its writer's process), then renames it into
place. A failed or interrupted write removes its temporary file; one killed
outright leaves it for the next writer of the same path to remove
(``remove_stale_temporaries``). An operating-system error becomes an
``errors.OutputError`` that names the path and the reason in words.
"""

import errno
import os
import pathlib
import secrets

from flexlink.base.errors import OutputError

TMP_SUFFIX = ".tmp"
REASONS = {  # errno -> the reason as a user reads it
    errno.ENOSPC: "no space left on the device",
    errno.EDQUOT: "the disk quota is exceeded",
    errno.ENOTDIR: "a part of the path is a file, not a folder",
    errno.EISDIR: "it is a folder, not a file",
    errno.ENAMETOOLONG: "the name is too long",
    errno.EACCES: "permission denied",
    errno.EPERM: "operation not permitted",
    errno.EROFS: "the file system is read-only",
    errno.ENOENT: "no such file or folder",
    errno.EEXIST: "it exists already",
}


def reason(err):
    """The reason of an ``OSError`` in words (its ``strerror`` when it is none of ``REASONS``)."""
    return REASONS.get(err.errno) or err.strerror or type(err).__name__


def output_error(path, err):
    """An ``OutputError`` for ``path`` from the ``OSError`` ``err``."""
    return OutputError(path, reason(err))


def _temporary_name(path):
    """``.name.<pid>.<random>.tmp`` beside ``path``: hidden, unique, and naming its writer."""
    return path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}{TMP_SUFFIX}")


def _pid_alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_temporaries(path):
    """Delete the temporary files that killed writers of ``path`` left behind; returns their paths.

    A temporary file names the process that wrote it; it is stale when that process no longer runs.
    """
    path = pathlib.Path(path)
    removed = []
    for tmp in path.parent.glob(f".{path.name}.*{TMP_SUFFIX}"):
        parts = tmp.name[len(path.name) + 2 : -len(TMP_SUFFIX)].split(".")
        if len(parts) == 2 and parts[0].isdigit() and not _pid_alive(int(parts[0])):
            tmp.unlink(missing_ok=True)
            removed.append(tmp)
    return removed


def make_folder(folder):
    """Create ``folder`` and its parents; a file in the way is ``NotADirectoryError``, as the system says it
    for a path through a file."""
    folder = pathlib.Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise NotADirectoryError(errno.ENOTDIR, "Not a directory", str(folder)) from None
    return folder


def atomic_write(path, write):
    """Write ``path`` atomically: ``write(fh)`` fills a temporary file beside it, which is then renamed.

    The file gets the permissions ``0o666`` minus the umask, like any file the user creates. Returns
    the path. Raises ``OutputError`` (nothing left behind) when the operating system refuses.
    """
    path = pathlib.Path(path)
    tmp = None
    try:
        make_folder(path.parent)
        if path.is_dir():
            raise IsADirectoryError(errno.EISDIR, "Is a directory", str(path))
        remove_stale_temporaries(path)
        tmp = _temporary_name(path)
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        with os.fdopen(fd, "wb") as fh:
            write(fh)
        os.replace(tmp, path)
    except BaseException as err:
        if tmp is not None:
            try:
                tmp.unlink(missing_ok=True)
            except OSError:
                pass
        if isinstance(err, OSError):
            raise output_error(path, err) from None
        raise
    return path


def write_text(path, text):
    """``atomic_write`` of a UTF-8 text file."""
    return atomic_write(path, lambda fh: fh.write(text.encode()))
