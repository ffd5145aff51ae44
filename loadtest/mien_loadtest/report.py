"""The load test's result document, reduced from what every worker saw, and its plot.

Fields (rates are per second of the measured window):

- ``ws_bytes_per_avatar_per_receiver``: websocket bytes (frame headers + payloads) a
  receiver gets, divided by the room's avatars: the protocol's cost of one avatar to one
  viewer. ``tcp_bytes_per_avatar_per_receiver``: the same at the IP level, from each
  socket's TCP_INFO (payload bytes + 52 or 40 bytes of IPv4/TCP header per segment, ACKs
  included); ``client_downlink_*``: per receiver, all avatars.
- ``uplink_ws_bytes_per_avatar`` / ``uplink_tcp_bytes_per_avatar``: what one avatar's
  driver sends (TCP: its socket's segments, so the ACKs of its downlink too).
- ``delivered_updates_per_s``: avatar entries received by all receivers together;
  ``ws_bytes_per_delivered_update``: websocket bytes received per entry (a peer that
  falls behind delivers less, so compare this, not only the per-second rates).
- ``server_cpu_us_per_delivered``: server process user + system CPU over the window
  (psutil) divided by delivered updates; ``server_cpu_cores``: that CPU time divided by
  the window (1.0 = one core busy all the time; summed over the nodes).
- ``bots_cpu_cores``: the bot processes' own user + system CPU over the window (each
  worker's ``time.process_time()``), divided by the window: what the load generator
  used, beside the server, on the same machine.
- ``latency_ms``: from a probe avatar's send (wall clock in its worker) to a receiver
  reading the frame holding it (same machine, same clock): p50, p99, max.
- ``arrival_age``: the same latency seen as staleness *of what arrives*: when a probe's
  update arrives, how many newer updates of that probe had been sent already
  (``updates``), and its age in ticks of 1/tick_hz (``ticks``). It cannot see a receiver
  that gets nothing; ``receivers_frames`` can.
- ``receivers_frames``: per receiver (every bot connection, not only the recorders), the
  frames it read in the window (messages holding state: a mien RoomFrame with entries or
  a Snapshot; a peer's message) and the largest gap between two frames, the window's
  start and end counting as frames, so a receiver that gets nothing has the whole window
  as its gap. ``frames_per_s``: min, p1, p50 and max over receivers; ``max_gap_ms`` and
  ``max_gap_ticks``: p50, p99 and max over receivers of each one's largest gap. Times are
  when the bot read the socket, so a bot process that falls behind shows as gaps too
  (compare ``bots_cpu_cores`` with the bots' cores).
- ``nodes``: with several servers (``--server URL1,URL2``), per node: its receivers,
  delivered updates/s, server CPU and the receivers' frames.
- ``cpus``: the CPUs the server(s) and the bots ran on (``--pin``/``--taskset``).
- ``bots_nice``: the niceness each bot process ran at (``--bots-nice``), the distinct
  values.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

FIELDS = (
    "ws_bytes_per_avatar_per_receiver",
    "tcp_bytes_per_avatar_per_receiver",
    "client_downlink_ws_bytes_per_s",
    "client_downlink_tcp_bytes_per_s",
    "uplink_ws_bytes_per_avatar",
    "uplink_tcp_bytes_per_avatar",
    "delivered_updates_per_s",
    "server_cpu_us_per_delivered",
    "server_cpu_cores",
    "bots_cpu_cores",
    "bots_nice",
    "latency_ms",
    "arrival_age",
    "receivers_frames",
    "nodes",
    "cpus",
    "server_rss_mib",
    "errors",
)


def _pct(a: np.ndarray[Any, Any], q: float) -> float:
    return float(np.percentile(a, q)) if a.size else float("nan")


def latencies(
    results: Sequence[dict[str, Any]], tick_hz: float
) -> tuple[np.ndarray[Any, Any], np.ndarray[Any, Any]]:
    """(latency seconds, newer updates already sent) for every probe arrival noted."""
    sent: dict[tuple[int, int], list[tuple[int, float]]] = {}
    for r in results:
        for room, probe, k, t in r["sent_log"]:
            sent.setdefault((room, probe), []).append((k, t))
    tables: dict[tuple[int, int], tuple[np.ndarray[Any, Any], np.ndarray[Any, Any]]] = {}
    for key, rows in sent.items():
        rows.sort()
        tables[key] = (
            np.array([k for k, _ in rows], dtype=np.int64),
            np.array([t for _, t in rows], dtype=np.float64),
        )
    lat: list[float] = []
    newer: list[int] = []
    for r in results:
        for room, slot, k, t in r["recv_log"]:
            table = tables.get((room, slot))
            if table is None:
                continue
            ks, ts = table
            # counters wrap at 65025; within a run they do not, but look up by value
            i = int(np.searchsorted(ks, k))
            if i >= ks.size or ks[i] != k:
                continue
            lat.append(t - float(ts[i]))
            sent_before = int(np.searchsorted(ts, t, side="right"))
            newer.append(max(0, sent_before - 1 - i))
    return np.array(lat), np.array(newer)


def frames_summary(
    rows: Sequence[Sequence[float]], window: float, tick_hz: float
) -> dict[str, Any]:
    """Per-receiver frame rates and largest gaps, from ``[node, frames, max_gap_s, ...]``."""
    fps = np.array([r[1] / window for r in rows], dtype=np.float64)
    gap = np.array([r[2] for r in rows], dtype=np.float64)
    return {
        "receivers": int(fps.size),
        "frames_per_s": {
            "min": float(fps.min()) if fps.size else float("nan"),
            "p1": _pct(fps, 1),
            "p50": _pct(fps, 50),
            "max": float(fps.max()) if fps.size else float("nan"),
        },
        "max_gap_ms": {
            "p50": _pct(gap, 50) * 1e3,
            "p99": _pct(gap, 99) * 1e3,
            "max": float(gap.max()) * 1e3 if gap.size else float("nan"),
        },
        "max_gap_ticks": {
            "p50": _pct(gap, 50) * tick_hz,
            "p99": _pct(gap, 99) * tick_hz,
            "max": float(gap.max()) * tick_hz if gap.size else float("nan"),
        },
    }


def reduce(
    *,
    opts: dict[str, Any],
    results: Sequence[dict[str, Any]],
    window: float,
    server: dict[str, Any],
    avatars: int,
    rooms: int,
    clients_per_room: int,
    tick_hz: float,
    probes: int,
) -> dict[str, Any]:
    tot = {k: sum(r["stats"][k] for r in results) for k in results[0]["stats"]}
    receivers = sum(r["alive"] for r in results)
    tcp_clients = sum(r["tcp"]["clients"] for r in results)
    tcp_down = sum(r["tcp"]["down"] for r in results)
    tcp_up = sum(r["tcp"]["up"] for r in results)
    errors: dict[str, int] = {}
    for r in results:
        for k, v in r["errors"].items():
            errors[k] = errors.get(k, 0) + v
    T = max(window, 1e-9)
    n_avatars = avatars * rooms
    down_ws = tot["ws_bytes"] / T / max(1, receivers)
    down_tcp = tcp_down / T / max(1, tcp_clients)
    lat, newer = latencies(results, tick_hz)
    delivered = tot["updates"] / T
    cpu = server.get("cpu_s")
    bots_cpu = sum(r["cpu_s"] for r in results)
    rows = [row for r in results for row in r["receivers"]]
    nodes_cpu: list[dict[str, Any]] = server.get("nodes", [])
    nodes: list[dict[str, Any]] = []
    for i, node in enumerate(nodes_cpu):
        mine = [row for row in rows if row[0] == i]
        ncpu = node.get("cpu_s")
        nupd = sum(row[3] for row in mine)
        nodes.append(
            {
                "url": node.get("url"),
                "pid": node.get("pid"),
                "receivers": len(mine),
                "delivered_updates_per_s": nupd / T,
                "server_cpu_cores": ncpu / node["cpu_window_s"] if ncpu else None,
                "server_cpu_us_per_delivered": ncpu * 1e6 / max(1, nupd) if ncpu else None,
                **frames_summary(mine, T, tick_hz),
            }
        )
    doc: dict[str, Any] = {
        "format": "mien loadtest result v1 (fields: mien_loadtest/report.py)",
        "options": opts,
        "window_s": round(T, 3),
        "rooms": rooms,
        "avatars_per_room": avatars,
        "clients_per_room": clients_per_room,
        "receivers": receivers,
        "ws_bytes_per_avatar_per_receiver": down_ws / avatars,
        "tcp_bytes_per_avatar_per_receiver": down_tcp / avatars,
        "client_downlink_ws_bytes_per_s": down_ws,
        "client_downlink_tcp_bytes_per_s": down_tcp,
        "uplink_ws_bytes_per_avatar": tot["sent_ws_bytes"] / T / n_avatars,
        "uplink_tcp_bytes_per_avatar": tcp_up / T / n_avatars if tcp_clients else None,
        "sent_updates_per_s": tot["sent_messages"] / T,
        "received_messages_per_s": tot["messages"] / T,
        "delivered_updates_per_s": delivered,
        "ws_bytes_per_delivered_update": tot["ws_bytes"] / max(1, tot["updates"]),
        "delivered_fraction": delivered / max(1e-9, tot["sent_messages"] / T * clients_per_room),
        "client_skipped_updates": tot["client_skipped"],
        "server_cpu_us_per_delivered": (
            cpu * 1e6 / max(1, tot["updates"]) if cpu is not None else None
        ),
        "server_cpu_percent": 100 * cpu / server["cpu_window_s"] if cpu is not None else None,
        "server_cpu_cores": cpu / server["cpu_window_s"] if cpu is not None else None,
        "bots_cpu_cores": bots_cpu / T,
        "bot_processes": len(results),
        "bots_nice": sorted({int(r.get("nice", 0)) for r in results}),
        "latency_ms": {
            "samples": int(lat.size),
            "p50": _pct(lat, 50) * 1e3,
            "p99": _pct(lat, 99) * 1e3,
            "max": float(lat.max()) * 1e3 if lat.size else float("nan"),
        },
        "arrival_age": {
            "updates_p99": _pct(newer, 99),
            "updates_max": int(newer.max()) if newer.size else None,
            "ticks_p99": _pct(lat, 99) * tick_hz,
            "ticks_max": float(lat.max()) * tick_hz if lat.size else None,
        },
        "receivers_frames": frames_summary(rows, T, tick_hz),
        "nodes": nodes,
        "cpus": {
            "server": server.get("cpus"),
            "bots": sorted({c for r in results for c in r.get("cpus", [])}),
        },
        "server_rss_mib": {
            k: round(server[f"rss_{k}"] / 2**20, 1)
            for k in ("start", "peak", "end")
            if f"rss_{k}" in server
        },
        "server_pid": server.get("pid"),
        "load_average": server.get("load_average"),
        "errors": errors,
        "tcp_header_bytes": "from TCP_INFO: per segment 20 (IPv4) + 20 (TCP) + 12 (timestamps)",
    }
    return doc


def plot(doc: dict[str, Any], results_lat: np.ndarray[Any, Any] | None, path: Path) -> None:
    """A one-run summary figure: the per-avatar bandwidth bars and the key figures."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    names = ["ws / avatar / receiver", "tcp / avatar / receiver", "uplink ws / avatar"]
    vals = [
        doc["ws_bytes_per_avatar_per_receiver"],
        doc["tcp_bytes_per_avatar_per_receiver"],
        doc["uplink_ws_bytes_per_avatar"],
    ]
    a.barh(names, vals, color=["#4c72b0", "#55a868", "#c44e52"])
    a.set_xlabel("bytes/s")
    a.set_title(f"{doc['options']['script']}, {doc['rooms']} x {doc['avatars_per_room']} avatars")
    lat = doc["latency_ms"]
    text = (
        f"delivered {doc['delivered_updates_per_s']:,.0f} updates/s\n"
        f"server CPU {doc['server_cpu_us_per_delivered'] or float('nan'):.3f} us/update\n"
        f"latency p50 {lat['p50']:.1f} ms, p99 {lat['p99']:.1f} ms\n"
        f"client downlink {doc['client_downlink_tcp_bytes_per_s'] / 1e3:.1f} kB/s (TCP)\n"
        f"errors {sum(doc['errors'].values())}"
    )
    b.axis("off")
    b.text(0.0, 0.5, text, fontsize=12, va="center", family="monospace")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
