"""CF attributes of the nearshore package's netCDF output (probes.nc).

The same time convention as every sojo netCDF file (offshore.output, whose copy a test
keeps equal to this one; nearshore never imports offshore): ``time`` in
``"seconds since 1970-01-01 00:00:00"``, the numbers the seconds from the start of the
run (the epoch is nominal; xarray decodes it to datetime64 unless
``decode_times=False``), and a ``history`` line with the UTC time of writing.
"""
from __future__ import annotations

import datetime

TIME_EPOCH = "1970-01-01 00:00:00"
TIME_UNITS = f"seconds since {TIME_EPOCH}"
TIME_ATTRS = {"units": TIME_UNITS, "calendar": "standard", "units_metadata": "leap_seconds: none",
              "standard_name": "time", "axis": "T",
              "long_name": "time since the start of the simulation",
              "comment": f"t = 0 is the start of the simulation; the epoch {TIME_EPOCH} is "
                         "nominal (no calendar date is simulated), so the values are seconds "
                         "from the start (xarray: decode_times=False keeps them as numbers)"}
INSTITUTION = "sojo (coupled multiscale tsunami toolkit)"


def _version() -> str:
    try:
        from importlib.metadata import version
        return version("sojo")
    except Exception:        # running from a checkout that is not installed
        return "unknown version"


def history() -> str:
    """``<UTC time> written by sojo <version>``: the CF ``history`` attribute of a new file."""
    now = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    return f"{now} written by sojo {_version()}"
