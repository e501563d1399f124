"""The ``vsensor`` command line: thin subcommands that parse, call the package and print.

Each subsystem registers its subcommands in a ``register(subparsers)`` function of its own
module (listed in :data:`COMMAND_MODULES`); adding a command never touches this file
beyond that list. Errors the user can cause (:class:`vsensor.errors.VsensorError`) are
printed as one line without a traceback, with exit status 2.

The subcommand modules are loaded lazily, by name, through :func:`load_command_module`
when the parser is built, so ``import vsensor.cli`` (for :func:`plain_text` or
:func:`os_error_message`) does not import the test cell, the book's helpers or the other
modules only some subcommands need. It is the package's one lazy import of its own
modules (``tests/test_architecture.py`` allows exactly this function); everything else
imports at the module top.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import os
import re
import sys

from vsensor.errors import VsensorError

#: Modules that define ``register(subparsers)``; each adds its subcommands.
COMMAND_MODULES = (
    "vsensor.cli.models",  # spec, modes
    "vsensor.cli.testcell",  # simulate, check
    "vsensor.cli.torque",  # torque
    "vsensor.cli.estimate",  # estimate, score
    "vsensor.cli.recordings",  # import, identify
    "vsensor.cli.batch",  # batch
    "vsensor.cli.calibrate",  # calibrate
)


def load_command_module(name: str):
    """Import one subcommand module by name: the command line's lazy loading.

    Parameters
    ----------
    name : str
        A dotted module name of :data:`COMMAND_MODULES` (``vsensor.cli.<subsystem>``).

    Returns
    -------
    module or None
        The module, or None when that subsystem is not part of this installation (the
        module itself is missing; an import error inside it is raised).
    """
    if name not in COMMAND_MODULES:
        raise VsensorError(f"{name!r} is not a command module; the command line loads only {COMMAND_MODULES}")
    try:
        return importlib.import_module(name)
    except ModuleNotFoundError as e:  # a subsystem not built yet
        if e.name == name:
            return None
        raise


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every available subcommand registered.

    Returns
    -------
    argparse.ArgumentParser
        The ``vsensor`` parser; each of :data:`COMMAND_MODULES` (loaded by
        :func:`load_command_module`) has added its subcommands.
    """
    parser = argparse.ArgumentParser(
        prog="vsensor",
        description="Crank-angle based virtual cylinder-pressure sensor (heavy-duty diesel).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMAND_MODULES:
        module = load_command_module(name)
        if module is not None:
            module.register(sub)
    for p in (parser, *sub.choices.values()):  # help texts are read in a terminal, not rendered
        p.description = plain_text(p.description)
        for action in p._actions:
            action.help = plain_text(action.help)
    return parser


_ROLE = re.compile(r":(?:func|class|meth|mod|data|attr|obj|ref|numref|eq|doc):`~?([^`]*)`")


def plain_text(text):
    """Help text without reStructuredText markup: ``x`` → x, :func:`a.b` → a.b (``None`` as is)."""
    if not text:
        return text
    return _ROLE.sub(r"\1", text).replace("``", "")


def os_error_message(e: OSError) -> str:
    """One line for an OS error: the file(s) and the problem, no errno number."""
    problem = {errno.ELOOP: "symbolic link loop (too many levels of symbolic links)",
               errno.ENAMETOOLONG: "file name too long",
               errno.ENOSPC: "no space left on the device",
               errno.EFBIG: "file too large (file-size limit reached)",
               errno.EDQUOT: "disk quota exceeded",
               errno.EACCES: "permission denied",
               errno.EPERM: "operation not permitted",
               errno.EROFS: "read-only file system",
               errno.EISDIR: "is a directory",
               errno.ENOTDIR: "a component of the path is not a directory",
               errno.EEXIST: "already exists; refusing to overwrite (use --force)",
               errno.ENOENT: "no such file or directory"}.get(e.errno)
    if problem is None:
        problem = (e.strerror or str(e) or type(e).__name__)
    if e.errno is None and str(e):  # an OSError raised with a message of its own
        problem = str(e)
        return problem.replace("\n", " ")
    where = ": ".join(str(f) for f in (e.filename, e.filename2) if f is not None)
    return f"{where}: {problem}" if where else problem


def _quiet_broken_pipe() -> int:
    """The reader of stdout went away (``vsensor spec | head``): stop quietly."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass
    return 141  # 128 + SIGPIPE, as any Unix tool in a closed pipe


def main(argv=None) -> int:
    """Entry point of the ``vsensor`` console script; returns the exit status.

    Every error a user can cause ends in one line ``vsensor COMMAND: error: ...`` naming the
    file, channel or option and the problem, with exit status 2 — never a traceback."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        rc = args.func(args)
        sys.stdout.flush()
    except BrokenPipeError:
        return _quiet_broken_pipe()
    except VsensorError as e:
        msg = " ".join(str(e).split("\n"))
        print(f"vsensor {args.command}: error: {msg}", file=sys.stderr)
        return 2
    except OSError as e:  # FileExistsError, PermissionError, ENOSPC, EFBIG, ELOOP, ...
        print(f"vsensor {args.command}: error: {os_error_message(e)}", file=sys.stderr)
        return 2
    except (RecursionError, MemoryError) as e:
        what = "nested too deeply" if isinstance(e, RecursionError) else "out of memory"
        print(f"vsensor {args.command}: error: input {what}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"vsensor {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # a bug, not the user's fault: still one line (VSENSOR_DEBUG=1 shows it)
        if os.environ.get("VSENSOR_DEBUG"):
            raise
        msg = " ".join(str(e).split("\n"))
        print(f"vsensor {args.command}: internal error: {type(e).__name__}: {msg} "
              "(please report it; VSENSOR_DEBUG=1 shows the traceback)", file=sys.stderr)
        return 2
    return int(rc or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
