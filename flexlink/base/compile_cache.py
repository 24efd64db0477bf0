"""The compile cache: C code compiled once into a folder shared by every process, and kept within a size.

``fastcall`` compiles CasADi's generated C code of its kernels (and the C loops written around it) into
shared libraries here; ``generated`` keeps the Python source that SymPy's ``lambdify`` generates here too.

* Location: ``$FLEXLINK_CACHE`` if set, else ``$XDG_CACHE_HOME/flexlink``, else ``~/.cache/flexlink``.
  ``CC`` chooses the compiler (default ``cc``, then ``gcc``).
* Entries: one ``<function>_<key>.so`` per compiled library, where the key hashes the C code, the
  compiler (resolved path and first line of ``--version``), ``CFLAGS`` and ``casadi.__version__``: a new
  kernel, compiler or CasADi gives a new file, never a stale one; and the ``lambdified-<key>.json`` files
  of ``generated``.
* Size: at most ``$FLEXLINK_CACHE_MAX_MB`` megabytes (default 500) of entries. Each use of an entry sets
  its modification time to now (``touch``), so the times order the entries by their last use, across
  processes. Whenever a process adds an entry it removes the least recently used ones until the folder
  fits (``trim``), except those used in the last ``GRACE_S`` seconds: those may be about to be loaded
  (a trim looks at each entry again just before removing it, and spares one used or rebuilt meanwhile).
  Removing is safe while other processes use the cache: a removed library stays mapped in the processes
  that have loaded it (the system frees the file when the last one unmaps it); a process about to load
  one that has just gone finds it absent and compiles it again. Entries are only ever removed whole,
  never rewritten, so the seal below still holds. ``python -m flexlink.cache`` shows and clears it.
* Concurrency: several processes may compile the same kernel at once. Each writes its C source and
  library under unique temporary names (``.tmp-*``) and renames the finished library into place
  atomically, so a library under its final name is always complete. Temporaries are removed on failure
  (and those of killed processes after an hour); they count towards the size but are not trimmed.
* Corruption: each library ends with the SHA-256 of its contents, checked before loading because
  loading a truncated library can crash the process. A library that fails this check, fails to load or
  fails a first evaluation is rebuilt once; if that fails too the caller falls back (``Fallback``).
* Messages: the first compile of a process prints one line to stderr (cache hits print nothing); a
  failure (no compiler, compiler error, unwritable folder) one warning line per process.
"""

import contextlib
import hashlib
import math
import os
import pathlib
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from typing import NamedTuple

import casadi as ca

from flexlink.base.errors import InputError

CACHE_ENV = "FLEXLINK_CACHE"  # folder of the cache (default: ~/.cache/flexlink)
MAX_MB_ENV = "FLEXLINK_CACHE_MAX_MB"  # its size limit in megabytes (10^6 bytes)
DEFAULT_MAX_MB = 500
GRACE_S = 60  # an entry used this recently is never trimmed: a process may be about to load it
CFLAGS = ("-O3", "-shared", "-fPIC")
COMPILE_TIMEOUT = 600  # s; a hung compiler must not hang the program
_TMP = ".tmp-"  # prefix of the temporaries in the cache folder
_STALE_AFTER = 3600  # s; a live temporary is younger than COMPILE_TIMEOUT
_SEAL = b"\nflexlink-fastcall-sha256\n"  # followed by the SHA-256 of everything before it
_DIGEST = hashlib.sha256().digest_size
_ENTRY = re.compile(r"^(?:.+_[0-9a-f]{20}\.so|lambdified-[0-9a-f]{20}\.json)$")  # what trim may remove

_printed = set()  # kinds of message ("warning", "compiling") already printed by this process
_versions = {}  # compiler path -> first line of its --version, asked once per process


class Fallback(Exception):
    """Why a kernel cannot be compiled or loaded (one line, printed once per process by the caller)."""


def reset_for_tests():
    """Forget what this process has printed and asked, as if it had just started."""
    _printed.clear()
    _versions.clear()


def print_once(kind, line):
    """Print ``fastcall: line`` to stderr, once per process for each ``kind``."""
    if kind not in _printed:
        _printed.add(kind)
        print(f"fastcall: {line}", file=sys.stderr)


def short_line(text, limit=160):
    """The most telling line of a (compiler's) message, shortened: warnings stay one line."""
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    line = next((line for line in lines if "error" in line.lower()), lines[0] if lines else "")
    return line if len(line) <= limit else line[: limit - 3] + "..."


def cache_folder():
    """The folder of the cache (see the module docstring); not created here."""
    if os.environ.get(CACHE_ENV):
        return pathlib.Path(os.environ[CACHE_ENV]).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    # The XDG specification says to ignore relative paths.
    base = pathlib.Path(xdg) if os.path.isabs(xdg) else pathlib.Path.home() / ".cache"
    return base / "flexlink"


