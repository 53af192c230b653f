"""Traffic data: INTERACTION track files, merge-pair extraction, SUMO recordings.

Nothing here imports SUMO at import time.
"""

from bridge.data.tracks import (
    CASE_COLUMNS,
    RAW_COLUMNS,
    SkippedFile,
    TrackReport,
    find_track_files,
    read_track_file,
    read_tracks,
)

__all__ = [
    "CASE_COLUMNS",
    "RAW_COLUMNS",
    "SkippedFile",
    "TrackReport",
    "find_track_files",
    "read_track_file",
    "read_tracks",
]
