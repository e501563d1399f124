"""The ``vsensor`` command line: thin subcommands that parse, call the package and print.

Each subsystem registers its subcommands in a ``register(subparsers)`` function of its own
module; :data:`COMMANDS` names, per command, that module and the one-line help ``vsensor
--help`` shows, so adding a command touches this file only by one row of that table. Errors
the user can cause (:class:`vsensor.errors.VsensorError`) are printed as one line without a
traceback, with exit status 2.

The subcommand modules are loaded lazily, by name, through :func:`load_command_module`:
:func:`build_parser` lists every command from the table, and a command's module is loaded
(and registers its parser) only when that command's parser is looked up, i.e. when it is
the command on the command line (``vsensor COMMAND ...`` or ``vsensor COMMAND --help``).
So ``import vsensor.cli`` (for :func:`plain_text` or :func:`os_error_message`) and
``vsensor --help`` import neither the test cell, the models nor the book's helpers, and a
command imports only what it needs. It is the package's one lazy import of its own modules
besides the package root's entry points (``tests/test_architecture.py`` allows exactly
these two functions); everything else imports at the module top.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import importlib.util
import math
import os
import re
import sys

from vsensor.errors import VsensorError

#: Every command: name → (the module whose ``register(subparsers)`` adds it, its one-line
#: help), in the order of ``vsensor --help``; a module's commands are consecutive rows.
COMMANDS = {
    "spec": ("vsensor.cli.models", "print the engine specification (Table 3.1) with sources"),
    "modes": ("vsensor.cli.models", "natural frequencies and mode shapes of the crankshaft model"),
    "simulate": ("vsensor.cli.testcell", "simulate working points with the synthetic test cell"),
    "check": ("vsensor.cli.check", "validate working-point files"),
    "torque": ("vsensor.cli.torque", "T_CAD vs rigid-body and dynamic crankshaft model errors"),
    "estimate": ("vsensor.cli.estimate", "estimate cylinder pressures from the crank-angle sensor"),
    "score": ("vsensor.cli.estimate", "errors of an estimate file against measured / true pressures"),
    "import": ("vsensor.cli.recordings", "import a recording (raw pickup, edge times, MDF4) into a bench file"),
    "identify": ("vsensor.cli.recordings", "inertia, friction (run-down), TDC offset, exponent (motored) and "
                                           "the wheel's tooth offsets into a new engine file"),
    "batch": ("vsensor.cli.batch", "estimate many recordings in parallel (local or Dask)"),
    "calibrate": ("vsensor.cli.calibrate", "identify the engine's mechanics from several bench files"),
}

#: Modules that define ``register(subparsers)``, in the order of :data:`COMMANDS`.
COMMAND_MODULES = tuple(dict.fromkeys(module for module, _ in COMMANDS.values()))

#: The program name, and the prefix of every subcommand's ``prog`` (``vsensor spec``).
PROG = "vsensor"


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


def _available(name: str) -> bool:
    """Whether the command module ``name`` is part of this installation (found, not imported)."""
    try:
        return importlib.util.find_spec(name) is not None
    except (ImportError, ValueError):
        return False


def _plain_help(parser: argparse.ArgumentParser) -> None:
    """Strip reStructuredText markup from a parser's description and option help, in place."""
    parser.description = plain_text(parser.description)
    for action in parser._actions:
        action.help = plain_text(action.help)


