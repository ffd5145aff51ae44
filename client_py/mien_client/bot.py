"""The bot SDK: a ``Bot`` is one avatar in a room, driven from Python with a handful of
verbs. Each verb changes the avatar's target state; the client sends only what changed,
and calls made in the same instant travel in one message.

    async with await Bot.join("http://127.0.0.1:8000", "demo") as bot:
        bot.set_expression("happy")
        bot.look_at("alice")          # or bot.look_at(0.5, 0.0)
        bot.blink()
        await bot.sleep(2)

``Bot.join`` makes the avatar (a synthetic face, or a photo with its pupil positions),
finds or creates the room (see ``access``) and connects. ``run_script`` plays a timeline
of ``scripts.Event`` against a bot in real time."""

from __future__ import annotations

import asyncio
import io
import math
import time
from collections.abc import Iterator, Sequence
from types import TracebackType

from mien_client.access import RoomAccess, resolve
from mien_client.client import RoomClient
from mien_client.errors import ClientError
from mien_client.rest import Api, Credentials
from mien_client.scripts import BLINK_S, WINK_S, Event
from mien_client.stage import layout
from mien_face.expressions import ExpressionLibrary, default_library
from mien_face.synthetic import make_face
from mien_protocol.messages import Fields


def synthetic_photo(seed: int) -> tuple[bytes, tuple[float, float, float, float], bytes]:
    """A synthetic face as PNG bytes, its pupils, and the same face with eyes closed."""
    img, pupils, _ = make_face(seed)
    closed, _, _ = make_face(seed, closed=True)
    out = []
    for im in (img, closed):
        buf = io.BytesIO()
        im.save(buf, format="PNG")
        out.append(buf.getvalue())
    return out[0], pupils, out[1]


async def make_avatar(
    api: Api,
    *,
    seed: int = 0,
    photo: bytes | None = None,
    pupils: Sequence[float] | None = None,
    name: str = "bot",
) -> Credentials:
    """A new avatar: from ``photo`` + ``pupils``, else the synthetic face of ``seed``."""
    if photo is not None:
        if pupils is None:
            raise ClientError("a photo needs its pupil positions (x1,y1,x2,y2)")
        return await api.create_avatar(photo, pupils, name=name)
    png, eyes, closed = synthetic_photo(seed)
    return await api.create_avatar(png, eyes, eyes_closed=closed, name=name)


