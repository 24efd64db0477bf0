"""The explorer: a local web page that re-solves Tasks 2 to 4 as you change a setting, and animates the arm.

Every setting of the scripts is a field of the page (Enter or leaving it applies it); Task 2's optimum,
the chosen tracker's closed loop and their figures are recomputed by the library's own functions, so the
numbers are those of main_task2.py, main_task3.py and main_task4.py for the same configuration. The URL
holds the configuration; Export downloads it as TOML for --config, and each plot as PNG. It serves
127.0.0.1 only, unless --host names another address and --allow-remote is given. Ctrl-C stops it.

    python explore.py [--port 8050] [--no-browser] [--host 127.0.0.1 [--allow-remote]]
"""

import argparse
import sys

from flexlink import cli
from flexlink.explorer import server


def main(argv=None):
    parser = cli.ArgumentParser(description=__doc__.strip().split("\n\n")[0],
                                epilog=__doc__.strip().split("\n\n", 1)[1],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--port", type=cli.number("--port", int), default=server.PORT,
                        help=f"port to listen on (default {server.PORT}; 0: any free port)")
    parser.add_argument("--host", default=server.HOST,
                        help=f"address to listen on (default {server.HOST}); one that is not a loopback "
                             f"address needs --allow-remote")
    parser.add_argument("--allow-remote", action="store_true",
                        help="allow a --host that other machines can reach (no authentication: a warning says so)")
    parser.add_argument("--no-browser", action="store_true", help="do not open the page in the default browser")
    args = parser.parse_args(argv)
    return server.serve(args.host, args.port, allow_remote=args.allow_remote, open_browser=not args.no_browser)


if __name__ == "__main__":
    sys.exit(cli.run(main))