def max_bytes():
    """The size limit, ``$FLEXLINK_CACHE_MAX_MB`` megabytes (default 500), read now; ``InputError`` naming
    the variable when it is not a non-negative number."""
    text = os.environ.get(MAX_MB_ENV, "").strip()
    if not text:
        return DEFAULT_MAX_MB * 10**6
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value >= 0):
        raise InputError(f"{MAX_MB_ENV} must be a non-negative number of megabytes, got {text!r}")
    return int(value * 10**6)


def _existing_cache_folder():
    try:
        folder = cache_folder()
    except RuntimeError as err:  # no home directory to put ~/.cache in
        raise Fallback(f"no cache folder ({err}); set {CACHE_ENV}") from None
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise Fallback(f"cannot create the cache folder {folder} ({err.strerror or err})") from None
    return folder


# --------------------------------------------------------------------------
# The size limit: recency by modification time, the least recently used removed first.
# --------------------------------------------------------------------------


class Entry(NamedTuple):
    """A file of the cache folder."""

    path: pathlib.Path
    size: int  # bytes
    used: float  # its modification time: its last use [s since the epoch]
    inode: int  # which file: a rebuild renames a new one into the same name


class Summary(NamedTuple):
    """What ``python -m flexlink.cache`` shows."""

    folder: pathlib.Path
    entries: list  # of Entry: the libraries and generated sources, the least recently used first
    temporaries: list  # of Entry: the ``.tmp-*`` files of compiles (running, or of killed processes)
    limit: int  # bytes

    @property
    def size(self):
        return sum(e.size for e in self.entries + self.temporaries)


def touch(path):
    """Record a use of the entry ``path`` now (its modification time). A read-only cache keeps its times."""
    with contextlib.suppress(OSError):
        os.utime(path)


def _listing(folder):
    """``(entries, temporaries)`` of ``folder``, the entries the least recently used first."""
    entries, temporaries = [], []
    try:
        names = os.listdir(folder)
    except OSError:
        return [], []
    for name in names:
        is_tmp = name.startswith(_TMP)
        if not (is_tmp or _ENTRY.match(name)):
            continue  # not ours: never counted, never removed
        path = folder / name
        with contextlib.suppress(OSError):  # removed meanwhile by another process
            st = path.stat()
            (temporaries if is_tmp else entries).append(Entry(path, st.st_size, st.st_mtime, st.st_ino))
    entries.sort(key=lambda e: e.used)
    return entries, temporaries


def summary(folder=None):
    """The cache's ``Summary`` (of ``cache_folder()`` by default)."""
    folder = cache_folder() if folder is None else pathlib.Path(folder)
    entries, temporaries = _listing(folder)
    return Summary(folder, entries, temporaries, max_bytes())


def trim(folder, keep=()):
    """Remove the least recently used entries of ``folder`` until it fits the limit; never those in ``keep``
    nor those used in the last ``GRACE_S`` seconds. Returns the removed paths."""
    limit = max_bytes()
    entries, temporaries = _listing(folder)
    total = sum(e.size for e in entries + temporaries)
    recent = time.time() - GRACE_S
    keep = {pathlib.Path(p).name for p in keep}
    removed = []
    for entry in entries:
        if total <= limit:
            break
        if entry.used >= recent or entry.path.name in keep or not _unchanged(entry):
            continue
        with contextlib.suppress(FileNotFoundError):  # another process trimmed it first: it is gone either way
            entry.path.unlink()
            removed.append(entry.path)
        total -= entry.size
    return removed


def _unchanged(entry):
    """Whether ``entry`` is still the file listed, unused since: not touched by a process about to load it, nor
    rebuilt under its name, since the listing (checked again just before removing it)."""
    try:
        st = entry.path.stat()
    except OSError:
        return False
    return st.st_ino == entry.inode and st.st_mtime == entry.used


def added(path):
    """An entry was written at ``path``: trim its folder, keeping it. Never raises for the file system."""
    with contextlib.suppress(OSError):
        trim(pathlib.Path(path).parent, keep=(path,))


def clear(folder=None):
    """Remove every entry of the cache (and the temporaries of killed compiles); returns the bytes freed.
    Safe while other processes use it, as ``trim`` is: they compile again what they need."""
    folder = cache_folder() if folder is None else pathlib.Path(folder)
    entries, temporaries = _listing(folder)
    stale = time.time() - _STALE_AFTER
    freed = 0
    for entry in entries + [t for t in temporaries if t.used < stale]:
        with contextlib.suppress(FileNotFoundError):
            entry.path.unlink()
            freed += entry.size
    return freed


# --------------------------------------------------------------------------
# Compiling: the key, the build under temporary names, the seal.
# --------------------------------------------------------------------------


def _compiler():
    """The compiler command as a list, its program resolved to a path."""
    chosen = os.environ.get("CC", "")
    try:
        words = shlex.split(chosen) or ["cc"]
    except ValueError:
        raise Fallback(f"cannot parse CC={chosen!r}") from None
    path = shutil.which(words[0])
    if path is None and not chosen:
        path = shutil.which("gcc")
    if path is None:
        raise Fallback(f"no C compiler found ({words[0]})")
    return [path, *words[1:]]


