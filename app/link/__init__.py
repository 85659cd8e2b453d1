"""The robot link: a pure codec (codec, csvcodec), transports opened by URL (transport),
the reader with commands, keep-alive, statistics and reconnection (link), and the
simulated robot (sim)."""
