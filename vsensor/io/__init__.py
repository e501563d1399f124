"""Files: the bench and truth working-point files, estimate files, engine files, a user's
own recordings, and the one atomic writer they share (:mod:`vsensor.io.atomic`).

:func:`read` turns a recording file — a bench file, a raw logger's text columns, an
edge-time CSV or an MDF4 file, format sniffed — into bench data; :func:`read_recording`
is its first step (typed channels, :class:`~vsensor.io.recording.Recording`), and
:func:`load_engine` the one engine loader. A new recording format is one reader and one
:func:`register_reader` line (:mod:`vsensor.io.readers`).
"""

from vsensor.io.engine import load_engine
from vsensor.io.readers import READERS, read, read_recording, register_reader
from vsensor.io.recording import Channel, Recording

__all__ = ["read", "read_recording", "READERS", "register_reader", "Recording", "Channel", "load_engine"]
