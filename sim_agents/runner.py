"""Fly a scenario and publish its broadcasts on the ``utm/v2`` key space (this module does the I/O).

Each step of :class:`sim_agents.engine.Engine` yields the packets that
arrive now (after the injected delay; lost ones never do) and those sent
now.  The runner publishes

- every **delivered** packet as a :class:`utm.wire.VehicleState` on
  ``utm/v2/<airspace>/state/<operator>/<id>`` — or, with ``batch``, one
  :class:`utm.wire.StateBatch` per operator, fleet and step on
  ``.../batch/<operator>/<fleet>``; ``<operator>`` is the operator the
  vehicle is registered under (``operator``, or per vehicle ``operators``),
  so a monitor that checks ownership accepts it;
  positions are converted from the airspace ENU frame to WGS84 with
  :class:`utm.wire.geodesy.EnuFrame`, velocities to the level frame at the
  vehicle, ``send_time_ns = epoch_ns + simulated send time``, and
  F3411 accuracy categories are the tightest ones that cover ``b`` and ``v_b``;
- every **sent** packet's ground truth (true ``p``, ``v``, same ``seq`` and
  send time) on ``.../truth/<operator>/<id>``, by default with Delivery DISPLAY
  (dropping a truth sample never distorts the timing being tested); a run
  whose truth is audited by the recorder passes ``Delivery.MONITORED``.

Every payload is checked against its own message type before it leaves
(``validate``, the wire codec's default); a benchmark may turn that off to
measure the transport alone.  Publication is in simulated-time order.  :class:`Pacing` decides the wall
clock: ``speed = 1`` is real time (a packet is published when it arrives),
a larger ``speed`` runs faster, ``None`` as fast as possible; ``max_rate``
caps states per second.  Steps before ``t = 0`` (the engine's pre-history)
are not published.  Setting ``stop`` ends the run after the current step.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from sim_agents.engine import Engine, StepOutput
from sim_agents.link import Packets
from utm.transport import Bus, Delivery, PayloadPublisher, wait_for_subscribers
from utm.wire import StateBatch, VehicleState, encode, keys
from utm.wire.accuracy import HORIZONTAL_BOUND_M, SPEED_BOUND_MPS
from utm.wire.geodesy import EnuFrame
from utm.wire.tiles import tile_of

__all__ = ["Pacing", "RunStats", "ScenarioPublisher", "accuracy_categories"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class Pacing:
    """Wall-clock pacing: ``speed`` simulated seconds per wall second (``None``: unpaced), ``max_rate`` states/s."""

    speed: float | None = 1.0
    max_rate: float | None = None


@dataclass
class RunStats:
    """What a run published."""

    steps: int = 0
    states: int = 0
    samples: int = 0
    truth: int = 0
    wall_s: float = 0.0
    interrupted: bool = False

    @property
    def states_per_s(self) -> float:
        return self.states / self.wall_s if self.wall_s > 0 else 0.0


def _tightest(bounds: dict[str, float], value: float) -> str | None:
    fits = [(bound, name) for name, bound in bounds.items() if bound >= value]
    return min(fits)[1] if fits else None


def accuracy_categories(b: float, v_b: float) -> tuple[str | None, str | None]:
    """F3411 ``accuracy_h`` and ``speed_accuracy`` categories: the tightest whose bounds cover ``b`` and ``v_b``."""
    return _tightest(HORIZONTAL_BOUND_M, b), _tightest(SPEED_BOUND_MPS, v_b)


class ScenarioPublisher:
    """Publishes an :class:`Engine`'s steps on a :class:`utm.transport.Bus` (see the module docstring)."""

    def __init__(
        self,
        engine: Engine,
        bus: Bus,
        *,
        epoch_ns: int,
        airspace: str | None = None,
        batch: bool = False,
        truth: bool = True,
        truth_delivery: Delivery = Delivery.DISPLAY,
        validate: bool = True,
        operator: str = "sim",
        operators: Mapping[str, str] | None = None,
        tiled: bool = False,
    ) -> None:
        spec = engine.spec
        self.tiled = tiled
        """Publish on the tiled ``utm/v3`` keys (monitor workers) instead of v2 (``utm.wire.tiles``)."""
        self.validate = validate
        self.truth_delivery = truth_delivery
        self.engine = engine
        self.bus = bus
        self.epoch_ns = int(epoch_ns)
        self.airspace = keys.check_chunk("airspace", airspace or spec.airspace.name)
        self.frame = EnuFrame(spec.airspace.lat0, spec.airspace.lon0, spec.airspace.alt0)
        self.batch = batch
        self.truth = truth
        self.ids = [v.id for v in spec.vehicles]
        for vid in self.ids:
            keys.check_chunk("vehicle_id", vid)
        self.fleets = [keys.check_chunk("fleet", v.fleet) for v in spec.vehicles]
        per_vehicle = operators or {}
        self.operators = [keys.check_chunk("operator_id", per_vehicle.get(vid, operator)) for vid in self.ids]
        self._state_keys = [
            keys.state_key(self.airspace, op, vid) for op, vid in zip(self.operators, self.ids, strict=True)
        ]
        self._truth_keys = [
            keys.truth_key(self.airspace, op, vid) for op, vid in zip(self.operators, self.ids, strict=True)
        ]
        cats = [accuracy_categories(v.noise.b, v.noise.v_b) for v in spec.vehicles]
        self._acc_h = [c[0] for c in cats]
        self._acc_s = [c[1] for c in cats]
        self._publishers: dict[str, PayloadPublisher] = {}

    def _publisher(self, key: str, delivery: Delivery) -> PayloadPublisher:
        pub = self._publishers.get(key)
        if pub is None:
            pub = self._publishers[key] = self.bus.publisher(key, delivery)
        return pub

    def first_key(self) -> str:
        """The first key this run publishes on (to wait for a subscriber)."""
        if self.tiled:
            lat, lon, _ = self.frame.to_geodetic(np.asarray([self.engine.spec.vehicles[0].p0], dtype=float))
            tile = tile_of(float(lat[0]), float(lon[0]))
            if self.batch:
                return keys.batch_key_v3(self.airspace, self.operators[0], tile, self.fleets[0])
            return keys.state_key_v3(self.airspace, self.operators[0], tile, self.ids[0])
        if self.batch:
            return keys.batch_key(self.airspace, self.operators[0], self.fleets[0])
        return self._state_keys[0]

    def wait_for_subscribers(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s for a subscriber on :meth:`first_key`."""
        return wait_for_subscribers(self._publisher(self.first_key(), Delivery.MONITORED), timeout)

    def states(self, packets: Packets, p: np.ndarray | None = None, v: np.ndarray | None = None) -> list[VehicleState]:
        """``packets`` as wire states (``p``, ``v`` replace the broadcast content, for truth)."""
        if len(packets) == 0:
            return []
        pos = packets.p_hat if p is None else p
        vel = packets.v if v is None else v
        lat, lon, alt = self.frame.to_geodetic(pos)
        v_local = self.frame.velocity_from_enu(lat, lon, vel)
        ids, acc_h, acc_s = self.ids, self._acc_h, self._acc_s
        v_e, v_n, v_u = v_local.T.tolist()
        send = (self.epoch_ns + packets.send_ns).tolist()
        # Positional, in VehicleState's field order (id, seq, send time, lat, lon, alt, v_e, v_n, v_u,
        # accuracy_h, accuracy_v, speed_accuracy): the hot loop of a swarm run.
        return [
            VehicleState(ids[j], q, t, la, lo, al, e, n, u, acc_h[j], None, acc_s[j])
            for j, q, t, la, lo, al, e, n, u in zip(
                packets.sender.tolist(),
                packets.seq.tolist(),
                send,
                lat.tolist(),
                lon.tolist(),
                alt.tolist(),
                v_e,
                v_n,
                v_u,
                strict=True,
            )
        ]

    def publish_step(self, out: StepOutput) -> tuple[int, int, int]:
        """Publish one step; returns (states, samples, truth samples)."""
        states = self.states(out.delivered)
        samples = 0
        senders = out.delivered.sender.tolist()
        if self.tiled:
            samples = self._publish_tiled(states, senders)
        elif self.batch:
            by_fleet: dict[tuple[str, str], list[VehicleState]] = {}
            fleets, ops = self.fleets, self.operators
            for s, j in zip(states, senders, strict=True):
                by_fleet.setdefault((ops[j], fleets[j]), []).append(s)
            for (op, fleet), members in by_fleet.items():
                key = keys.batch_key(self.airspace, op, fleet)
                batch_msg = StateBatch(fleet=fleet, states=members)
                self._publisher(key, Delivery.MONITORED).put(encode(batch_msg, validate=self.validate))
                samples += 1
        else:
            state_keys = self._state_keys
            for s, j in zip(states, senders, strict=True):
                self._publisher(state_keys[j], Delivery.MONITORED).put(encode(s, validate=self.validate))
                samples += 1
        n_truth = 0
        if self.truth and len(out.sent):
            idx = out.sent.sender
            truth_keys = self._truth_keys
            for s, j in zip(self.states(out.sent, out.p[idx], out.v[idx]), idx.tolist(), strict=True):
                self._publisher(truth_keys[j], self.truth_delivery).put(encode(s, validate=self.validate))
                n_truth += 1
        return len(states), samples, n_truth

    def _publish_tiled(self, states: list[VehicleState], senders: list[int]) -> int:
        """v3: each state on its tile's key, or one batch per operator, fleet and tile; returns the samples."""
        samples = 0
        if not self.batch:
            for s, j in zip(states, senders, strict=True):
                key = keys.state_key_v3(self.airspace, self.operators[j], tile_of(s.lat, s.lon), self.ids[j])
                self._publisher(key, Delivery.MONITORED).put(encode(s, validate=self.validate))
                samples += 1
            return samples
        groups: dict[tuple[str, str, str], list[VehicleState]] = {}
        for s, j in zip(states, senders, strict=True):
            groups.setdefault((self.operators[j], self.fleets[j], tile_of(s.lat, s.lon)), []).append(s)
        for (op, fleet, tile), members in groups.items():
            key = keys.batch_key_v3(self.airspace, op, tile, fleet)
            self._publisher(key, Delivery.MONITORED).put(encode(StateBatch(fleet, members), validate=self.validate))
            samples += 1
        return samples

    def run(
        self,
        pacing: Pacing,
        *,
        stop: threading.Event | None = None,
        on_step: Callable[[StepOutput], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> RunStats:
        """Fly and publish the whole scenario (or until ``stop`` is set)."""
        stats = RunStats()
        start = clock()
        for out in self.engine.stream():
            if out.k < 0:
                continue
            if stop is not None and stop.is_set():
                stats.interrupted = True
                break
            t_sim = out.t_ns / 1e9
            due = 0.0
            if pacing.speed is not None:
                due = t_sim / pacing.speed
            if pacing.max_rate is not None:
                due = max(due, stats.states / pacing.max_rate)
            wait = start + due - clock()
            if wait > 0:
                sleep(wait)
            n_states, n_samples, n_truth = self.publish_step(out)
            stats.steps += 1
            stats.states += n_states
            stats.samples += n_samples
            stats.truth += n_truth
            if on_step is not None:
                on_step(out)
        stats.wall_s = clock() - start
        return stats

    def close(self) -> None:
        """Undeclare every publisher."""
        for pub in self._publishers.values():
            pub.close()
        self._publishers.clear()
