"""Prometheus metrics of the realtime side, in a CollectorRegistry owned by one app (never
the global registry, so several apps can live in one process, as the tests do). Room
labels are removed when a room empties, which keeps the series bounded by live rooms."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram, generate_latest
from prometheus_client.core import HistogramMetricFamily
from prometheus_client.registry import Collector

_TICK_BUCKETS = (0.00005, 0.0001, 0.00025, 0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05)
_DELAY_BUCKETS = (0.0005, 0.001, 0.0025, 0.005, 0.01, 0.02, 0.035, 0.05, 0.1, 0.25)
_BYTES_BUCKETS = (2, 4, 6, 8, 12, 16, 24, 32, 64, 128, 512)


class SizeHistogram(Collector):
    """A histogram of small integer sizes for the hot path: ``add`` is one list increment
    (no lock, no bucket search); buckets are summed up at scrape time."""

    def __init__(self, name: str, doc: str, buckets: tuple[int, ...]) -> None:
        self.name = name
        self.doc = doc
        self.buckets = buckets
        self.counts = [0] * 257  # sizes 0..255, and 256 for anything bigger
        self.total = 0

    def add(self, n: int) -> None:
        self.counts[n if n < 256 else 256] += 1
        self.total += n

    def collect(self) -> Iterator[HistogramMetricFamily]:
        out = []
        for b in self.buckets:
            out.append((str(float(b)), float(sum(self.counts[: b + 1]))))
        out.append(("+Inf", float(sum(self.counts))))
        family = HistogramMetricFamily(self.name, self.doc)
        family.add_metric([], out, float(self.total))
        yield family


class Metrics:
    def __init__(self) -> None:
        self.registry = CollectorRegistry(auto_describe=True)
        r = self.registry
        self.bytes_in = Counter(
            "mien_ws_received_bytes",
            "Websocket payload bytes received, per room",
            ["room"],
            registry=r,
        )
        self.bytes_out = Counter(
            "mien_ws_sent_bytes", "Websocket payload bytes sent, per room", ["room"], registry=r
        )
        self.avatar_bytes = Histogram(
            "mien_frame_bytes_per_avatar",
            "RoomFrame bytes divided by the avatars it updates (one sample per frame)",
            buckets=_BYTES_BUCKETS,
            registry=r,
        )
        self.update_bytes = SizeHistogram(
            "mien_state_update_bytes",
            "Size of each StateUpdate received (bytes for one avatar's changed fields)",
            _BYTES_BUCKETS,
        )
        r.register(self.update_bytes)
        self.tick = Histogram(
            "mien_tick_seconds",
            "Time to build, encode and write one room frame to every member",
            buckets=_TICK_BUCKETS,
            registry=r,
        )
        self.flush_delay = Histogram(
            "mien_flush_delay_seconds",
            "From the first update coalesced into a frame to that frame being written",
            buckets=_DELAY_BUCKETS,
            registry=r,
        )
        self.members = Gauge("mien_room_members", "Connections in a room", ["room"], registry=r)
        self.connections = Gauge("mien_ws_connections", "Open websocket connections", registry=r)
        self.frames = Counter("mien_frames", "RoomFrames encoded", ["room"], registry=r)
        self.coalesced = Counter(
            "mien_coalesced_updates",
            "State updates merged into an earlier update of the same tick",
            ["room"],
            registry=r,
        )
        self.dropped = Counter(
            "mien_dropped_updates",
            "State updates not applied (reason=rate: over the connection's token bucket)",
            ["room", "reason"],
            registry=r,
        )
        self.skipped = Counter(
            "mien_skipped_frames",
            "Frames a member could not take (it gets a Snapshot instead: latest state wins)",
            ["room"],
            registry=r,
        )
        self.closed = Counter(
            "mien_ws_closed",
            "Connections closed or refused by the server, by close code",
            ["code"],
            registry=r,
        )

    def forget_room(self, room: str) -> None:
        """Drop a room's labelled series once it has no members."""
        for metric in (
            self.bytes_in,
            self.bytes_out,
            self.members,
            self.frames,
            self.coalesced,
            self.skipped,
        ):
            with contextlib.suppress(KeyError):
                metric.remove(room)
        for reason in ("rate",):
            with contextlib.suppress(KeyError):
                self.dropped.remove(room, reason)

    def text(self) -> bytes:
        return generate_latest(self.registry)
