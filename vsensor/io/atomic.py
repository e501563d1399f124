"""The one atomic writer of vsensor's files: bench, truth and estimate archives (``.npz``
with a JSON metadata string), engine files and JSON reports.

Every file is written to a temporary file in the target directory and moved into place
(``os.replace``, or a hard link where an existing file must never be replaced), so a
reader never sees a half-written file and an existing file is refused unless the caller
asks to overwrite it (the CLI's ``--force``). Metadata must be JSON without NaN.
"""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from vsensor.errors import DataError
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


def _place(tmp: Path, final: Path, overwrite: bool) -> None:
    """Move the finished temp file to ``final`` atomically. Without ``overwrite`` a hard
    link is used, which fails if ``final`` appeared meanwhile (another process): the
    existing file is never replaced."""
    if overwrite:
        os.replace(tmp, final)
        return
    try:
        os.link(tmp, final)
    except FileExistsError:
        raise FileExistsError(f"{final} already exists (written by another process meanwhile); "
                              "refusing to overwrite") from None
    except OSError:  # no hard links on this file system: check, then rename
        if final.exists():
            raise FileExistsError(f"{final} already exists; refusing to overwrite") from None
        os.replace(tmp, final)
        return
    _remove_quietly(tmp)


def _commit(pairs, overwrite: bool) -> None:
    """Move each (temp, final) into place, in order; on failure remove every temp file
    not yet moved and every file this call placed before the failure."""
    placed = []
    try:
        if overwrite and len(pairs) > 1 and pairs[-1][1].exists():
            # the old bench file goes first, so no bench file ever sits beside a truth
            # file of another run (an interrupted overwrite leaves no bench file)
            _remove_quietly(pairs[-1][1])
        for tmp, final in pairs:
            _place(tmp, final, overwrite)
            placed.append(final)
    except BaseException:
        for tmp, _ in pairs:
            _remove_quietly(tmp)
        if not overwrite:
            for final in placed:
                _remove_quietly(final)
        raise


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
    overwrite : bool
        Replace an existing file; otherwise :class:`FileExistsError`.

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
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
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
