"""LeRobot's warning that torchcodec cannot be loaded, shortened to one line.

Without FFmpeg's shared libraries torchcodec fails to load, and LeRobot logs torchcodec's whole loading
traceback (about 80 lines) in every process that creates a dataset config, before it falls back to pyav,
which decodes the same videos. The filter keeps the warning and its cause, not the traceback.
"""

from __future__ import annotations

import logging

LEROBOT_LOGGER = "lerobot.utils.import_utils"
TRACEBACK_MARKER = "[start of libtorchcodec loading traceback]"
SHORT_WARNING = (
    "torchcodec cannot be loaded (are FFmpeg's shared libraries, versions 4 to 8, installed?); "
    "LeRobot decodes videos with pyav instead"
)


class ShortTorchcodecWarning(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        if TRACEBACK_MARKER in record.getMessage():
            record.msg, record.args = SHORT_WARNING, ()
        return True


def shorten_torchcodec_warning() -> None:
    """Install the filter on LeRobot's logger (once)."""
    logger = logging.getLogger(LEROBOT_LOGGER)
    if not any(isinstance(f, ShortTorchcodecWarning) for f in logger.filters):
        logger.addFilter(ShortTorchcodecWarning())
