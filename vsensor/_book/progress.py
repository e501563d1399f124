"""Progress lines on the book builder's terminal during a chapter's long steps.

A notebook's own output is not seen while jupyter-book executes it: the builder prints
"Executing notebook …" and then nothing until the notebook finishes. The kernel's standard
error is the builder's terminal, but ipykernel shows whatever reaches descriptor 2 in the
notebook as well (a pipe it reads, echoing to the terminal); ``sys.stderr.fileno()`` in a
kernel is its copy of the terminal's own descriptor, so a line written there appears in
the build log at once and never in the book.
:func:`say` writes one line; :func:`each` wraps a loop over working points and says, after
each, which one finished, how many remain and the time so far. The accuracy maps
(:mod:`vsensor._book.mapcache`) report through the same function.
"""

from __future__ import annotations

import io
import os
import sys
import time

__all__ = ["say", "point_label", "each"]


def say(line: str) -> None:
    """Write ``line`` to the builder's terminal (in a Jupyter kernel: past the notebook's
    captured stream, to the terminal's own descriptor); a closed stream is ignored."""
    data = (line + "\n").encode("utf-8", "replace")
    try:
        os.write(sys.stderr.fileno(), data)
        return
    except (OSError, ValueError, AttributeError, io.UnsupportedOperation):
        pass
    stream = sys.__stderr__
    try:
        stream.write(line + "\n")
        stream.flush()
    except (OSError, ValueError, AttributeError):
        pass


def point_label(key) -> str:
    """``"1200 RPM 50 %"`` of a working point ``(rpm [RPM], load [-])``; anything else as text."""
    try:
        rpm, load = key
        return f"{float(rpm):.0f} RPM {100 * float(load):.0f} %"
    except (TypeError, ValueError):
        return str(key)


def each(items, what: str, label=point_label, min_seconds: float = 0.0):
    """Yield the ``items`` (e.g. ``benches.items()``: a key's label is taken from the pair's
    first element), saying after each ``what: point i/n, LABEL (t s)`` and at the end the
    total. ``min_seconds``: say a point only when it took at least that long (e.g. only the
    working points the test cell had to simulate)."""
    items = list(items)
    t0 = last = time.perf_counter()
    for i, item in enumerate(items, 1):
        yield item
        now = time.perf_counter()
        if now - last >= min_seconds:
            key = item[0] if isinstance(item, tuple) and len(item) == 2 and isinstance(item[0], tuple) else item
            say(f"{what}: point {i}/{len(items)}, {label(key)} ({now - t0:.0f} s)")
        last = now
    if items and time.perf_counter() - t0 >= min_seconds:
        say(f"{what}: {len(items)} points, {time.perf_counter() - t0:.0f} s")
