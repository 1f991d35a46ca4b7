"""JAX's persistent compilation cache for the command line: on by default, so a second process running the
same config loads its XLA programs from disk instead of compiling them again.

The cache lives in ``$XDG_CACHE_HOME/jaxneat-arm/jax`` (default ``~/.cache/jaxneat-arm/jax``). The environment
variable ``JAXNEAT_ARM_COMPILE_CACHE`` overrides it: a directory to use instead, or ``0`` / ``off`` to turn the
cache off (as the flag ``--no-compile-cache`` does). A ``JAX_COMPILATION_CACHE_DIR`` set by the user wins.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import sys

ENV = "JAXNEAT_ARM_COMPILE_CACHE"
OFF = ("0", "off", "false", "no")


def cache_dir(environ=os.environ) -> pathlib.Path | None:
    """The cache directory the command line uses, or None when the cache is turned off."""
    chosen = environ.get(ENV, "").strip()
    if chosen.lower() in OFF:
        return None
    if chosen:
        return pathlib.Path(chosen).expanduser()
    base = environ.get("XDG_CACHE_HOME") or pathlib.Path.home() / ".cache"
    return pathlib.Path(base) / "jaxneat-arm" / "jax"


def add_argument(parser, subcommands=()) -> None:
    """The ``--no-compile-cache`` flag, before the subcommand or after it (on each of ``subcommands``)."""
    text = (f"do not use JAX's persistent compilation cache (default: on, in {cache_dir()}; {ENV}=DIR moves it, "
            f"{ENV}=0 turns it off)")
    parser.add_argument("--no-compile-cache", action="store_true", help=text)
    for subcommand in subcommands:  # SUPPRESS: a subcommand that is not given the flag keeps the main parser's
        subcommand.add_argument("--no-compile-cache", action="store_true", default=argparse.SUPPRESS, help=text)


def configure(args) -> pathlib.Path | None:
    """Turn the cache on unless ``--no-compile-cache`` or the environment turns it off; every compile is
    cached (also the short ones, which are most of a NEAT run's). Returns the directory used."""
    directory = None if args.no_compile_cache else cache_dir()
    if directory is None:
        return None
    settings = {"jax_compilation_cache_dir": str(directory), "jax_persistent_cache_min_compile_time_secs": 0.0}
    if "JAX_COMPILATION_CACHE_DIR" in os.environ:
        return pathlib.Path(os.environ["JAX_COMPILATION_CACHE_DIR"])
    if "jax" in sys.modules:  # already imported (e.g. by the command line's modules): its config is live
        for key, value in settings.items():
            sys.modules["jax"].config.update(key, value)
    else:  # read by jax when it is imported
        for key, value in settings.items():
            os.environ[key.upper()] = str(value)
    return directory
