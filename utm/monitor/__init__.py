"""Run-time conflict monitor: flag every directed pair whose ``||e_o||`` falls below its certified radius.

The pure engine (:class:`MonitorEngine`, numpy and scipy, no I/O, time
injected) lives in the modules below; the service layer
(:mod:`utm.monitor.service`) connects it to Zenoh, the registry and the API.

- :mod:`~utm.monitor.tracks`: latest estimate of every vehicle (hold-last-value);
- :mod:`~utm.monitor.ingest`: validation of received states, rejections by kind;
- :mod:`~utm.monitor.candidates`: k-d tree candidate pairs;
- :mod:`~utm.monitor.evaluate`: ``e_o`` of both directions against ``r_s + r_o``;
- :mod:`~utm.monitor.alerts`: hysteretic pair states and alert events;
- :mod:`~utm.monitor.linkhealth`, :mod:`~utm.monitor.linkcheck`: link statistics and assumption alerts.
"""

from utm.monitor.alerts import AlertEvent
from utm.monitor.config import Airspace, MonitorConfig, ThresholdMode, stale_after_s, stale_false_alarm_per_hour
from utm.monitor.engine import CycleResult, MonitorEngine
from utm.monitor.ingest import REJECTION_KINDS, Observations, Rejection
from utm.monitor.linkcheck import LinkCheck, LinkReportRecord
from utm.monitor.snapshot import CertificateRecord, RegistrySnapshot, VehicleParams

__all__ = [
    "REJECTION_KINDS",
    "Airspace",
    "AlertEvent",
    "CertificateRecord",
    "CycleResult",
    "LinkCheck",
    "LinkReportRecord",
    "MonitorConfig",
    "MonitorEngine",
    "Observations",
    "RegistrySnapshot",
    "Rejection",
    "ThresholdMode",
    "VehicleParams",
    "stale_after_s",
    "stale_false_alarm_per_hour",
]
