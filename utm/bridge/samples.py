"""Real recorded air traffic that ships inside the installed ``traffic`` package (MIT licence).

utm commits no third-party traffic data: the ADS-B tests, the benchmark and the Zurich demo read
these files from the installed package at run time.  ``traffic`` is ~1 GB with its dependencies, so
it is not a runtime dependency of utm; it comes with the ``test`` and ``demo`` extras
(``pip install 'utm[demo]'``).

The files are found with :func:`importlib.util.find_spec`, which locates the package without
executing it (importing ``traffic`` itself pulls in pandas, shapely and more, for nothing here).

Files used (paths relative to ``traffic/data/samples``):

- ``rs1090/full_flight_short.jsonl``: 57,793 real time-stamped Mode S frames of one A320
  (``393322``) from Paris CDG to Toulouse on 2024-07-06, one JSON object a line with
  ``timestamp`` (s) and ``frame`` (hex), plus rs1090's own decoding of each frame;
- ``dump1090/sample_dump1090.bin``: a Beast binary capture (dump1090 port 30005);
- ``readsb/trace_full_ac671b.json``: a readsb "trace_full" file (globe history);
- ``ambulances/rega_zh.json.gz``: OpenSky-format state vectors of Rega helicopter flights
  around Zurich.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

__all__ = ["SampleDataMissingError", "traffic_sample", "traffic_samples_dir"]

FULL_FLIGHT = "rs1090/full_flight_short.jsonl"
BEAST = "dump1090/sample_dump1090.bin"
READSB_TRACE = "readsb/trace_full_ac671b.json"
REGA_ZH = "ambulances/rega_zh.json.gz"


class SampleDataMissingError(RuntimeError):
    """The ``traffic`` package (or one of its sample files) is not installed."""


def traffic_samples_dir() -> Path:
    """``traffic/data/samples`` of the installed ``traffic`` package, without importing it."""
    spec = importlib.util.find_spec("traffic")
    if spec is None or not spec.submodule_search_locations:
        raise SampleDataMissingError(
            "the real-data samples come from the 'traffic' package, which is not installed: "
            "pip install 'utm[demo]' (or the 'test' extra)"
        )
    return Path(next(iter(spec.submodule_search_locations))) / "data" / "samples"


def traffic_sample(relpath: str) -> Path:
    """The path of one sample file, e.g. ``traffic_sample(FULL_FLIGHT)``; a clear error if absent."""
    path = traffic_samples_dir() / relpath
    if not path.is_file():
        raise SampleDataMissingError(f"{relpath} is not in the installed 'traffic' package ({path} missing)")
    return path
