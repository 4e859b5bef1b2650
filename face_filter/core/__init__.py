"""Numpy-only core, grouped as filterpy groups its modules: landmark filters and smoothers
(``filters``), head pose (``pose``), robust estimation (``robust``), geometry (``geometry``); and
the pieces every group uses: layouts, metrics, matching, the message-level tracker and faces."""
