"""mien's wire protocol and shared face data: a sans-I/O codec (bytes <-> frozen
dataclasses) and the locator for the mesh / expression library every client loads."""
