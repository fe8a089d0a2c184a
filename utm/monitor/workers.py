"""Monitor workers: regions of tiles owned by rendezvous hashing over the live workers (Zenoh liveliness).

``utm monitor --worker ID`` runs a :class:`utm.monitor.service.Monitor` with a
:class:`TileScope`: it holds the ``utm/v3`` states and batches of the regions
it owns and of the tiles within the interaction distance around them
(:mod:`utm.monitor.tiles`, the halo), and it publishes only what its ownships' regions
own: every alert of a directed pair ``i <- j`` (including ``assumption_violated``)
and every link report of ``i`` goes out from the worker owning the region of
``i``'s held position, at the cycle it is raised.

- **Who is alive**: each worker declares the liveliness token
  ``utm/v3/<airspace>/workers/<id>`` and subscribes to ``.../workers/*`` with
  history (:class:`LiveWorkers`): Zenoh tells every worker when a token
  appears or disappears (a closed session at once; a silent one after the
  session lease).
- **Who owns what**: a region belongs to the live worker with the largest
  ``blake2b(worker, region)`` (rendezvous hashing, :func:`rendezvous_owner`):
  every worker computes the same assignment from the same live set, with no
  coordinator; a worker joining or leaving moves only the regions it wins or held.
- **Exactly one publisher**: the pair's owner is a function of the ownship's
  held position, which every worker holding the ownship computes alike.  The
  halo makes every worker hold the pairs near its border, so a pair whose
  ownship crosses into another region is already in its new owner's state
  machine (same transitions, so no alert is lost or doubled at the border).
- **Subscriptions**: one per owned region and one per region holding halo
  tiles (a bounded number: Zenoh's per-sample cost grows with the
  subscriptions a session holds, ``docs/scaling.md``); a sample of a
  neighbouring region outside the halo is dropped by its key's tile chunk
  before it is queued or decoded (:class:`ScopedQueue`).
- **Failover**: when the live set changes each worker subscribes to what it
  gained and drops what it lost; the regions it gained have their open
  conflicts re-announced (kind = the open state, detail ``re-announced``) at the
  next cycle.  Pairs it did not hold yet (a region not in its halo) are found
  again from the next broadcasts, like a restarted monitor's.
- **No conflict stays open on the bus** (:class:`OpenLedger`): every worker hears
  every alert of the airspace, each put with its publisher's worker id as the
  Zenoh attachment, and keeps the conflicts open on the bus with who published
  them last.  When a worker leaves, the live workers re-announce its open
  conflicts that they hold and own; one that nobody re-announced or found
  again within ``grace_s`` gets a ``clear`` from one live worker (rendezvous
  hashing over the pair).
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import h3
import numpy as np

from utm.monitor.convert import explicit_clear
from utm.transport import Received, SampleQueue
from utm.wire import Alert, keys
from utm.wire.geodesy import EnuFrame
from utm.wire.tiles import REGION_RES, TILE_RES, region_of, rings_for, tiles_within

__all__ = [
    "LiveWorkers",
    "OpenLedger",
    "ScopedQueue",
    "TileScope",
    "airspace_regions",
    "assign",
    "rendezvous_owner",
    "with_lease",
]

logger = logging.getLogger(__name__)


def with_lease(conf: Any, lease_s: float) -> Any:
    """``conf`` (a ``zenoh.Config``) announcing a session lease of ``lease_s`` (``transport/link/tx/lease``).

    ``utm monitor --worker`` announces 1 s (``--lease``; Zenoh's default is 10 s): a worker that hangs
    without closing its connection (stopped, swapped out, a paused VM) stops sending keep-alives (4 per
    lease), its router closes the session after the lease, and its token, regions and alerts go to the
    others within the 2 s takeover target.  The price: a worker starved of CPU for a whole lease is taken
    for dead; its session reconnects and it takes its regions back.
    """
    if not (math.isfinite(lease_s) and lease_s > 0):
        raise ValueError(f"lease must be > 0 s, got {lease_s!r}")
    conf.insert_json5("transport/link/tx/lease", json.dumps(max(1, round(lease_s * 1000))))
    return conf


def _weight(worker: str, region: str) -> int:
    return int.from_bytes(hashlib.blake2b(f"{worker}\x00{region}".encode(), digest_size=8).digest(), "big")


def rendezvous_owner(region: str, workers: Iterable[str]) -> str | None:
    """The worker with the largest hash weight for ``region`` (ties by id); ``None`` if there is none."""
    best: tuple[int, str] | None = None
    for w in workers:
        cand = (_weight(w, region), w)
        if best is None or cand > best:
            best = cand
    return None if best is None else best[1]


def assign(regions: Iterable[str], workers: Iterable[str]) -> dict[str, str]:
    """Region -> owning worker for every region (empty without workers)."""
    ws = sorted(set(workers))
    if not ws:
        return {}
    return {r: rendezvous_owner(r, ws) or "" for r in regions}


def airspace_regions(frame: EnuFrame, range_m: float) -> list[str]:
    """The regions (H3 cells at :data:`REGION_RES`) covering the disk of ``range_m`` around the frame's origin."""
    origin = str(h3.latlng_to_cell(frame.lat0, frame.lon0, REGION_RES))
    k = rings_for_region(range_m, origin)
    return sorted(str(c) for c in h3.grid_disk(origin, k))


def rings_for_region(distance_m: float, region: str) -> int:
    """Rings of regions around ``region`` that cover ``distance_m`` from it (as :func:`utm.wire.tiles.rings_for`)."""
    shortest = min(float(h3.edge_length(e, "m")) for e in h3.origin_to_directed_edges(region))
    return max(1, math.ceil(distance_m / (0.8 * math.sqrt(3.0) * shortest)) + 1)


_INPUT_CHUNKS, _REGION_CHUNK, _TILE_CHUNK = 8, 5, 6
"""``utm/v3/<airspace>/<kind>/<operator>/<region>/<tile>/<id>`` (:mod:`utm.wire.keys`)."""


class ScopedQueue(SampleQueue):
    """A :class:`SampleQueue` that drops (and counts in :attr:`outside`) the samples its predicate does not want.

    Runs on the transport's thread, before the sample is queued: a worker subscribed to whole
    neighbouring regions never queues or decodes their tiles outside its halo.
    """

    def __init__(self, capacity: int, wants: Callable[[str], bool]) -> None:
        super().__init__(capacity)
        self.wants = wants
        self.outside = 0
        """Samples dropped as outside the owned regions and the halo."""

    def offer(self, item: Received) -> bool:
        if not self.wants(item.key):
            self.outside += 1
            return False
        return super().offer(item)


class TileScope:
    """This worker's regions and halo tiles for a live set, and whether it publishes for a position.

    Not thread-safe: the monitor's worker thread alone calls :meth:`update` and the queries.
    """

    def __init__(
        self, worker_id: str, airspace: str, frame: EnuFrame, regions: Iterable[str], distance_m: float
    ) -> None:
        self.worker_id = keys.check_chunk("worker_id", worker_id)
        self.airspace = airspace
        self.frame = frame
        self.regions = sorted(set(regions))
        self._region_set = set(self.regions)
        self.distance_m = distance_m
        some_tiles = [str(next(iter(h3.cell_to_children(r, TILE_RES)))) for r in self.regions[:50]]
        self.halo_rings = rings_for(distance_m, some_tiles) if some_tiles else 1
        self.live: frozenset[str] = frozenset()
        self.owner: dict[str, str] = {}
        self.owned: frozenset[str] = frozenset()
        self.halo: frozenset[str] = frozenset()
        self.halo_regions: frozenset[str] = frozenset()
        """The regions (not owned) that hold halo tiles: subscribed whole, filtered by :meth:`wants`."""
        self._keep: tuple[frozenset[str], frozenset[str]] = (frozenset(), frozenset())
        """(owned, halo) swapped in one assignment: :meth:`wants` runs on Zenoh's threads."""
        self._outside: dict[str, dict[str, str]] = {}
        self._mine_by_tile: dict[str, bool] = {}

    def update(self, live: Iterable[str]) -> tuple[set[str], set[str]]:
        """Recompute the assignment for ``live`` (this worker counted in); returns (regions gained, lost)."""
        live_set = frozenset(live) | {self.worker_id}
        before = self.owned
        self.live = live_set
        self.owner = assign(self.regions, live_set)
        self.owned = frozenset(r for r, w in self.owner.items() if w == self.worker_id)
        halo: dict[str, str] = {}
        for r in self.owned:
            halo.update((t, tr) for t, tr in self._outside_of(r).items() if tr not in self.owned)
        self.halo = frozenset(halo)
        self.halo_regions = frozenset(halo.values())
        self._keep = (self.owned, self.halo)
        self._mine_by_tile.clear()
        return set(self.owned - before), set(before - self.owned)

    def _outside_of(self, region: str) -> dict[str, str]:
        """Tiles outside ``region`` within the halo rings of its tiles, with their regions (cached per region)."""
        out = self._outside.get(region)
        if out is None:
            children = [str(c) for c in h3.cell_to_children(region, TILE_RES)]
            border = [t for t in children if any(region_of(str(n)) != region for n in h3.grid_ring(t, 1))]
            out = {}
            for t in tiles_within(border, self.halo_rings):
                tr = region_of(t)
                # tiles of regions outside the airspace's are beyond its range: their states are refused anyway
                if tr != region and tr in self._region_set:
                    out[t] = tr
            self._outside[region] = out
        return out

    def warm(self) -> None:
        """Compute every region's halo tiles now (about 10 ms a region), so a takeover later is set arithmetic."""
        for r in self.regions:
            self._outside_of(r)

    def key_exprs(self) -> set[str]:
        """Key expressions to subscribe to: the owned regions and the regions holding halo tiles, whole.

        One per region, never one per halo tile: Zenoh's cost per received sample grows with the
        subscriptions the session holds (``docs/scaling.md``).  :meth:`wants` drops the halo regions'
        other tiles.
        """
        return {keys.inputs_in_region(self.airspace, r) for r in self.owned | self.halo_regions}

    def wants(self, key: str) -> bool:
        """Whether a received ``utm/v3`` input key is in an owned region or a halo tile (its region and tile chunks).

        Only the key's chunks are read, nothing is decoded.  A key of another shape is kept: decoding
        refuses it as ``schema`` (as :func:`utm.wire.keys.parse_key` refuses a region that is not the
        tile's parent).
        """
        parts = key.split("/")
        if len(parts) != _INPUT_CHUNKS:
            return True
        owned, halo = self._keep
        return parts[_REGION_CHUNK] in owned or parts[_TILE_CHUNK] in halo

    def region_at(self, enu: Any) -> str:
        """Region of an ENU position (the frame's inverse, then H3)."""
        lat, lon, _ = self.frame.to_geodetic(np.asarray(enu, dtype=np.float64).reshape(1, 3))
        return region_of(str(h3.latlng_to_cell(float(lat[0]), float(lon[0]), TILE_RES)))

    def owns_many(self, enu: Any) -> np.ndarray:
        """:meth:`owns` for an ``(n, 3)`` array of ENU positions."""
        pts = np.asarray(enu, dtype=np.float64).reshape(-1, 3)
        if pts.shape[0] == 0:
            return np.zeros(0, dtype=bool)
        lat, lon, _ = self.frame.to_geodetic(pts)
        # the region straight from the position at the region's resolution would differ from the tile's parent
        # near borders (H3 children do not tile their parent exactly): go through the tile, cache its region
        mine = self._mine_by_tile
        cell = h3.latlng_to_cell
        out = np.zeros(pts.shape[0], dtype=bool)
        for i, (la, lo) in enumerate(zip(lat.tolist(), lon.tolist(), strict=True)):
            t = cell(la, lo, TILE_RES)
            m = mine.get(t)
            if m is None:
                region = region_of(str(t))
                owner = self.owner.get(region)
                m = mine[t] = (owner if owner is not None else rendezvous_owner(region, self.live)) == self.worker_id
            out[i] = m
        return out

    def owns(self, enu: Any) -> bool:
        """Whether this worker publishes for an ownship held at ``enu``.

        A position outside every region of the airspace goes to the rendezvous
        owner among the live workers all the same (one publisher).
        """
        region = self.region_at(enu)
        owner = self.owner.get(region)
        if owner is None:
            owner = rendezvous_owner(region, self.live)
        return owner == self.worker_id


class LiveWorkers:
    """This worker's liveliness token and the live set, from a Zenoh session's liveliness API."""

    def __init__(self, session: Any, airspace: str, worker_id: str, on_change: Callable[[], None] | None = None):
        self.worker_id = keys.check_chunk("worker_id", worker_id)
        self._lock = threading.Lock()
        self._live: set[str] = {worker_id}
        self.changes = 0
        self.last_change_ns = 0
        self._on_change = on_change
        self._token = session.liveliness().declare_token(keys.worker_token(airspace, worker_id))
        self._sub = session.liveliness().declare_subscriber(keys.workers_all(airspace), self._sample, history=True)

    def _sample(self, sample: Any) -> None:
        import zenoh

        wid = str(sample.key_expr).rsplit("/", 1)[-1]
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._live.add(wid)
            elif wid != self.worker_id:
                self._live.discard(wid)
            self.changes += 1
            self.last_change_ns = time.time_ns()
        logger.info(
            "worker %s: %s %s", self.worker_id, "joined" if sample.kind == zenoh.SampleKind.PUT else "left", wid
        )
        if self._on_change is not None:
            self._on_change()

    def snapshot(self) -> tuple[frozenset[str], int]:
        """The live workers and the count of changes seen so far."""
        with self._lock:
            return frozenset(self._live), self.changes

    def close(self) -> None:
        for obj in (self._sub, self._token):
            try:
                obj.undeclare()
            except Exception:  # already closed with the session
                logger.debug("undeclare failed", exc_info=True)


Pair = tuple[str, str | None]


@dataclass(frozen=True)
class _Open:
    kind: str
    key: str
    worker: str | None
    received_ns: int


class OpenLedger:
    """The conflicts open on the bus, each with the worker that published it last (pure: times come in).

    Fed with every alert of the airspace (:meth:`observe`: ``worker`` is the
    id in the sample's attachment, ``None`` for a publisher that is no
    worker).  A worker that leaves takes its caches with it; its open
    conflicts are the bus's until someone publishes them again.  Its
    successor re-announces those it holds (:meth:`departed_publisher`);
    :meth:`orphans` gives, ``grace_s`` after the worker left, the ``clear`` of
    each one still last published by it before it left, to be put by exactly
    one live worker: the rendezvous owner of the pair.
    """

    def __init__(self, grace_s: float) -> None:
        self.grace_ns = int(grace_s * 1e9)
        self._open: dict[Pair, _Open] = {}
        self._left: dict[str, tuple[int, int]] = {}
        """worker -> (when it left, when its conflicts not published since are cleared) (ns)."""

    def __len__(self) -> int:
        return len(self._open)

    def observe(self, alert: Alert, key: str, worker: str | None, received_ns: int) -> None:
        """One alert heard on ``key``: a clear closes the pair, a link event changes nothing, the rest open it."""
        pair = (alert.ownship_id, alert.obstacle_id)
        if alert.kind == "clear":
            self._open.pop(pair, None)
        elif alert.kind != "assumption_violated":
            self._open[pair] = _Open(alert.kind, key, worker, received_ns)

    def left(self, worker: str, now_ns: int) -> None:
        """``worker``'s token went away at ``now_ns``."""
        self._left[worker] = (now_ns, now_ns + self.grace_ns)

    def departed_publisher(self, pair: Pair, live: frozenset[str]) -> str | None:
        """The worker that published ``pair``'s open state last, if it is no longer live."""
        e = self._open.get(pair)
        return e.worker if e is not None and e.worker is not None and e.worker not in live else None

    def key_of(self, pair: Pair) -> str | None:
        """The alert key ``pair`` was heard on (its operator may be unknown to a worker that never held it)."""
        e = self._open.get(pair)
        return None if e is None else e.key

    def orphans(self, me: str, live: frozenset[str], now_ns: int) -> list[Alert]:
        """The clears ``me`` must put now: open conflicts of workers that left ``grace_s`` ago or more, not
        published since by anyone, whose rendezvous owner among ``live`` is ``me``.  The others of those pairs
        leave the ledger now (their owner clears them), ``me``'s when its clear is observed."""
        due = {w: t for w, (t, deadline) in self._left.items() if deadline <= now_ns}
        if not due:
            return []
        for w in due:
            del self._left[w]
        out: list[Alert] = []
        voters = live | {me}
        for pair, e in list(self._open.items()):
            t_left = due.get(e.worker) if e.worker is not None else None
            if t_left is None or e.received_ns >= t_left:
                continue
            if rendezvous_owner(f"{pair[0]}\x00{pair[1]}", voters) != me:
                del self._open[pair]
                continue
            out.append(
                explicit_clear(
                    pair[0],
                    pair[1],
                    now_ns,
                    f"left:{e.worker}",
                    f"{e.kind} published by worker {e.worker}, which left: neither re-announced nor found "
                    f"again within {self.grace_ns / 1e9:g} s (cleared by worker {me})",
                )
            )
        return out
