"""The link-quality counters of a recording, named once from ``RecordingQuality``.

``FAULT_FIELDS`` are its integer fields (stored as integer columns of a trial, shown by
``results show``); ``LINK_FAULTS`` the ones that count trouble (everything but the frame
totals), summed over a run in the live panel.
"""

from __future__ import annotations

import dataclasses

from drivers.recording import RecordingQuality

FAULT_FIELDS: tuple[str, ...] = tuple(
    f.name for f in dataclasses.fields(RecordingQuality) if f.type in (int, "int")
)
FRAME_TOTALS: tuple[str, ...] = ("frames_expected", "frames_received")
LINK_FAULTS: tuple[str, ...] = tuple(n for n in FAULT_FIELDS if n not in FRAME_TOTALS)
