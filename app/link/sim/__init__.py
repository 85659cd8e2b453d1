"""The simulated robot: ``sim://`` as a pyserial URL handler (protocol_sim), the firmware's
behaviour (firmware), the truth fish and its sensors (truth), and the event loop and UART
that tie them together (robot)."""
