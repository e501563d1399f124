"""The one atomic writer of vsensor's files: bench, truth and estimate archives (``.npz``
with a JSON metadata string), engine files and JSON reports.

Every file is written to a temporary file in the target directory and moved into place
(``os.replace``, or a hard link where an existing file must never be replaced), so a
reader never sees a half-written file and an existing file is refused unless the caller
asks to overwrite it (the CLI's ``--force``). Metadata must be JSON without NaN.

**The write rule** of every command that writes (``estimate``, ``estimate DIR``, ``batch``,
``calibrate``, ``identify``, ``import``, ``simulate``): :func:`plan_outputs`, called before
the work starts, refuses an output that is an input or an input's truth file (paths
resolved, hard links compared; even with ``--force``), an output named twice, and an
existing output without ``--force``, and records what each output was at that moment. The
save functions take that :class:`OutputPlan` as their ``overwrite`` argument and place each
file against it at the final step: an output that did not exist at the start is created
with a hard link, which fails if another program created the file meanwhile (it is never
replaced, not even with ``--force``); an existing one is replaced only if it is still the
file recorded at the start (same inode, size and modification time). A command that
refuses at its final step removes what it had already placed (:meth:`OutputPlan.undo`).

:func:`read_text` is the reading counterpart for the text files a user writes by hand
(engine files, channel maps): bounded in size, tolerant of the usual encodings.
"""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vsensor.errors import DataError, VsensorError
from vsensor.spec import EngineSpec


# ----------------------------------------------------------------------------- JSON
def _json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, EngineSpec):
        return obj.to_dict()
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def _meta_to_json(meta: dict, file) -> str:
    try:
        return json.dumps(meta, default=_json_default, allow_nan=False, sort_keys=True)
    except (TypeError, ValueError) as e:
        raise DataError(file, "meta", f"cannot be written as JSON: {e}") from None


def _json_roundtrip(meta: dict) -> dict:
    """``meta`` as it will read back from a file (tuples become lists, numpy -> Python)."""
    return json.loads(json.dumps(meta, default=_json_default))


def _check_writable(paths, overwrite: bool) -> None:
    if isinstance(overwrite, OutputPlan):
        overwrite.verify(paths)
        return
    if overwrite:
        return
    existing = [str(p) for p in paths if p.exists()]
    if existing:
        raise FileExistsError(
            f"{' and '.join(existing)} already exist{'s' if len(existing) == 1 else ''}; "
            "refusing to overwrite (pass overwrite=True, or --force on the command line)"
        )


#: zlib level of compressed files. Measured on a 50-cycle test-cell working point (bench +
#: truth, 34.6 MB raw): level 1 writes 18.6 MB in 1.6 s, numpy's default (6) 16.4 MB in
#: 1.9 s, uncompressed takes 0.2 s.
COMPRESS_LEVEL = 1


