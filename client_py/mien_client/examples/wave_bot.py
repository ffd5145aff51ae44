"""A bot that greets the room: it joins, smiles, looks at each participant in turn, winks,
nods, and cycles through a few expressions until stopped.

    make run                                     # the demo, at http://127.0.0.1:8000
    .venv/bin/python -m mien_client.examples.wave_bot --room 'http://127.0.0.1:8000/#room=demo&invite=…'
    .venv/bin/python -m mien_client.examples.wave_bot --room demo --key ROOMKEY

``--room`` takes what every mien command takes: an invite link (what the demo page and
``mien bot`` print), a room id with --key/--invite, or a name from the local room book;
a room that does not exist is created (docs/BOTS.md).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import itertools

from mien_client.bot import Bot

MOODS = ("happy", "surprise", "cunning", "melancholy")


async def wave(bot: Bot, rounds: int | None) -> None:
    bot.set_expression("happy", 0.8)
    await bot.sleep(1.0)
    for k in itertools.count() if rounds is None else range(rounds):
        others = [a for s, a in sorted(bot.client.view.members.items()) if s != bot.slot]
        for other in others:
            bot.look_at(other)
            await bot.sleep(0.8)
        if not others:
            bot.look_at(0.0, 0.0)
        bot.wink("left")
        for pitch in (-8.0, 6.0, 0.0):  # a nod
            bot.head(0.0, pitch, 0.0)
            await bot.sleep(0.25)
        bot.blend({MOODS[k % len(MOODS)]: 0.7, "happy": 0.3})
        await bot.sleep(1.5)
        bot.blink()


async def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--server", default="http://127.0.0.1:8000")
    ap.add_argument("--room", default="demo")
    ap.add_argument("--key")
    ap.add_argument("--invite")
    ap.add_argument("--seed", type=int, default=11, help="which synthetic face")
    ap.add_argument("--rounds", type=int, help="stop after this many rounds")
    args = ap.parse_args()
    bot = await Bot.join(
        args.server, args.room, seed=args.seed, name="wave-bot", key=args.key, invite=args.invite
    )
    print(f"wave-bot is avatar {bot.avatar_id} in slot {bot.slot}")
    try:
        await wave(bot, args.rounds)
    finally:
        await bot.close()


if __name__ == "__main__":
    with contextlib.suppress(KeyboardInterrupt):
        asyncio.run(main())
