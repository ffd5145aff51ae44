"""The REST routers, one per resource: avatars, assets, expressions, rooms, health."""