class Bot:
    """One avatar this program drives (``avatar_id``) over its own connection."""

    def __init__(self, client: RoomClient, avatar_id: str, lib: ExpressionLibrary | None = None):
        self.client = client
        self.avatar_id = avatar_id
        self.lib = lib or default_library()
        self._eyes = (0.0, 0.0)
        self._timer: asyncio.TimerHandle | None = None

    @classmethod
    async def join(
        cls,
        server: str,
        room: str | RoomAccess,
        *,
        seed: int = 0,
        photo: bytes | None = None,
        pupils: Sequence[float] | None = None,
        name: str = "bot",
        key: str | None = None,
        invite: str | None = None,
        api: Api | None = None,
    ) -> Bot:
        """Make an avatar, find (or create) the room, connect and wait for the roster."""
        owns_api = api is None
        api = api or Api(server)
        try:
            access = (
                room
                if isinstance(room, RoomAccess)
                else await resolve(api, room, key=key, invite=invite, create=True)
            )
            creds = await make_avatar(api, seed=seed, photo=photo, pupils=pupils, name=name)
            client = RoomClient(api, access, [creds], assets=False)  # it draws no one
            await client.start()
        except BaseException:
            if owns_api:
                await api.close()
            raise
        bot = cls(client, creds.avatar_id, await api.library(client.view.expression_library))
        bot._owns_api = owns_api
        return bot

    _owns_api = False

    async def __aenter__(self) -> Bot:
        return self

    async def __aexit__(
        self, t: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        await self.close()

    async def close(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
        await self.client.close()
        if self._owns_api:
            await self.client.api.close()

    @property
    def slot(self) -> int | None:
        return self.client.slot_of(self.avatar_id)

    async def sleep(self, seconds: float) -> None:
        """Wait while the client keeps the connection (a bot's script pauses with this)."""
        await asyncio.sleep(seconds)

    # -- the verbs -------------------------------------------------------------------------

    def apply(self, fields: Fields) -> None:
        """Set any fields at once (what script events do)."""
        if fields.eyes is not None:
            self._eyes = fields.eyes
        self.client.set_state(self.avatar_id, fields)

    def set_expression(self, name: str, weight: float = 1.0) -> None:
        """Show one expression (replacing any blend); weight 0..1."""
        self.blend({name: weight})

    def blend(self, weights: dict[str, float]) -> None:
        """Show a blend, e.g. {"happy": 0.6, "surprise": 0.3}; expressions not named go."""
        w = self.lib.weights(weights)  # checks names and ranges
        self.apply(Fields(expressions=tuple((i, float(w[i])) for i in range(len(w)) if w[i] > 0)))

    def eyes(self, left: float, right: float) -> None:
        """Eyelids, 0 open .. 1 closed (the subject's left and right)."""
        self.apply(Fields(eyes=(left, right)))

    def blink(self, duration: float = BLINK_S) -> None:
        """Close both eyes, and open them again after ``duration`` seconds."""
        self._shut((1.0, 1.0), duration)

    def wink(self, side: str = "left", duration: float = WINK_S) -> None:
        """Close one eye ('left' or 'right', the subject's) for ``duration`` seconds."""
        if side not in ("left", "right"):
            raise ValueError(f"wink side must be 'left' or 'right', not {side!r}")
        self._shut((1.0, 0.0) if side == "left" else (0.0, 1.0), duration)

    def _shut(self, eyes: tuple[float, float], duration: float) -> None:
        before = self._eyes if max(self._eyes) < 1 else (0.0, 0.0)
        self.client.set_state(self.avatar_id, Fields(eyes=eyes))
        if self._timer is not None:
            self._timer.cancel()
        loop = asyncio.get_running_loop()
        self._timer = loop.call_later(
            duration, self.client.set_state, self.avatar_id, Fields(eyes=before)
        )

    def look_at(
        self, x: float | str | int, y: float | None = None, *, speed: float | None = None
    ) -> None:
        """Look at a point (x right, y up, each -1..1) or at a participant (avatar id or
        slot) as the room grid places them (``stage.layout``)."""
        if isinstance(x, str) or (isinstance(x, int) and y is None):
            gx, gy = self._toward(x)
        else:
            if y is None:
                raise TypeError("look_at(x, y) needs both coordinates")
            gx, gy = float(x), float(y)
        f = Fields(gaze=(max(-1.0, min(1.0, gx)), max(-1.0, min(1.0, gy))))
        if speed is not None:
            f = f.merge(Fields(gaze_speed=speed))
        self.apply(f)

    def _toward(self, who: str | int) -> tuple[float, float]:
        view = self.client.view
        other = view.slot_of(who) if isinstance(who, str) else who
        me = self.slot
        if other is None or other not in view.members:
            raise ClientError(f"no participant {who!r} in the room")
        if me is None or other == me:
            return 0.0, 0.0
        cells = layout(list(view.members))
        (c0, r0), (c1, r1) = cells[me], cells[other]
        dx, dy = c1 - c0, r0 - r1  # the grid's rows run down; gaze y runs up
        d = math.hypot(dx, dy)
        return 0.8 * dx / d, 0.8 * dy / d

    def head(self, yaw: float = 0.0, pitch: float = 0.0, roll: float = 0.0) -> None:
        """Turn the head (degrees; yaw > 0 turns the nose to the viewer's right)."""
        self.apply(Fields(head=(yaw, pitch, roll)))

    def wrinkle(self, weight: float) -> None:
        self.apply(Fields(wrinkle=weight))

    def mouth(self, opening: float) -> None:
        """Open the mouth, 0 shut .. 1 open (protocol v4; an older room never sees it)."""
        self.apply(Fields(mouth=opening))


async def run_script(
    bot: Bot, events: Iterator[Event], duration: float | None = None, *, start: float | None = None
) -> int:
    """Play ``events`` on ``bot`` in real time until they end or ``duration`` seconds pass;
    returns how many were applied."""
    t0 = time.monotonic() if start is None else start
    n = 0
    for e in events:
        if duration is not None and e.t >= duration:
            break
        wait = t0 + e.t - time.monotonic()
        if wait > 0:
            await asyncio.sleep(wait)
        bot.apply(e.fields)
        n += 1
    if duration is not None:
        rest = t0 + duration - time.monotonic()
        if rest > 0:
            await asyncio.sleep(rest)
    return n
