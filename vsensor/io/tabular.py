"""Readers for text columns: CSV, TSV, semicolon- or whitespace-separated.

Layout understood by :func:`read_columns`::

    # comment lines (any line starting with the comment prefix) and blank lines are skipped
    time, pickup, pressure          <- header: column names (optional)
    s, V, V                         <- units line (optional; or units in the header:
                                       "time [s]", "time (s)")
    0.00000, 0.012, 0.51            <- data rows, one value per column
    ...

The delimiter is taken from the header (or first row): comma, tab, semicolon, else runs of
whitespace. A file without a header gets columns ``col0``, ``col1``, …. Data are parsed by
``numpy.loadtxt``; when that fails, the rows are re-read one by one so that the error
names the file, the line and the column. :func:`read_edge_times` reads a CSV of tooth edge
times (one column, or a named one) and checks that they increase.

Errors are :class:`~vsensor.errors.DataError` ("<file>: channel '<column>': line N: …").
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vsensor.errors import DataError

__all__ = ["Table", "read_columns", "read_header", "read_edge_times", "edge_times_of", "read_mat_columns",
           "MAT_SUFFIX"]

#: File name ending of a MATLAB MAT-file (:func:`read_mat_columns`).
MAT_SUFFIX = ".mat"

_UNIT_IN_NAME = re.compile(r"^\s*(.*?)\s*[\[(]\s*([^\])]*)\s*[\])]\s*$")


@dataclass(frozen=True)
class Table:
    """Columns read from a text file.

    Attributes
    ----------
    path : str
        The file.
    names : tuple of str
        Column names in file order.
    units : dict[str, str]
        Unit of each column as written in the file ("" if none was given).
    data : dict[str, ndarray]
        Column values (float64), each shape (rows,).
    lines : ndarray of int
        File line number (1-based) of every data row.
    """

    path: str
    names: tuple
    units: dict
    data: dict
    lines: np.ndarray

    def column(self, name: str) -> np.ndarray:
        """The column ``name`` (float64); a :class:`~vsensor.errors.DataError` lists the
        columns there are.

        Parameters
        ----------
        name : str
            Column name.

        Returns
        -------
        ndarray
            Its values, in the column's unit (:attr:`units`).
        """
        if name not in self.data:
            raise DataError(self.path, name, f"no such column (columns: {', '.join(self.names)})")
        return self.data[name]


def _is_number(tok: str) -> bool:
    try:
        float(tok)
    except ValueError:
        return False
    return True


def _split(line: str, delim: str | None) -> list[str]:
    if delim is None:
        return line.split()
    return [x.strip() for x in line.split(delim)]


def _guess_delimiter(line: str) -> str | None:
    for d in (",", "\t", ";"):
        if d in line:
            return d
    return None


def read_header(path, comment: str = "#", max_bytes: int = 65536) -> tuple | None:
    """The column names of a text file from its first line only (cheap: for sniffing).

    Parameters
    ----------
    path : str or Path
        The file.
    comment : str
        Lines starting with it (after leading blanks) are skipped.
    max_bytes : int
        At most this many bytes [B] are read.

    Returns
    -------
    tuple of str, or None
        The names as :func:`read_columns` gives them (units stripped; ``col0``, ``col1``, …
        without a header); None when the start of the file is not UTF-8 text or holds no
        line.
    """
    try:
        with open(path, "rb") as fh:
            head = fh.read(max_bytes)
    except OSError:
        return None
    if b"\0" in head:
        return None
    try:
        text = head.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        if e.start < len(head) - 4:  # not merely a character cut at the end of the block
            return None
        text = head[: e.start].decode("utf-8-sig")
    lines = text.splitlines()
    if len(head) == max_bytes and lines:
        lines = lines[:-1]  # the last line may be cut
    for ln in lines:
        if ln.strip() and not ln.lstrip().startswith(comment):
            toks = _split(ln, _guess_delimiter(ln))
            if all(_is_number(x) for x in toks):
                return tuple(f"col{j}" for j in range(len(toks)))
            names = []
            for tok in toks:
                m = _UNIT_IN_NAME.match(tok)
                names.append(m.group(1) if m and m.group(1) else tok)
            return tuple(names)
    return None


def read_columns(path, delimiter: str | None = "auto", comment: str = "#",
                 header: bool | None = None, units_line: bool | None = None,
                 columns=None) -> Table:
    """Read a text file of numeric columns.

    Parameters
    ----------
    path : str or Path
        The file.
    delimiter : str or None
        ``"auto"`` (from the first line), a delimiter string, or ``None`` for whitespace.
    comment : str
        Lines starting with it (after leading blanks) are skipped.
    header : bool, optional
        Whether the first line holds column names; default: yes when it is not all numbers.
    units_line : bool, optional
        Whether a units line follows the header; default: yes when that line is not all
        numbers.
    columns : sequence of str, optional
        Only these columns are returned (each must exist).

    Returns
    -------
    Table
        The columns (float64), their names and units as the file gives them, and the line
        number of every row.

    Raises
    ------
    DataError
        Missing or empty file, a row with the wrong number of values, a value that is not a
        number (naming the line and column), a missing column.
    """
    p = Path(path)
    if not p.is_file():
        raise DataError(p, None, "no such file")
    try:
        text = p.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as e:
        raise DataError(p, None, f"not a UTF-8 text file ({e.reason} at byte {e.start})") from None
    rows = [(i + 1, ln) for i, ln in enumerate(text.splitlines())
            if ln.strip() and not ln.lstrip().startswith(comment)]
    if not rows:
        raise DataError(p, None, "no data: the file holds only comments or blank lines")
    delim = _guess_delimiter(rows[0][1]) if delimiter == "auto" else delimiter
    first = _split(rows[0][1], delim)
    if header is None:
        header = not all(_is_number(x) for x in first)
    if header:
        names, units = [], {}
        for tok in first:
            m = _UNIT_IN_NAME.match(tok)
            name, unit = (m.group(1), m.group(2)) if m and m.group(1) else (tok, "")
            names.append(name)
            units[name] = unit
        rows = rows[1:]
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise DataError(p, dup[0], f"line {rows[0][0] - 1 if rows else 1}: column name repeated")
        if rows and (units_line or (units_line is None
                                    and not all(_is_number(x) for x in _split(rows[0][1], delim)))):
            toks = _split(rows[0][1], delim)
            if len(toks) != len(names):
                raise DataError(p, None, f"line {rows[0][0]}: units line has {len(toks)} fields, "
                                         f"the header {len(names)}")
            for n, u in zip(names, toks):
                units[n] = u.strip("[]()")
            rows = rows[1:]
    else:
        names = [f"col{j}" for j in range(len(first))]
        units = {n: "" for n in names}
    if not rows:
        raise DataError(p, None, "no data rows after the header")
    line_no = np.array([r[0] for r in rows])
    try:
        arr = np.loadtxt([r[1] for r in rows], delimiter=delim, ndmin=2, dtype=float)
        if arr.shape[1] != len(names):
            raise ValueError
    except ValueError:
        arr = _slow_parse(p, rows, names, delim)
    data = {n: arr[:, j].copy() for j, n in enumerate(names)}
    table = Table(str(p), tuple(names), units, data, line_no)
    if columns is not None:
        data = {c: table.column(c) for c in columns}
        table = Table(str(p), tuple(columns), {c: units[c] for c in columns}, data, line_no)
    return table


def _slow_parse(p, rows, names, delim) -> np.ndarray:
    out = np.empty((len(rows), len(names)))
    for i, (ln, line) in enumerate(rows):
        toks = _split(line, delim)
        if len(toks) != len(names):
            raise DataError(p, None, f"line {ln}: {len(toks)} values, the header has {len(names)} "
                                     f"columns ({', '.join(names)})")
        for j, tok in enumerate(toks):
            try:
                out[i, j] = float(tok)
            except ValueError:
                raise DataError(p, names[j], f"line {ln}: {tok!r} is not a number") from None
    return out


def read_edge_times(path, column: str | None = None, scale: float = 1.0, **kwargs) -> np.ndarray:
    """Tooth edge times from a CSV (or any :func:`read_columns` layout).

    Parameters
    ----------
    path : str or Path
        The file.
    column : str, optional
        Column holding the times; default the only column, or one named ``edge_time``,
        ``edge_times``, ``time`` or ``t``.
    scale : float
        Factor to seconds [s per file unit] (1e-6 for microseconds). A column whose unit is
        ``ms`` or ``us``/``µs`` is scaled automatically when ``scale`` is left at 1.
    **kwargs
        Passed to :func:`read_columns` (``delimiter``, ``comment``, ``header`` …).

    Returns
    -------
    ndarray
        Edge times [s], strictly increasing.

    Raises
    ------
    DataError
        Unknown column, non-finite or non-increasing times (naming the line).
    """
    return edge_times_of(read_columns(path, **kwargs), column, scale)


def edge_times_of(table: Table, column: str | None = None, scale: float = 1.0) -> np.ndarray:
    """The edge (or time-stamp) column of a table read already, checked as
    :func:`read_edge_times` checks it.

    Parameters
    ----------
    table : Table
        From :func:`read_columns` or :func:`read_mat_columns`.
    column : str, optional
        Column holding the times; default the only column, or one named ``edge_time``,
        ``edge_times``, ``time`` or ``t``.
    scale : float
        Factor to seconds [s per file unit]; a column in ``ms`` or ``us`` is scaled
        automatically when ``scale`` is left at 1.

    Returns
    -------
    ndarray
        Times [s], strictly increasing.

    Raises
    ------
    DataError
        Unknown column, non-finite or non-increasing times (naming the line).
    """
    if column is None:
        if len(table.names) == 1:
            column = table.names[0]
        else:
            for cand in ("edge_time", "edge_times", "time", "t"):
                if cand in table.data:
                    column = cand
                    break
            else:
                raise DataError(table.path, None, f"which column holds the edge times? give column= "
                                                  f"(columns: {', '.join(table.names)})")
    t = table.column(column)
    unit = table.units.get(column, "").lower()
    if scale == 1.0 and unit in ("ms", "us", "µs", "μs"):
        scale = 1e-3 if unit == "ms" else 1e-6
    t = t * scale
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise DataError(table.path, column, f"line {table.lines[bad[0]]}: edge time is not finite")
    dec = np.flatnonzero(np.diff(t) <= 0)
    if dec.size:
        i = dec[0] + 1
        raise DataError(table.path, column, f"line {table.lines[i]}: edge time {t[i]:.9g} s does not "
                                            f"increase (previous {t[i - 1]:.9g} s)")
    if t.size < 3:
        raise DataError(table.path, column, f"only {t.size} edge times")
    return t


def read_mat_columns(path, columns=None) -> Table:
    """The vectors of a MATLAB MAT-file (version 4 to 7.2, read by ``scipy.io.loadmat``) as
    a :class:`Table`: every numeric variable that is a vector (1×N, N×1 or N) is a column.

    Parameters
    ----------
    path : str or Path
        The ``.mat`` file.
    columns : sequence of str, optional
        Only these variables (each must exist and be a vector).

    Returns
    -------
    Table
        The vectors (float64) by variable name; ``units`` empty (a MAT-file states none);
        ``lines`` the sample numbers 1, 2, … of the longest vector.

    Raises
    ------
    DataError
        Missing or unreadable file (a v7.3 HDF5 file is named as such), a requested
        variable missing or not a numeric vector.
    """
    from scipy.io import loadmat  # scipy.io is imported on use only (it is slow to import)

    p = Path(path)
    if not p.is_file():
        raise DataError(p, None, "no such file")
    try:
        raw = loadmat(str(p), squeeze_me=True)
    except NotImplementedError:
        raise DataError(p, None, "a MATLAB v7.3 (HDF5) file: save it with -v7 (or -v6) to read it") from None
    except Exception as e:  # scipy raises ValueError, TypeError … on a file that is not a MAT-file
        raise DataError(p, None, f"not a readable MATLAB .mat file ({type(e).__name__}: {e})") from None
    data = {}
    for k, v in raw.items():
        if k.startswith("__"):
            continue
        a = np.asarray(v)
        if a.dtype.kind in "fiub" and a.ndim == 1 and a.size > 1:
            data[k] = a.astype(float)
    for c in columns or ():
        if c not in raw:
            names = ", ".join(sorted(data)) or "none"
            raise DataError(p, c, f"no such variable (vector variables: {names})")
        if c not in data:
            raise DataError(p, c, f"not a numeric vector (shape {np.shape(raw[c])})")
    if columns is not None:
        data = {c: data[c] for c in columns}
    n = max((a.size for a in data.values()), default=0)
    return Table(str(p), tuple(data), {k: "" for k in data}, data, np.arange(1, n + 1))
