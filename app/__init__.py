"""fintwin: the live digital twin of a pectoral-fin robotic fish (server, link, sessions)."""

__version__ = "0.1.0"
