"""Quick realtime bench: N avatars in one room driven by M sender connections, plus R
receive-only connections, against the server in its own process (real uvicorn on
127.0.0.1, the Realtime app of tests/server/realtime_helpers.py). Prints, per scenario,
the bytes per avatar update on the wire (RoomFrame payload + websocket header, per
receiver, divided by the avatar entries it carried), the server's CPU microseconds per
delivered update (psutil: user + system time of the server process over the window,
divided by entries delivered to all members), frames per second and update latency.
Bounded: about 25 s. Usage: ``python bench/server_quick.py [--seconds 6]``."""

from __future__ import annotations

import argparse
import asyncio
import random
import sys
import time
from pathlib import Path

import psutil

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "server"))

from realtime_helpers import Client, directory, join, serve_subprocess, token

from mien_protocol.codec import decode, encode
from mien_protocol.messages import Fields, RoomFrame, StateUpdate

SCRIPTS = {
    # eyes + gaze + head every update (the SPEC's "continuous" script)
    "tracking": lambda r, k: Fields(
        eyes=(r.random(), r.random()),
        gaze=(r.uniform(-1, 1), r.uniform(-1, 1)),
        head=(r.uniform(-30, 30), r.uniform(-10, 10), 0.0),
        wrinkle=k % 255 / 255,
    ),
    # one field at a time: gaze mostly, an expression now and then (the "meeting" script)
    "meeting": lambda r, k: (
        Fields(gaze=(r.uniform(-1, 1), r.uniform(-1, 1)), wrinkle=k % 255 / 255)
        if k % 4
        else Fields(expressions=((r.randrange(1, 8), 0.8),), wrinkle=k % 255 / 255)
    ),
}


def ws_header(n: int) -> int:
    return 2 if n < 126 else 4 if n < 65536 else 10


async def scenario(
    url: str, pid: int, n: int, senders: int, receivers: int, hz: float, script: str, seconds: float
) -> dict[str, float]:
    per = n // senders
    drive = [tuple(f"a{s * per + i}" for i in range(per)) for s in range(senders)]
    clients = [await join(url, token(avatars=a)) for a in drive]
    clients += [await join(url, token()) for _ in range(receivers)]
    await asyncio.sleep(0.5)
    make = SCRIPTS[script]
    stop = asyncio.Event()
    stats = {"bytes": 0, "entries": 0, "frames": 0, "sent": 0}
    sent_at: dict[tuple[int, int], float] = {}
    lat: list[float] = []
    recording = False

    async def send(c: Client, seed: int) -> None:
        r = random.Random(seed)
        k = 0
        while not stop.is_set():
            for slot in c.roster.driven:
                k += 1
                f = make(r, k)
                if recording:
                    sent_at[(slot, k % 255)] = time.perf_counter()
                    stats["sent"] += 1
                await c.ws.send(encode(StateUpdate(slot, f)))
            await asyncio.sleep(r.uniform(0, 2 / hz))

    async def recv(c: Client) -> None:
        while not stop.is_set():
            try:
                raw = await asyncio.wait_for(c.ws.recv(), 0.5)
            except TimeoutError:
                continue
            if not isinstance(raw, bytes) or not recording:
                continue
            now = time.perf_counter()
            msg = decode(raw)
            if isinstance(msg, RoomFrame) and msg.updates:
                stats["bytes"] += len(raw) + ws_header(len(raw))
                stats["entries"] += len(msg.updates)
                stats["frames"] += 1
                for e in msg.updates:
                    if e.fields.wrinkle is not None:
                        t = sent_at.get((e.slot, round(e.fields.wrinkle * 255)))
                        if t is not None:
                            lat.append(now - t)

    tasks = [asyncio.create_task(send(c, i)) for i, c in enumerate(clients[:senders])]
    tasks += [asyncio.create_task(recv(c)) for c in clients]
    await asyncio.sleep(1.0)
    proc = psutil.Process(pid)
    cpu0 = sum(proc.cpu_times()[:2])
    t0 = time.perf_counter()
    recording = True
    await asyncio.sleep(seconds)
    recording = False
    elapsed = time.perf_counter() - t0
    cpu = sum(proc.cpu_times()[:2]) - cpu0
    stop.set()
    await asyncio.gather(*tasks, return_exceptions=True)
    for c in clients:
        await c.ws.close()
    members = len(clients)
    lat.sort()
    return {
        "members": members,
        "updates_in_per_s": stats["sent"] / elapsed,
        "frames_per_s": stats["frames"] / elapsed / members,
        "bytes_per_update": stats["bytes"] / max(1, stats["entries"]),
        "cpu_us_per_delivered": cpu * 1e6 / max(1, stats["entries"]),
        "delivered_per_s": stats["entries"] / elapsed,
        "server_cpu_pct": cpu / elapsed * 100,
        "p50_ms": lat[len(lat) // 2] * 1e3 if lat else float("nan"),
        "p99_ms": lat[int(len(lat) * 0.99)] * 1e3 if lat else float("nan"),
    }


async def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=6.0, help="measured window per row")
    args = ap.parse_args()
    n = 50
    rows = [  # (senders M, extra receivers R, updates/s per avatar, script)
        (10, 10, 10.0, "tracking"),
        (50, 0, 3.0, "meeting"),
    ]
    d = directory(avatars=n)
    with serve_subprocess({"tick_hz": 30.0, "max_connections_per_client": 1000}, d) as srv:
        assert srv.pid is not None
        print(
            f"N={n} avatars, one room, 30 Hz tick, server pid {srv.pid}, "
            f"{psutil.cpu_count()} CPUs; permessage-deflate off"
        )
        head = (
            f"{'script':9} {'M':>3} {'R':>3} {'members':>7} {'upd in/s':>8} "
            f"{'frames/s':>8} {'B/update':>8} {'deliv/s':>8} {'CPU us/deliv':>12} "
            f"{'CPU %':>6} {'p50 ms':>6} {'p99 ms':>6}"
        )
        print(head)
        for m, r, hz, script in rows:
            x = await scenario(srv.url, srv.pid, n, m, r, hz, script, args.seconds)
            print(
                f"{script:9} {m:>3} {r:>3} {x['members']:>7.0f} {x['updates_in_per_s']:>8.0f} "
                f"{x['frames_per_s']:>8.1f} {x['bytes_per_update']:>8.2f} "
                f"{x['delivered_per_s']:>8.0f} {x['cpu_us_per_delivered']:>12.2f} "
                f"{x['server_cpu_pct']:>6.1f} {x['p50_ms']:>6.1f} {x['p99_ms']:>6.1f}"
            )


if __name__ == "__main__":
    asyncio.run(main())
