"""Show or clear the compile cache (``flexlink.base.compile_cache``): its folder, its files, its size and
its limit.

    python -m flexlink.cache            # what is in it
    python -m flexlink.cache --clear    # remove every compiled kernel and generated source

Clearing is safe while other processes run: they compile again what they need. The limit is
``FLEXLINK_CACHE_MAX_MB`` (default 500); past it the least recently used entries go by themselves.
Exit statuses as the scripts': 0 done, 2 a usage mistake or a bad ``FLEXLINK_CACHE_MAX_MB`` (one line).
"""

import argparse
import sys
import time

from flexlink.base import compile_cache
from flexlink.base.errors import InputError

PROG = "python -m flexlink.cache"


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line and status 2, as the scripts' parsers
        self.exit(2, f"{self.prog}: error: {message}\n")


def _mb(n):
    return f"{n / 1e6:.1f} MB"


def _age(seconds):
    for unit, size in (("d", 86400), ("h", 3600), ("min", 60)):
        if seconds >= size:
            return f"{seconds / size:.0f} {unit}"
    return f"{seconds:.0f} s"


def show(summary, now=None):
    """The lines that describe the cache ``summary`` (a ``compile_cache.Summary``)."""
    now = time.time() if now is None else now
    entries, tmp = summary.entries, summary.temporaries
    libraries = [e for e in entries if e.path.suffix == ".so"]
    sources = [e for e in entries if e.path.suffix == ".json"]
    lines = [f"compile cache: {summary.folder}{'' if summary.folder.is_dir() else ' (not created yet)'}",
             f"  size {_mb(summary.size)} of at most {_mb(summary.limit)} ({compile_cache.MAX_MB_ENV})",
             f"  {len(libraries)} compiled libraries ({_mb(sum(e.size for e in libraries))}), "
             f"{len(sources)} generated sources ({_mb(sum(e.size for e in sources))}), "
             f"{len(tmp)} temporaries of compiles ({_mb(sum(e.size for e in tmp))})"]
    if entries:
        lines.append(f"  last used: the oldest {_age(now - entries[0].used)} ago ({entries[0].path.name}), "
                     f"the newest {_age(now - entries[-1].used)} ago")
    return lines


def main(argv=None):
    parser = _Parser(prog=PROG, description=__doc__.split("\n\n")[0])
    parser.add_argument("--clear", action="store_true", help="remove every entry (safe while others run)")
    args = parser.parse_args(argv)
    try:
        before = compile_cache.summary()
        if args.clear:
            freed = compile_cache.clear(before.folder)
            print(f"removed {_mb(freed)} from {before.folder}")
        else:
            print("\n".join(show(before)))
    except InputError as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