def _savez(fh, arrays: dict, compress: bool) -> None:
    """``np.savez``/``np.savez_compressed`` into the open binary file ``fh`` (same archive
    layout: one ``KEY.npy`` member per array), with :data:`COMPRESS_LEVEL`."""
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    kw = {"compresslevel": COMPRESS_LEVEL} if compress else {}
    with zipfile.ZipFile(fh, mode="w", compression=method, allowZip64=True, **kw) as zf:
        for key, value in arrays.items():
            with zf.open(f"{key}.npy", "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asanyarray(value), allow_pickle=False)


def _write_temp(path: Path, arrays: dict, meta_json: str, compress: bool) -> Path:
    """Write an .npz to a temporary file next to ``path``; returns the temp path."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp creates 0600; give the file normal permissions
        with os.fdopen(fd, "wb") as fh:
            _savez(fh, {"meta": np.array(meta_json), **arrays}, compress)
            fh.flush()
            os.fsync(fh.fileno())
    except BaseException:
        _remove_quietly(Path(tmp))
        raise
    return Path(tmp)


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _current_umask()


def _remove_quietly(path: Path) -> None:
    try:
        path.unlink()
    except FileNotFoundError:
        pass


def _link_exclusive(tmp: Path, final: Path) -> None:
    """Move ``tmp`` to ``final`` with a hard link, which fails if ``final`` exists (it
    appeared meanwhile: the existing file is never replaced)."""
    try:
        os.link(tmp, final)
    except FileExistsError:
        raise FileExistsError(f"{final} already exists (written by another process meanwhile); "
                              "refusing to overwrite") from None
    except OSError:  # no hard links on this file system: check, then rename
        if os.path.lexists(final):
            raise FileExistsError(f"{final} already exists; refusing to overwrite") from None
        os.replace(tmp, final)
        return
    _remove_quietly(tmp)


def _place(tmp: Path, final: Path, overwrite) -> None:
    """Move the finished temp file to ``final`` atomically. Without ``overwrite`` a hard
    link is used, which fails if ``final`` appeared meanwhile (another process): the
    existing file is never replaced. With an :class:`OutputPlan` the file is placed by the
    plan's rule (a file absent at the start is created exclusively; an existing one is
    replaced only if unchanged since the start)."""
    if isinstance(overwrite, OutputPlan):
        if overwrite.existed(final):
            overwrite.verify([final])
            os.replace(tmp, final)
        else:
            _link_exclusive(tmp, final)
        overwrite.placed.append(Path(final))
        return
    if overwrite:
        os.replace(tmp, final)
        return
    _link_exclusive(tmp, final)


def _commit(pairs, overwrite) -> None:
    """Move each (temp, final) into place, in order; on failure remove every temp file
    not yet moved and every file this call placed before the failure (with a plan: those
    that did not exist at the start)."""
    placed = []
    plan = overwrite if isinstance(overwrite, OutputPlan) else None
    try:
        if plan is not None:
            plan.verify([final for _, final in pairs])  # all or nothing: check every file first
        if overwrite and len(pairs) > 1 and pairs[-1][1].exists():
            # the old bench file goes first, so no bench file ever sits beside a truth
            # file of another run (an interrupted overwrite leaves no bench file)
            _remove_quietly(pairs[-1][1])
            if plan is not None:
                plan.forget(pairs[-1][1])  # now absent: placed exclusively
        for tmp, final in pairs:
            _place(tmp, final, overwrite)
            placed.append(final)
    except BaseException:
        for tmp, _ in pairs:
            _remove_quietly(tmp)
        if not overwrite:
            for final in placed:
                _remove_quietly(final)
        elif plan is not None:
            plan.undo(placed)
        raise


# ----------------------------------------------------------------------------- the write rule
def _stat_key(path: Path):
    """What identifies a file's content on disk: (device, inode, size, mtime) of the path
    itself (a symbolic link is not followed: it is what ``os.replace`` replaces)."""
    st = os.lstat(path)
    return (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)


def _truth_of(path: Path) -> Path | None:
    """``NAME.truth.npz`` beside a bench file ``NAME.npz`` (as
    :func:`vsensor.io.bench.truth_path_for`), None for other files."""
    name = path.name
    if not name.lower().endswith(".npz") or name.lower().endswith(".truth.npz"):
        return None
    return path.with_name(name[: -len(".npz")] + ".truth.npz")


def _real(path: Path) -> Path | None:
    try:
        return Path(os.path.realpath(path, strict=False))
    except (OSError, RuntimeError, ValueError):  # a symlink loop, a NUL in the name
        return None


def input_family(paths) -> list[Path]:
    """Every file that belongs to the inputs ``paths``: each as named and with symbolic
    links resolved, and for a bench file (``NAME.npz``) its truth file ``NAME.truth.npz``
    (beside the name and beside the file a link points to).

    Parameters
    ----------
    paths : iterable of str or Path
        The input files (a path that cannot be resolved, e.g. a symbolic link loop, is
        kept as named).

    Returns
    -------
    list of Path
        The paths no output may name, without repetitions.
    """
    out: list[Path] = []
    for p in paths:
        if p is None:
            continue
        p = Path(p)
        for q in (p, _real(p)):
            if q is None:
                continue
            for r in (q, _truth_of(q)):
                if r is not None and r not in out:
                    out.append(r)
    return out


def _same(a: Path, b: Path) -> bool:
    if a == b:
        return True
    ra, rb = _real(a), _real(b)
    if ra is not None and ra == rb:
        return True
    try:
        return os.path.samefile(a, b)  # hard links
    except (OSError, ValueError):
        return False


@dataclass
class OutputPlan:
    """What a command's outputs were when it started: the write rule of the module
    docstring. Pass it as a save function's ``overwrite`` argument.

    Parameters
    ----------
    force : bool
        Existing outputs may be replaced (the CLI's ``--force``).
    before : dict
        Output path (as named) → its ``(device, inode, size, mtime_ns)`` at the start, or
        None if it did not exist.
    placed : list of Path
        The outputs this command has placed so far (what :meth:`undo` removes).
    """

    force: bool
    before: dict = field(default_factory=dict)
    placed: list = field(default_factory=list)

    def __bool__(self) -> bool:
        return bool(self.force)

    def existed(self, path) -> bool:
        """Whether ``path`` existed when the plan was made.

        Parameters
        ----------
        path : str or Path
            An output.

        Returns
        -------
        bool
            True if it existed (it may then be replaced, if unchanged).
        """
        return self.before.get(Path(path)) is not None

    def forget(self, path) -> None:
        """Record ``path`` as absent (this command removed it on purpose).

        Parameters
        ----------
        path : str or Path
            An output.
        """
        self.before[Path(path)] = None

    def verify(self, paths) -> None:
        """Refuse if an output changed since the start: one that did not exist was created
        by another program, or one that existed is no longer the same file.

        Parameters
        ----------
        paths : iterable of str or Path
            Outputs of this plan (other paths: refused if they exist and the plan does not
            allow overwriting).

        Raises
        ------
        FileExistsError
            The output appeared or changed while the command ran (or exists, unplanned,
            without ``force``).
        """
        for p in map(Path, paths):
            if p not in self.before:
                if os.path.lexists(p) and not self.force:
                    raise FileExistsError(f"{p} already exists; refusing to overwrite (use --force)")
                continue
            then = self.before[p]
            try:
                now = _stat_key(p)
            except FileNotFoundError:
                now = None
            if then is None and now is not None:
                raise FileExistsError(f"{p} already exists: another program created it while this command "
                                      "ran; refusing to replace it")
            if then is not None and now is not None and now != then:
                raise FileExistsError(f"{p} already exists and was changed by another program while this "
                                      "command ran; refusing to replace it")

    def undo(self, paths=None) -> None:
        """Remove outputs this command placed that did not exist at the start (a command
        refused at its final step leaves nothing behind); replaced files stay.

        Parameters
        ----------
        paths : iterable of Path, optional
            Which placed outputs (default: all of ``placed``).
        """
        for p in list(self.placed if paths is None else paths):
            if self.before.get(Path(p)) is None:
                _remove_quietly(Path(p))
            if p in self.placed:
                self.placed.remove(p)


def plan_outputs(outputs, inputs=(), force: bool = False, what: str = "output") -> OutputPlan:
    """Check a command's outputs before it starts (the module docstring's write rule) and
    record what they are now.

    Parameters
    ----------
    outputs : iterable of str or Path
        Every file the command will write.
    inputs : iterable of str or Path
        Every file it reads (engine files, recordings, bench files: their truth files are
        added, see :func:`input_family`).
    force : bool
        Existing outputs may be replaced (never an input, never a file created meanwhile).
    what : str
        What the command writes, named in messages ("the estimate", "the summary").

    Returns
    -------
    OutputPlan
        To pass as ``overwrite`` to the save functions.

    Raises
    ------
    VsensorError
        An output is an input (or its truth file), is named twice, is a directory, or its
        folder is a file.
    FileExistsError
        An output exists and ``force`` is false.
    """
    outs = [Path(o) for o in outputs if o is not None]
    family = input_family(inputs)
    for i, o in enumerate(outs):
        for p in family:
            if _same(o, p):
                raise VsensorError(f"refusing to write {what} to {o}: it is an input file ({p}); "
                                   "not even --force writes over an input")
        for other in outs[:i]:
            if _same(o, other):
                raise VsensorError(f"{o}: named twice as an output of this command")
        for parent in [o.parent, *o.parent.parents]:
            if parent.exists() or parent.is_symlink():
                if not parent.is_dir():
                    raise VsensorError(f"{o}: {parent} is not a directory")
                break
        if o.is_dir():
            raise VsensorError(f"{o}: is a directory")
    existing = [o for o in outs if os.path.lexists(o)]
    if existing and not force:
        shown = ", ".join(str(p) for p in existing[:3]) + (f" and {len(existing) - 3} more" if len(existing) > 3 else "")
        raise FileExistsError(f"{shown} already exist{'s' if len(existing) == 1 else ''}; "
                              "refusing to overwrite (use --force)")
    before = {}
    for o in outs:
        try:
            before[o] = _stat_key(o)
        except FileNotFoundError:
            before[o] = None
    return OutputPlan(bool(force), before)


#: Largest text file a user writes by hand that is read (engine files, channel maps) [bytes].
MAX_TEXT_BYTES = 4 * 1024 * 1024


def read_text(path, what: str = "file", max_bytes: int = MAX_TEXT_BYTES) -> str:
    """A hand-written text file's content: UTF-8 (with or without a byte-order mark),
    UTF-16 or UTF-32 with a byte-order mark, else Latin-1 (every byte is a character);
    bounded in size.

    Parameters
    ----------
    path : str or Path
        The file.
    what : str
        What it is ("engine file", "channel map"), named in messages.
    max_bytes : int
        Refused above this size [bytes].

    Returns
    -------
    str
        The text (without a byte-order mark).

    Raises
    ------
    VsensorError
        Not a file, too large, or text with NUL characters (a binary file).
    """
    import codecs

    p = Path(path)
    if not p.is_file():
        raise VsensorError(f"{p}: {what} not found" if not p.exists() else f"{p}: {what} is not a regular file")
    size = p.stat().st_size
    if size > max_bytes:
        raise VsensorError(f"{p}: {what} of {size} bytes is too large (at most {max_bytes} bytes)")
    with open(p, "rb") as fh:
        raw = fh.read(max_bytes + 1)
    if len(raw) > max_bytes:
        raise VsensorError(f"{p}: {what} is too large (at most {max_bytes} bytes)")
    for bom, enc in ((codecs.BOM_UTF32_LE, "utf-32"), (codecs.BOM_UTF32_BE, "utf-32"),
                     (codecs.BOM_UTF8, "utf-8-sig"), (codecs.BOM_UTF16_LE, "utf-16"),
                     (codecs.BOM_UTF16_BE, "utf-16")):
        if raw.startswith(bom):
            try:
                text = raw.decode(enc)
            except UnicodeDecodeError as e:
                raise VsensorError(f"{p}: {what} is not valid {enc.upper()} text ({e.reason} at byte "
                                   f"{e.start})") from None
            break
    else:
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError:
            text = raw.decode("latin-1")  # every byte is a character: a Latin-1 file reads as written
    if "\x00" in text:
        raise VsensorError(f"{p}: {what} holds NUL characters: not a text file")
    return text


# ----------------------------------------------------------------------------- text files
def atomic_write_text(path, text: str, overwrite: bool = False) -> Path:
    """Write a text file (UTF-8) atomically: a temporary file beside it, then moved into
    place; an existing file is never replaced unless ``overwrite`` (engine files).

    Parameters
    ----------
    path : str or Path
        The file to write.
    text : str
        Its content.
    overwrite : bool or OutputPlan
        Replace an existing file; otherwise :class:`FileExistsError`. An
        :class:`OutputPlan` (:func:`plan_outputs`) places the file by the write rule.

    Returns
    -------
    Path
        The path written.
    """
    path = Path(path)
    _check_writable([path], overwrite)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.chmod(tmp, 0o666 & ~_UMASK)
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
    except BaseException:
        _remove_quietly(Path(tmp))
        raise
    _commit([(Path(tmp), path)], overwrite)
    return path


def save_json(path, obj, overwrite: bool = False) -> Path:
    """Write ``obj`` as an indented JSON file atomically (:func:`atomic_write_text`); an
    existing ``path`` is refused unless ``overwrite`` (the CLI's ``--force``). NaN is refused
    (:class:`~vsensor.errors.DataError`).

    Parameters
    ----------
    path : str or Path
        The file to write.
    obj : dict or list
        JSON-ready content (numpy scalars and arrays are converted).
    overwrite : bool
        Replace an existing file; otherwise :class:`FileExistsError`.

    Returns
    -------
    Path
        The path written.
    """
    text = _meta_to_json(obj, path)
    return atomic_write_text(path, json.dumps(json.loads(text), indent=2, sort_keys=False) + "\n", overwrite)