def _version_line(path):
    """The first line of ``path --version``, "" when it has none (``/bin/false``)."""
    if path not in _versions:
        try:
            done = subprocess.run([path, "--version"], capture_output=True, text=True,
                                  errors="replace", timeout=30)
            lines = done.stdout.splitlines() if done.returncode == 0 else []
        except (OSError, subprocess.SubprocessError):
            lines = []
        _versions[path] = lines[0].strip() if lines else ""
    return _versions[path]


def cache_key(code, compiler):
    """The key of the library of ``code`` built by ``compiler`` (a command list)."""
    # realpath: switching /usr/bin/cc to another compiler must change the key.
    identity = [os.path.realpath(compiler[0]), *compiler[1:], _version_line(compiler[0])]
    parts = [code, *identity, *CFLAGS, ca.__version__]
    return hashlib.sha256("\0".join(parts).encode()).hexdigest()[:20]


def _seal(path):
    with open(path, "r+b") as f:
        digest = hashlib.sha256(f.read()).digest()
        f.write(_SEAL + digest)


def is_sealed(path):
    """Whether ``path`` is a complete library as written by ``_build`` (False if absent)."""
    try:
        data = pathlib.Path(path).read_bytes()
    except OSError:
        return False
    split = len(data) - len(_SEAL) - _DIGEST
    return split >= 0 and data[split:] == _SEAL + hashlib.sha256(data[:split]).digest()


def _remove(path):
    # Cleaning up must never turn a fallback into a traceback.
    with contextlib.suppress(OSError):
        path.unlink()


def _remove_stale_temporaries(folder):
    """Remove the temporaries of processes killed while compiling."""
    cutoff = time.time() - _STALE_AFTER
    for tmp in folder.glob(f"{_TMP}*"):
        with contextlib.suppress(OSError):  # removed meanwhile by another process
            if tmp.stat().st_mtime < cutoff:
                _remove(tmp)


def _run_compiler(compiler, source, output, name):
    command = [*compiler, *CFLAGS, "-o", str(output), str(source)]
    try:
        done = subprocess.run(command, capture_output=True, text=True, errors="replace",
                              timeout=COMPILE_TIMEOUT)
    except subprocess.TimeoutExpired:
        raise Fallback(f"compiling {name} took more than {COMPILE_TIMEOUT} s") from None
    except OSError as err:
        raise Fallback(f"cannot run {compiler[0]} ({err.strerror or err})") from None
    if done.returncode != 0:
        detail = short_line(done.stderr) or f"exit status {done.returncode}"
        raise Fallback(f"compiling {name} with {compiler[0]} failed ({detail})")
    if not output.is_file() or output.stat().st_size == 0:
        raise Fallback(f"compiling {name} with {compiler[0]} wrote no library")


def _build(compiler, code, library, name):
    """Compile ``code`` into ``library``, which only ever holds a complete library."""
    folder = library.parent
    _remove_stale_temporaries(folder)
    try:
        fd, source = tempfile.mkstemp(prefix=f"{_TMP}{library.stem}-", suffix=".c", dir=folder)
    except OSError as err:
        raise Fallback(f"cannot write into the cache folder {folder} ({err.strerror or err})") from None
    source = pathlib.Path(source)
    # Named after the unique source, so concurrent builds never share an output.
    output = source.with_suffix(".so")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(code)
        _run_compiler(compiler, source, output, name)
        _seal(output)
        os.replace(output, library)
    except OSError as err:
        raise Fallback(f"cannot write {library.name} into {folder} ({err.strerror or err})") from None
    finally:
        # The output first: while the source exists, no other build can take its name.
        _remove(output)
        _remove(source)


def cached(name, code, load):
    """``load(path)`` of the library of the C ``code`` in the cache, built first when it is absent or broken.

    ``load`` returns the loaded library, or None when it does not load or run (it must check ``is_sealed``
    first). Raises ``Fallback`` when the library cannot be built or loaded, and ``InputError`` for a bad
    ``FLEXLINK_CACHE_MAX_MB``.
    """
    max_bytes()  # a bad limit is refused at every use of the cache, not only when it fills up
    compiler = _compiler()
    folder = _existing_cache_folder()
    library = folder / f"{name}_{cache_key(code, compiler)}.so"
    touch(library)  # before loading: a concurrent trim spares an entry used in the last GRACE_S
    loaded = load(library)
    if loaded is not None:
        return loaded
    # Absent, or broken: rebuilt once, which also replaces a corrupt file.
    _build(compiler, code, library, name)
    added(library)
    loaded = load(library)
    if loaded is None:
        _remove(library)
        raise Fallback(f"the compiled {name} in {folder} does not load or run")
    # After the build, not before: a failed compile prints only its warning.
    print_once("compiling", f"compiling kernels to C into {folder} "
               f"(once per kernel; FLEXLINK_JIT=0 turns this off)")
    return loaded
