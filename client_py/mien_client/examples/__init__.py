"""Runnable examples of the bot SDK (``python -m mien_client.examples.wave_bot``)."""
