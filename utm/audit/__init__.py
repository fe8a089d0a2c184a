"""The audit log: MCAP recording of everything the service received and decided, and the post-flight audit.

- :class:`Recorder` (bounded queue + writer thread, rotation, crash-safe
  flushes) and :class:`LogFile` (one MCAP file);
- :func:`recover` rewrites a cut-off file into a valid indexed one;
- :mod:`utm.audit.report` answers "what happened and was it safe?";
- :mod:`utm.audit.replay` feeds a recording through a fresh monitor.
"""

from utm.audit.logfile import FileInfo, LogFile
from utm.audit.recorder import Recorder, RecorderConfig, RecorderStats, RecordSink
from utm.audit.records import CertificateEvent, RecorderStatus

__all__ = [
    "CertificateEvent",
    "FileInfo",
    "LogFile",
    "RecordSink",
    "Recorder",
    "RecorderConfig",
    "RecorderStats",
    "RecorderStatus",
]
