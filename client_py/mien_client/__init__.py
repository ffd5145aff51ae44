"""mien's headless Python client: join a room over websockets (``client.RoomClient``),
animate and render it offscreen (``animate``, ``grid``, ``stage``), drive avatars with
bots (``bot``, ``scripts``), and record, replay and render meetings (``recording``,
``replay``, ``video``). The ``mien`` CLI's bot/record/replay/render-recording/watch
commands live in ``commands``."""