class _CommandParsers(dict):
    """The subcommands' parsers by name (argparse's ``choices`` of COMMAND), built on demand.

    Every command of :data:`COMMANDS` is a key from the start (``in``, iteration and the
    ``invalid choice`` message need no module); the first lookup of a command's parser
    (``[name]``, ``get``, ``values``, ``items``) loads its module with
    :func:`load_command_module` and puts the parsers it registers in place of the
    placeholders.

    Parameters
    ----------
    placeholders : dict
        Name → the argument-less parser argparse made for the command's help line.
    """

    def __init__(self, placeholders: dict):
        super().__init__(placeholders)
        self._pending = set(placeholders)

    def __getitem__(self, name):
        if name in self._pending:
            self._register(COMMANDS[name][0])
        return super().__getitem__(name)

    def get(self, name, default=None):
        return self[name] if name in self else default

    def values(self):
        return [self[name] for name in self]

    def items(self):
        return [(name, self[name]) for name in self]

    def _register(self, module_name: str) -> None:
        mine = [n for n, (m, _) in COMMANDS.items() if m == module_name]
        self._pending.difference_update(mine)
        module = load_command_module(module_name)
        if module is None:
            return
        scratch = argparse.ArgumentParser(prog=PROG, add_help=False).add_subparsers(prog=PROG)
        module.register(scratch)  # its help lines are COMMANDS' (tests/cli/test_startup.py)
        for name, parser in scratch.choices.items():
            if name in mine:
                _plain_help(parser)  # help texts are read in a terminal, not rendered
                dict.__setitem__(self, name, parser)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every available subcommand.

    Returns
    -------
    argparse.ArgumentParser
        The ``vsensor`` parser listing every command of :data:`COMMANDS` whose module is
        installed; a command's own parser (its module loaded by :func:`load_command_module`)
        is built when it is first looked up: by parsing a command line naming it, or as
        ``choices[name]`` of the subparsers action.
    """
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Crank-angle based virtual cylinder-pressure sensor (heavy-duty diesel).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", prog=PROG)
    sub.required = True
    available = {m for m in COMMAND_MODULES if _available(m)}
    for name, (module, help_line) in COMMANDS.items():
        if module in available:
            sub.add_parser(name, help=help_line)
    sub.choices = sub._name_parser_map = _CommandParsers(sub.choices)
    _plain_help(parser)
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


# ----------------------------------------------------------------------------- option checks
#: Most local worker processes a command starts.
MAX_WORKERS = 256

_SCHEDULER = re.compile(r"^(?:(?:tcp|tls|ucx|ws|wss)://)?(?:\[[0-9a-fA-F:.]+\]|[A-Za-z0-9_.-]+):[0-9]{1,5}/?$")


def check_workers(workers, option: str = "--workers"):
    """Refuse a number of local processes that is not a whole number in 1..:data:`MAX_WORKERS`.

    Parameters
    ----------
    workers : int or None
        The option's value (None: the default, all cores).
    option : str
        The option, named in the message.

    Returns
    -------
    int or None
        ``workers``.

    Raises
    ------
    VsensorError
        A value below 1 or above :data:`MAX_WORKERS`.
    """
    if workers is not None and not 1 <= workers <= MAX_WORKERS:
        raise VsensorError(f"{option} must lie in 1..{MAX_WORKERS} (local processes), got {workers}")
    return workers


def check_scheduler(address, option: str = "--scheduler"):
    """Refuse a Dask scheduler address that is not ``[PROTOCOL://]HOST:PORT``.

    Parameters
    ----------
    address : str or None
        The option's value (None: local processes).
    option : str
        The option, named in the message.

    Returns
    -------
    str or None
        ``address``.

    Raises
    ------
    VsensorError
        A malformed address or a port outside 1..65535.
    """
    if address is None:
        return None
    m = _SCHEDULER.match(str(address))
    port = int(str(address).rstrip("/").rsplit(":", 1)[-1]) if m else 0
    if not m or not 1 <= port <= 65535:
        raise VsensorError(f"{option} {address!r}: a Dask scheduler address is [tcp://]HOST:PORT, "
                           "e.g. tcp://127.0.0.1:8786")
    return address


def check_number(value, option: str, positive: bool = False):
    """Refuse a non-finite (or, with ``positive``, a non-positive) number option.

    Parameters
    ----------
    value : float or None
        The option's value (None: not given).
    option : str
        The option, named in the message.
    positive : bool
        Also refuse values <= 0.

    Returns
    -------
    float or None
        ``value``.

    Raises
    ------
    VsensorError
        NaN, infinite, or not positive when it must be.
    """
    if value is None:
        return None
    if not math.isfinite(value) or (positive and value <= 0):
        raise VsensorError(f"{option} must be a finite number{' > 0' if positive else ''}, got {value}")
    return value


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
    for key, value in vars(args).items():  # no command takes NaN or infinity for a number
        if isinstance(value, float) and not math.isfinite(value):
            print(f"vsensor {args.command}: error: --{key.replace('_', '-')} must be a finite number, got {value}",
                  file=sys.stderr)
            return 2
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
