"""mien's avatar-expression server: REST for avatars and their assets, websockets for
room state, an embedded SQLite store by default. Build it with ``create_app(settings)``;
nothing connects at import."""
