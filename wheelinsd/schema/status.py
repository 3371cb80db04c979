"""The filter's status, as a `str` enum: the pose message and the trajectory files carry the
same strings as before (``"navigating"``), and a misspelt status is a type error."""

from __future__ import annotations

import enum


class FilterStatus(enum.StrEnum):
    """What a pose is worth (docs/filter.md, "Status"; docs/stream.md)."""

    ALIGNING = "aligning"
    """Collecting static data for roll, pitch and gyro bias; no pose yet."""
    NAVIGATING = "navigating"
    DEGRADED = "degraded"
    """Navigating, but updates were rejected or forced, or samples went missing (the reason
    says which)."""
    FAULT = "fault"
    """The covariance had to be reset: the pose is not to be trusted."""
    STALE = "stale"
    """Said by the daemon, not the core: no sample for `publish.stale_timeout_s`."""


class RecorderState(enum.StrEnum):
    """`wheelinsd.daemon.recorder.Recorder.state`, in the health message's ``recorder``."""

    IDLE = "idle"
    """Started, no byte written yet (the file opens with the first chunk)."""
    RECORDING = "recording"
    ERROR = "error"
    """The disk refused a write; retried after `retry_s`, chunks meanwhile lost and counted."""


class HeadingReference(enum.StrEnum):
    """What the navigation frame's north is (health `heading_reference`; docs/nmea.md): the
    poses' `heading_deg` and `pos_ned_m` are relative to it."""

    CONFIGURED = "configured"
    """True north: the configuration states the vehicle heading at the start
    (``[filter] initial_heading_deg``, even 0.0)."""
    START = "start"
    """The vehicle's direction at the start (REP-105's ``odom``): nothing stated it, so the
    frame is rotated from true north by an unknown angle and no latitude, longitude or true
    heading can be given."""
